"""Renderer throughput: 640x360 frames per second on one core, for typical mission views.

CPU time (``time.thread_time``), with the reference-core figure beside it
(``rate_reference = rate_here * canny_ms_here``, see ``benchmarks/_reference.py``); the target
is >= 1500 frames/s on the reference core at the close servo view (the camera 1 m above the
deck, which fills the frame: the costliest servo view; 2 m above it is shown beside it).

Run: .venv/bin/python benchmarks/sim_render.py [--frames N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from _reference import reference_canny_ms as canny_ms
from _views import VIEWS, view_pose
from deckland.sim.config import load_sim_config
from deckland.sim.render import Renderer
from deckland.sim.truck import Truck
from deckland.sim.world import Track, build_ground


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = load_sim_config(imaging__glare_probability=1.0)
    t0 = time.thread_time()
    build_ground(cfg.world)
    print(f"ground texture (built once per world, then read from the disk cache): "
          f"{time.thread_time() - t0:.2f} s")
    r = Renderer(cfg, np.random.default_rng(0))
    track = Track.from_config(cfg.world)
    truck = Truck(cfg.truck, track, np.random.default_rng(1))
    b_t_c = np.array(cfg.camera.b_t_c_m)
    views = VIEWS
    total_n, total_t = 0, 0.0
    rates = {}
    for name, view in views.items():
        n = args.frames
        dt_acc = 0.0
        for i in range(n):
            truck.step(1.0 / 30.0)
            st = truck.state
            w_R_c, w_t_c, p, yaw = view_pose(st, view, b_t_c)
            t1 = time.thread_time()
            r.render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw,
                     blur_px=(2.0, 0.5) if i % 4 == 0 else (0.0, 0.0))
            dt_acc += time.thread_time() - t1
        rates[name] = n / dt_acc
        print(f"{name:32s} {n / dt_acc:7.1f} frames/s  ({1000 * dt_acc / n:.2f} ms/frame)")
        total_n += n
        total_t += dt_acc
    print(f"{'all views':32s} {total_n / total_t:7.1f} frames/s "
          "(1 core, cv2.setNumThreads(1), 640x360, all effects on, blur every 4th frame)")
    canny = canny_ms()
    close = rates["servo close, 1 m above the deck"]
    mid = rates["servo, 2 m above the deck"]
    print(f"cv2.Canny reference frame here: {canny:.2f} ms -> reference core: close servo view "
          f"{close * canny:.0f} frames/s (target >= 1500), 2 m above the deck "
          f"{mid * canny:.0f} frames/s, all views "
          f"{total_n / total_t * canny:.0f} frames/s")


if __name__ == "__main__":
    main()
