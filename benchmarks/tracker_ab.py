"""Interleaved A/B of ``DeckTracker.update``: another version's tracker against this one.

The speed of this project's machines drifts by tens of percent between runs, the ratio of the
tracker's time to the Canny yardstick too, so two trackers are compared here in one process,
frame by frame in alternating order, over the landings :mod:`tracker_landing` recorded
(its ``--cache``). The baseline is a copy of ``src/deckland/vision/tracker.py`` from another
commit (``git show REV:src/deckland/vision/tracker.py > /tmp/tracker_old.py``); it imports
the rest of ``deckland`` from this tree. Reports p50/p99/max per height band, CPU time
(``time.thread_time``), scaled to the reference core (``_reference.py``), one core.

    .venv/bin/python benchmarks/tracker_ab.py --baseline /tmp/tracker_old.py
        [--cache /tmp/deckland_tracker_landing]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from _reference import canny_ms, reference_frames
from deckland.vision import DeckTracker
from tracker_landing import DEFAULT_CACHE

BANDS_M = ((0.0, 1.0), (1.0, 2.0), (2.0, np.inf), (0.0, np.inf))


def load_tracker_class(path: Path) -> type:
    """The ``DeckTracker`` class of the tracker module at ``path``."""
    spec = importlib.util.spec_from_file_location("baseline_tracker", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"--baseline: cannot import {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # (its dataclasses look their module up)
    spec.loader.exec_module(mod)
    return mod.DeckTracker  # type: ignore[no-any-return]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--baseline", type=Path, required=True, help="an older tracker.py")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    files = sorted(args.cache.glob("*.npz"))
    if not files:
        raise SystemExit(f"no recordings in {args.cache}: run tracker_landing.py --record-only")
    classes = {"baseline": load_tracker_class(args.baseline), "this": DeckTracker}
    ref = reference_frames()
    canny0 = canny_ms(ref)
    ms: dict[str, list[float]] = {k: [] for k in classes}
    heights: list[float] = []
    for f in files:
        with np.load(f) as z:
            images, t_s, resets, h = z["images"], z["t_s"], z["reset_before"], z["height_m"]
        trackers = {k: c() for k, c in classes.items()}
        for i in range(len(t_s)):
            for k in (("baseline", "this") if i % 2 == 0 else ("this", "baseline")):
                if resets[i]:
                    trackers[k].reset()
                c0 = time.thread_time()
                trackers[k].update(images[i], float(t_s[i]))
                ms[k].append(1e3 * (time.thread_time() - c0))
            heights.append(float(h[i]))
    canny = 0.5 * (canny0 + canny_ms(ref))
    hh = np.array(heights)
    print(f"{len(files)} recordings, {hh.size} frames; Canny 640x360 here {canny:.2f} ms; "
          "reference-core ms (here / Canny):")
    for lo, hi in BANDS_M:
        sel = (hh >= lo) & (hh < hi)
        parts = []
        for k, v in ms.items():
            a = np.array(v)[sel] / canny
            parts.append(f"{k} p50 {np.percentile(a, 50):.2f} p99 {np.percentile(a, 99):.2f} "
                         f"max {a.max():.2f}")
        print(f"  {lo:.0f}-{hi:.0f} m {sel.sum():5d} frames: " + " | ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
