"""Frame-by-frame comparison of whole landings' rendered frames before and after a renderer change.

``--save DIR`` flies one default and one ``outdoor`` trial per seed (``run_trial`` with
``record_video=True``, so that every camera frame is drawn) and stores, per trial, a SHA-1 of
each frame's pixels, every 10th frame itself, the mission's deck detections and the trial's
outcome. ``--compare DIR`` (the
default) flies the same trials with the current code and reports, per trial, how many frames are
bit-identical, the largest and mean absolute grey-level difference on the stored frames, and
whether the outcome is the same. Bit-identical frames give the detector and the mission the same
input, so the same detections and the same landing. Save with the old code first, e.g.::

    git stash; .venv/bin/python benchmarks/render_landing_exactness.py --save /tmp/before
    git stash pop; .venv/bin/python benchmarks/render_landing_exactness.py --compare /tmp/before

Without saved frames it prints how to make them and exits 0 (so ``make bench`` passes).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import cv2
import numpy as np

from deckland.eval.scenarios import sample_scenario
from deckland.eval.trial import build_setup, run_trial
from deckland.sim.config import load_sim_config

DEFAULT_DIR = Path("/tmp/deckland_landing_frames_before")
KEEP_EVERY = 10


def fly(family: str, seed: int) -> tuple[list[str], np.ndarray, np.ndarray, str]:
    """Per frame its SHA-1, every ``KEEP_EVERY``-th frame (N, H, W), the mission's detections
    (M, 6: time, centre, axes, angle) and the trial's outcome."""
    cv2.setNumThreads(1)
    if family == "default":
        setup = build_setup()
    else:
        setup = build_setup(load_sim_config(**sample_scenario(family, seed).sim_overrides()))
    run = run_trial(setup, seed, record_video=True)
    frames = [img for _, img in run.sim.video]
    dets = np.array([[d.t_s, *map(float, d.center_px), *map(float, d.axes_px), d.angle_deg]
                     for d in run.detections]).reshape(-1, 6)
    hashes = [hashlib.sha1(np.ascontiguousarray(img).tobytes()).hexdigest() for img in frames]
    kept = np.stack(frames[::KEEP_EVERY]) if frames else np.zeros((0, 1, 1), np.uint8)
    return hashes, kept, dets, str(run.result.outcome.value)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--save", type=Path, metavar="DIR")
    mode.add_argument("--compare", type=Path, metavar="DIR", default=DEFAULT_DIR)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--families", default="default,outdoor")
    args = ap.parse_args()
    folder = args.save or args.compare
    if args.save is None and not folder.is_dir():
        print(f"no saved landings in {folder}: save them with the old code first "
              "(--save DIR), see this script's docstring")
        return 0
    total = same_total = 0
    for family in args.families.split(","):
        for seed in range(args.seeds):
            path = folder / f"{family}_{seed}.npz"
            hashes, kept, dets, outcome = fly(family, seed)
            if args.save is not None:
                folder.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(path, hashes=np.array(hashes), kept=kept, dets=dets,
                                    outcome=np.array(outcome))
                print(f"{family} seed {seed}: {len(hashes)} frames, {outcome}; saved to {path}")
                continue
            if not path.is_file():
                print(f"{family} seed {seed}: not in the saved set")
                continue
            with np.load(path) as z:
                h0, k0, o0 = [str(h) for h in z["hashes"]], z["kept"], str(z["outcome"])
                d0 = z["dets"]
            same_dets = d0.shape == dets.shape and bool(np.array_equal(d0, dets))
            n = min(len(h0), len(hashes))
            same = sum(a == b for a, b in zip(h0[:n], hashes[:n], strict=True))
            m = min(len(k0), len(kept))
            d = np.abs(k0[:m].astype(np.int16) - kept[:m].astype(np.int16)) if m else np.zeros(1)
            total += max(len(h0), len(hashes))
            same_total += same
            print(f"{family} seed {seed}: {same}/{max(len(h0), len(hashes))} frames "
                  f"bit-identical; stored frames max |diff| {int(d.max())}, mean "
                  f"{float(d.mean()):.5f}; detections {len(d0)} -> {len(dets)}, "
                  f"{'identical' if same_dets else 'DIFFERENT'}; outcome {o0} -> {outcome}")
    if args.save is None:
        print(f"all trials: {same_total}/{total} frames bit-identical")
    return 0


if __name__ == "__main__":
    sys.exit(main())
