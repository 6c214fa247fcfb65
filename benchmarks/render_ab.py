"""A/B timing of two renderers, interleaved frame by frame (the same machine load on both).

On a shared machine whose speed drifts by tens of percent within minutes, two separate runs of
``sim_render.py`` cannot resolve a few percent; here the baseline ``render.py`` (another
checkout's, loaded as its own module over this tree's ground floor) and this tree's render the
same frames of the ``sim_render.py`` views alternately, in alternating order, and the ratio of
their CPU times (``time.thread_time``) is printed per view. The Canny yardstick
(``benchmarks/_reference.py``) gives the reference-core figures.

Run: .venv/bin/python benchmarks/render_ab.py [--baseline /work/main/src/deckland/sim/render.py]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from _reference import reference_canny_ms
from _views import VIEWS, view_pose
from deckland.sim.config import load_sim_config
from deckland.sim.render import Renderer
from deckland.sim.truck import Truck
from deckland.sim.world import Track


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--baseline", type=Path,
                    default=Path("/work/main/src/deckland/sim/render.py"))
    ap.add_argument("--frames", type=int, default=300, help="frames per view")
    args = ap.parse_args()
    if not args.baseline.is_file():
        print(f"no baseline renderer at {args.baseline}: pass --baseline PATH/render.py")
        return 0
    spec = importlib.util.spec_from_file_location("baseline_render", args.baseline)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["baseline_render"] = mod
    spec.loader.exec_module(mod)
    cv2.setNumThreads(1)
    cfg = load_sim_config(imaging__glare_probability=1.0)
    renderers = {"baseline": mod.Renderer(cfg, np.random.default_rng(0)),
                 "this": Renderer(cfg, np.random.default_rng(0))}
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
    b_t_c = np.array(cfg.camera.b_t_c_m)
    totals = dict.fromkeys(renderers, 0.0)
    per_view: dict[str, dict[str, float]] = {}
    for name, view in VIEWS.items():
        acc = dict.fromkeys(renderers, 0.0)
        for i in range(args.frames):
            truck.step(1.0 / 30.0)
            st = truck.state
            w_R_c, w_t_c, p, yaw = view_pose(st, view, b_t_c)
            blur = (2.0, 0.5) if i % 4 == 0 else (0.0, 0.0)
            order = list(renderers) if i % 2 else list(reversed(renderers))
            for key in order:
                t0 = time.thread_time()
                renderers[key].render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw,
                                      blur_px=blur)
                acc[key] += time.thread_time() - t0
        per_view[name] = acc
        for key in renderers:
            totals[key] += acc[key]
    canny = reference_canny_ms()
    n = args.frames
    print(f"cv2.Canny reference frame here: {canny:.2f} ms; ms per frame here (frames/s on the "
          "reference core)")
    for name, acc in [*per_view.items(), ("all views", totals)]:
        k = n if name != "all views" else n * len(VIEWS)
        b, t = 1e3 * acc["baseline"] / k, 1e3 * acc["this"] / k
        print(f"{name:20s} baseline {b:.3f} ms ({1e3 * canny / b:5.0f}/s), this {t:.3f} ms "
              f"({1e3 * canny / t:5.0f}/s): x{b / t:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
