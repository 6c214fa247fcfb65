"""Deck detector speed on one core: frames/s for full-frame detection and for tracking.

All dev frames of ``../shared/data/mbzirc_deck`` (640x360) are loaded into memory first (as
grayscale), then timed with ``cv2.setNumThreads(1)``: ``DeckDetector.detect`` on every frame,
and ``DeckTracker.update`` over each sequence in order (30 Hz time stamps). Each mode runs
``--repeats`` times; the best and median wall-clock rates are printed, and the rate in process
CPU time (what one core delivers when the shared machine preempts this process).

    .venv/bin/python benchmarks/detector.py [--repeats 3] [--dataset PATH]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from deckland.eval.detector_eval import GROUND_TRUTH_FILE, find_sequences, read_ground_truth
from deckland.vision import DeckDetector, DeckTracker

DEFAULT_DATASET = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mbzirc_deck"


def load(dataset: Path) -> list[list[np.ndarray]]:
    seqs = []
    for seq_dir in find_sequences(dataset):
        frames = []
        for lab in read_ground_truth(seq_dir / GROUND_TRUTH_FILE):
            img = cv2.imread(str(seq_dir / lab.file), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise SystemExit(f"cannot read {seq_dir / lab.file}")
            frames.append(img)
        seqs.append(frames)
    return seqs


def time_detect(seqs: list[list[np.ndarray]]) -> tuple[float, float, int]:
    det = DeckDetector()
    n = 0
    found = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for frames in seqs:
        for img in frames:
            found += det.detect(img) is not None
            n += 1
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0), found


def time_track(seqs: list[list[np.ndarray]]) -> tuple[float, float, int]:
    det = DeckDetector()
    n = 0
    found = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for frames in seqs:
        tracker = DeckTracker(det)
        for i, img in enumerate(frames):
            found += tracker.update(img, i / 30.0) is not None
            n += 1
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0), found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    args = ap.parse_args()
    if not args.dataset.is_dir():
        print(f"dataset not found: {args.dataset}", file=sys.stderr)
        return 1
    cv2.setNumThreads(1)
    seqs = load(args.dataset)
    n = sum(len(s) for s in seqs)
    h, w = seqs[0][0].shape
    print(f"{n} frames ({w}x{h}) preloaded, cv2 threads = {cv2.getNumThreads()}")
    DeckDetector().detect(seqs[0][0])  # warm-up
    for name, fn in (("full-frame detect", time_detect), ("tracking (ROI)", time_track)):
        runs = [fn(seqs) for _ in range(max(1, args.repeats))]
        fps = [r[0] for r in runs]
        cpu = [r[1] for r in runs]
        print(
            f"{name:18s}: wall best {max(fps):6.1f} / median {statistics.median(fps):6.1f} "
            f"frames/s ({1e3 / max(fps):.2f} ms/frame); CPU-time best {max(cpu):6.1f} frames/s; "
            f"detections {runs[0][2]}/{n}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
