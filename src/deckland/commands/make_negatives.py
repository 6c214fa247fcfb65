"""``deckland make-negatives OUT_DIR [--seed N] [--per-kind K] [--dataset DIR] [--real-every M]``.

Writes the detector's negatives set (scenes full of ellipses that are not the deck, see
:mod:`deckland.eval.negatives`) as PNGs under ``OUT_DIR/<kind>/`` with ``OUT_DIR/manifest.json``;
the same seed gives the same images. With ``--dataset`` (default ``../shared/data/mbzirc_deck``
when it exists; ``--no-real`` to skip) the real dev frames are added with the deck masked out.
Score the set with ``deckland evaluate-detector --negatives OUT_DIR``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections import Counter
from pathlib import Path

from deckland.eval.negatives import real_masked_negatives, synthetic_negatives, write_negatives

DEFAULT_DATASET = Path("..") / "shared" / "data" / "mbzirc_deck"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``make-negatives`` subcommand."""
    p = subparsers.add_parser(
        "make-negatives",
        help="generate the deck detector's negatives set (non-deck scenes) from a seed",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("out_dir", type=Path, metavar="OUT_DIR")
    p.add_argument("--seed", type=int, default=0, help="seed of the set (default 0)")
    p.add_argument("--per-kind", type=int, default=40, help="scenes per synthetic kind (40)")
    p.add_argument("--dataset", type=Path, help="MBZIRC deck dataset for the masked real frames")
    p.add_argument("--real-every", type=int, default=1, help="every M-th real frame (1)")
    p.add_argument("--no-real", action="store_true", help="synthetic scenes only")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Generate and write the set."""
    frames = synthetic_negatives(int(args.seed), int(args.per_kind))
    dataset: Path | None = args.dataset
    if dataset is None and not args.no_real and DEFAULT_DATASET.is_dir():
        dataset = DEFAULT_DATASET
    if dataset is not None and not args.no_real:
        real = real_masked_negatives(dataset, int(args.seed), int(args.real_every))
        frames = itertools.chain(frames, real)
    entries = write_negatives(frames, args.out_dir)
    kinds = Counter(e.kind for e in entries)
    for kind, n in sorted(kinds.items()):
        print(f"{kind:14s} {n:5d}")
    print(f"{'total':14s} {len(entries):5d} frames in {args.out_dir}")
    if args.json:
        print(json.dumps({"frames": len(entries), "per_kind": dict(sorted(kinds.items()))}))
    return 0
