"""Frame-by-frame comparison of detections before and after a detector change.

``--save DIR`` writes the current code's detections to ``DIR``: full-frame ``DeckDetector.detect``
and ``DeckTracker.update`` (sequences in order, 30 Hz) on every real dev frame, full-frame detect
on every 5th frame of the cached rendered landings of ``tracker_landing.py`` (if the cache
exists), and the tracker replayed over those landings. ``--compare DIR`` (the default) runs the
current code on the same frames and reports, per set, the frames whose result changed (found vs
not found, or a different ellipse) and the largest differences of centre, axes and confidence.
Run ``--save`` with the old code first (for example from a checkout of ``main`` with its own
virtual environment), then ``--compare`` with the new code::

    /work/main/.venv/bin/python benchmarks/detector_exactness.py --save /tmp/deckland_before
    .venv/bin/python benchmarks/detector_exactness.py --compare /tmp/deckland_before

Without saved detections it prints how to make them and exits 0 (so ``make bench`` passes).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from _reference import dev_sequences
from deckland.messages import DeckDetection
from deckland.vision import DeckDetector, DeckTracker

HERE = Path(__file__).resolve().parent
DEFAULT_DATASET = HERE.parents[0] / ".." / "shared" / "data" / "mbzirc_deck"
DEFAULT_CACHE = Path("/tmp/deckland_tracker_landing")
DEFAULT_DIR = Path("/tmp/deckland_detections_before")
RENDERED_STRIDE = 5
#: Two results are "the same" when they differ by less than this (px, deg, confidence).
SAME_TOL = 1e-6

Row = list[float] | None


def _row(det: DeckDetection | None) -> Row:
    if det is None:
        return None
    return [
        float(det.center_px[0]),
        float(det.center_px[1]),
        float(det.axes_px[0]),
        float(det.axes_px[1]),
        float(det.angle_deg),
        float(det.confidence),
    ]


def _landings(cache: Path) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    for path in sorted(cache.glob("*.npz")):
        with np.load(path) as z:
            yield path.stem, {k: z[k] for k in ("images", "t_s", "reset_before")}


def run_all(dataset: Path, cache: Path) -> dict[str, dict[str, Row]]:
    """Current detections, keyed by set then frame name."""
    det = DeckDetector()
    out: dict[str, dict[str, Row]] = {
        "dev detect": {},
        "dev track": {},
        "rendered detect": {},
        "rendered track": {},
    }
    for name, frames in dev_sequences(dataset):
        tracker = DeckTracker(det)
        for i, img in enumerate(frames):
            out["dev detect"][f"{name}/{i}"] = _row(det.detect(img))
            out["dev track"][f"{name}/{i}"] = _row(tracker.update(img, i / 30.0))
    for name, data in _landings(cache) if cache.is_dir() else ():
        tracker = DeckTracker(det)
        for i, img in enumerate(data["images"]):
            if data["reset_before"][i]:
                tracker.reset()
            out["rendered track"][f"{name}/{i}"] = _row(tracker.update(img, float(data["t_s"][i])))
            if i % RENDERED_STRIDE == 0:
                out["rendered detect"][f"{name}/{i}"] = _row(det.detect(img))
    return out


def compare(before: dict[str, Row], after: dict[str, Row]) -> str:
    """One-line summary of the differences between two sets of detections."""
    keys = [k for k in before if k in after]
    lost = [k for k in keys if before[k] is not None and after[k] is None]
    new = [k for k in keys if before[k] is None and after[k] is not None]
    both = [k for k in keys if before[k] is not None and after[k] is not None]
    d_c, d_ax, d_conf, changed = 0.0, 0.0, 0.0, []
    for k in both:
        b, a = np.array(before[k]), np.array(after[k])
        dc = math.hypot(a[0] - b[0], a[1] - b[1])
        dax = float(np.abs(a[2:4] - b[2:4]).max())
        dconf = abs(a[5] - b[5])
        if max(dc, dax, dconf, abs(a[4] - b[4])) > SAME_TOL:
            changed.append((dc, k))
        d_c, d_ax, d_conf = max(d_c, dc), max(d_ax, dax), max(d_conf, dconf)
    n_found = sum(before[k] is not None for k in keys)
    text = (
        f"{len(keys)} frames ({n_found} found before): identical "
        f"{len(keys) - len(lost) - len(new) - len(changed)}; lost {len(lost)}, new {len(new)}, "
        f"changed ellipse {len(changed)} (max centre diff {d_c:.4f} px, max axis diff "
        f"{d_ax:.4f} px, max confidence diff {d_conf:.4f})"
    )
    if changed:
        shifts = np.array([dc for dc, _ in changed])
        text += (
            f"\n      centre shift of the changed frames: median {np.median(shifts):.3f} px, "
            f"95 % {np.percentile(shifts, 95):.3f} px, "
            f"{np.count_nonzero(shifts < 0.5)} under 0.5 px"
        )
    worst = sorted(changed, reverse=True)[:3]
    if lost or new or worst:
        text += "\n      e.g. lost " + ", ".join(lost[:4]) + "; new " + ", ".join(new[:4])
        text += "; largest shifts " + ", ".join(f"{k} {dc:.2f} px" for dc, k in worst)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--save", type=Path, metavar="DIR")
    mode.add_argument("--compare", type=Path, metavar="DIR", default=DEFAULT_DIR)
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help="tracker_landing cache")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.save is None and not (args.compare / "detections.json").is_file():
        print(
            f"no saved detections in {args.compare}: save them with the old code first "
            f"(--save DIR), see this script's docstring"
        )
        return 0
    if not args.dataset.is_dir():
        print(f"dataset not found: {args.dataset}", file=sys.stderr)
        return 1
    current = run_all(args.dataset, args.cache)
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        (args.save / "detections.json").write_text(json.dumps(current))
        sizes = ", ".join(f"{k} {len(v)}" for k, v in current.items())
        print(f"saved {sizes} to {args.save / 'detections.json'}")
        return 0
    saved = json.loads((args.compare / "detections.json").read_text())
    for name, after in current.items():
        if saved.get(name):
            print(f"{name:16s}: {compare(saved[name], after)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
