"""Pixel-by-pixel comparison of rendered frames before and after a renderer change.

``--save DIR`` renders a fixed set of frames with the current code (the views of
``sim_render.py``, all effects on and glare forced, motion blur every 4th frame; seeded, so the
same frames every run) and stores them with the full-frame ``DeckDetector.detect`` result of each.
``--compare DIR`` (the default) renders the same frames with the current code and reports, per
view, the largest and the mean absolute grey-level difference, the share of pixels that changed,
and whether the detector's result on each frame is the same (found vs not found; the largest
centre and axis shift where both found it). Run ``--save`` with the old code first, e.g.::

    /work/main/.venv/bin/python benchmarks/render_exactness.py --save /tmp/render_before
    .venv/bin/python benchmarks/render_exactness.py --compare /tmp/render_before

Without saved frames it prints how to make them and exits 0 (so ``make bench`` passes).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from _views import VERY_CLOSE_VIEW, view_pose
from _views import VIEWS as STANDARD_VIEWS
from deckland.sim.config import load_sim_config
from deckland.sim.render import Renderer
from deckland.sim.truck import Truck
from deckland.sim.world import Track
from deckland.vision import DeckDetector, DeckTracker

DEFAULT_DIR = Path("/tmp/deckland_render_before")
VIEWS = {**STANDARD_VIEWS, **VERY_CLOSE_VIEW}


def render_all(frames_per_view: int) -> dict[str, np.ndarray]:
    """(N, H, W) uint8 frames per view, rendered with the current code."""
    cv2.setNumThreads(1)
    cfg = load_sim_config(imaging__glare_probability=1.0)
    r = Renderer(cfg, np.random.default_rng(0))
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
    b_t_c = np.array(cfg.camera.b_t_c_m)
    out = {}
    for name, view in VIEWS.items():
        imgs = []
        for i in range(frames_per_view):
            truck.step(1.0 / 30.0)
            st = truck.state
            w_R_c, w_t_c, p, yaw = view_pose(st, view, b_t_c)
            imgs.append(r.render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw,
                                 blur_px=(2.0, 0.5) if i % 4 == 0 else (0.0, 0.0)))
        out[name] = np.stack(imgs)
    return out


def detections(frames: np.ndarray) -> np.ndarray:
    """(N, 10) per frame: centre, axes and angle of the full-frame detection, then of the
    tracker's result over the view's frames in order at 30 Hz (NaN: none)."""
    det = DeckDetector()
    tracker = DeckTracker(det)
    rows = []
    for i, img in enumerate(frames):
        row = []
        for d in (det.detect(img), tracker.update(img, i / 30.0)):
            row += ([math.nan] * 5 if d is None else
                    [*map(float, d.center_px), *map(float, d.axes_px), float(d.angle_deg)])
        rows.append(row)
    return np.array(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--save", type=Path, metavar="DIR")
    mode.add_argument("--compare", type=Path, metavar="DIR", default=DEFAULT_DIR)
    ap.add_argument("--frames", type=int, default=30, help="frames per view")
    args = ap.parse_args()
    path = (args.save or args.compare) / "frames.npz"
    if args.save is None and not path.is_file():
        print(f"no saved frames in {args.compare}: save them with the old code first "
              "(--save DIR), see this script's docstring")
        return 0
    current = render_all(args.frames)
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, names=np.array(list(current)),
                            **{f"img{i}": v for i, v in enumerate(current.values())},
                            **{f"det{i}": detections(v) for i, v in enumerate(current.values())})
        print(f"saved {sum(len(v) for v in current.values())} frames to {path}")
        return 0
    with np.load(path) as z:
        names = [str(n) for n in z["names"]]
        saved = {n: (z[f"img{i}"], z[f"det{i}"]) for i, n in enumerate(names)}
    n_frames = 0
    n_same: dict[str, int] = {}
    for name, frames in current.items():
        if name not in saved or saved[name][0].shape != frames.shape:
            print(f"{name:20s}: not in the saved set (or another frame count)")
            continue
        before, det_before = saved[name]
        d = np.abs(before.astype(np.int16) - frames.astype(np.int16))
        det_now = detections(frames)
        text = []
        for kind, cols in (("detect", slice(0, 5)), ("track", slice(5, 10))):
            b, a = det_before[:, cols], det_now[:, cols]
            found_b, found_a = ~np.isnan(b[:, 0]), ~np.isnan(a[:, 0])
            both = found_b & found_a
            shift = np.hypot(*(a[both, :2] - b[both, :2]).T).max() if both.any() else 0.0
            same = (found_b == found_a) & (~both | np.all(np.abs(a - b) < 1e-6, axis=1))
            n_same[kind] = n_same.get(kind, 0) + int(same.sum())
            text.append(f"{kind} {int(found_b.sum())}->{int(found_a.sum())} found, "
                        f"{int(same.sum())} identical, max shift {shift:.3f} px")
        n_frames += len(frames)
        print(f"{name:18s}: max |diff| {int(d.max()):3d}, mean {d.mean():.4f}, "
              f"{np.count_nonzero(d)} px changed ({100.0 * np.count_nonzero(d) / d.size:.4f} %); "
              + "; ".join(text))
    print(f"all views, {n_frames} frames: identical detection " + ", ".join(
        f"{k} {v}/{n_frames}" for k, v in n_same.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
