"""``deckland evaluate-detector [DATASET_DIR] [--negatives DIR] [--jsonl DETECTIONS] [--track]``.

Add ``--json`` for a JSON summary.

Scores deck detections against each sequence's ``ground_truth.txt`` with the dataset's rule
(see :mod:`deckland.eval.detector_eval`): a table of TP, FP, wrong, FN, precision, recall and F1
per sequence and in total. Without ``--jsonl`` the detector is run on the frames (full-frame
detection per frame, or the tracker with ``--track``); with it, the given ``deckland detect``
output is scored. ``--json`` adds one JSON object with the same figures as the last line.

``--negatives DIR`` runs the detector (or the tracker, per folder) on a folder of frames that
hold no deck (e.g. ``deckland make-negatives DIR``): every detection is a false positive. It
prints false positives per scene kind (first sub-folder) and in total, the rate per frame, the
confidence range and each such frame; with ``--json`` the summary has a ``negatives`` object.
DATASET_DIR may then be left out; given both, both are scored.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from deckland.eval.detector_eval import (
    GROUND_TRUTH_FILE,
    EllipseLabel,
    evaluate,
    find_sequences,
    guesses_from_records,
    read_detections_jsonl,
    read_ground_truth,
    run_on_dataset,
    run_on_negatives,
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``evaluate-detector`` subcommand."""
    p = subparsers.add_parser(
        "evaluate-detector",
        help="score deck detections against the MBZIRC deck dataset's labels",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset_dir", type=Path, metavar="DATASET_DIR", nargs="?")
    p.add_argument(
        "--negatives", type=Path, metavar="DIR", help="also count false positives on this folder"
    )
    p.add_argument(
        "--jsonl", type=Path, metavar="DETECTIONS", help="score this `deckland detect` output"
    )
    p.add_argument("--track", action="store_true", help="run the tracker instead of detection")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Score and print the table(s)."""
    dataset: Path | None = args.dataset_dir
    negatives_dir: Path | None = args.negatives
    if dataset is None and negatives_dir is None:
        raise ValueError("dataset_dir: give DATASET_DIR, --negatives DIR, or both")
    if dataset is None and args.jsonl is not None:
        raise ValueError("jsonl: scoring detections needs DATASET_DIR (its labels)")
    summary: dict[str, object] = {}
    if dataset is not None:
        summary.update(_run_dataset(dataset, args))
    if negatives_dir is not None:
        neg = run_on_negatives(negatives_dir, track=bool(args.track))
        if dataset is not None:
            print()
        print(f"negatives: {negatives_dir} ({'tracker' if args.track else 'detector'})")
        print(neg.table())
        summary["negatives"] = neg.summary()
        summary.setdefault("mode", "track" if args.track else "detect")
    if args.json:
        print(json.dumps(summary))
    return 0


def _run_dataset(dataset: Path, args: argparse.Namespace) -> dict[str, object]:
    mean_ms = None
    if args.jsonl is not None:
        labels: dict[str, list[EllipseLabel]] = {}
        for seq_dir in find_sequences(dataset):
            labels[seq_dir.relative_to(dataset).as_posix()] = read_ground_truth(
                seq_dir / GROUND_TRUTH_FILE
            )
        guesses = read_detections_jsonl(args.jsonl)
    else:
        labels, records = run_on_dataset(dataset, track=bool(args.track))
        guesses = guesses_from_records(records)
        times = [float(r["time_ms"]) for r in records if isinstance(r["time_ms"], int | float)]
        mean_ms = sum(times) / len(times) if times else None
    result = evaluate(labels, guesses)
    print(result.table())
    if mean_ms is not None:
        print(f"mean detection time {mean_ms:.2f} ms/frame ({len(result.frames)} frames)")
    return {
        "total": result.total.as_dict(),
        "per_sequence": {k: v.as_dict() for k, v in result.per_sequence.items()},
        "frames": len(result.frames),
        "mean_time_ms": mean_ms,
        "mode": "jsonl" if args.jsonl is not None else ("track" if args.track else "detect"),
    }
