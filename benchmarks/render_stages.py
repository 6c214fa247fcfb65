"""Where a rendered frame's time goes: per renderer stage, OpenCV pixel work vs Python/numpy.

Each stage method of :class:`deckland.sim.render.Renderer` and of its painters
(:class:`~deckland.sim.truck_painter.TruckPainter`, :class:`~deckland.sim.shadows.ShadowPainter`)
is wrapped with a CPU-time (``time.thread_time``) timer and every ``cv2`` call the renderer's
modules make is charged to the stage that made it, so that per stage the table gives its
inclusive time, its own time (without the wrapped stages it calls) and how much of that is
OpenCV (pixel work) and how much the rest (Python and numpy on small arrays: geometry,
bookkeeping). The wrappers cost about 1-2 us per
call, so the total is a little above ``sim_render.py``'s. Scaled to the reference core with the
Canny yardstick (``benchmarks/_reference.py``).

Run: .venv/bin/python benchmarks/render_stages.py [--view "servo close, 1 m above the deck"]
"""

from __future__ import annotations

import argparse
import collections
import functools
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

import deckland.sim.raster as raster_mod
import deckland.sim.render as render_mod
import deckland.sim.shadows as shadows_mod
import deckland.sim.truck_painter as truck_mod
from _reference import reference_canny_ms
from _views import VIEWS, view_poses
from deckland.sim.config import load_sim_config

#: (class, method) of each stage, in the table's order
STAGES = (
    (render_mod.Renderer, "prepare"), (render_mod.Renderer, "draw"),
    (render_mod.Renderer, "_deck_cover_px"), (render_mod.Renderer, "_warp_ground"),
    (render_mod.Renderer, "_fill_sky"), (shadows_mod.ShadowPainter, "truck_shadows"),
    (shadows_mod.ShadowPainter, "uav_shadow"), (shadows_mod.ShadowPainter, "_uav_shadow_masked"),
    (truck_mod.TruckPainter, "draw"), (truck_mod.TruckPainter, "_draw_faces_batched"),
    (truck_mod.TruckPainter, "_draw_faces_loop"), (truck_mod.TruckPainter, "_draw_deck_top"),
    (truck_mod.TruckPainter, "_warp_deck_pieces"), (render_mod.Renderer, "_glare"),
    (render_mod.Renderer, "_deck_mask"), (render_mod.Renderer, "_blur"),
)
#: the modules whose cv2 calls are timed
CV2_MODULES = (render_mod, raster_mod, shadows_mod, truck_mod)


def stage_name(cls: type, method: str) -> str:
    """The table's name of a stage: the painters' methods prefixed by their class."""
    return method if cls is render_mod.Renderer else f"{cls.__name__}.{method}"


class _Clock:
    """Inclusive time per stage, the time of the stages each one calls, cv2 time per stage."""

    def __init__(self) -> None:
        self.incl: dict[str, float] = collections.defaultdict(float)
        self.child: dict[str, float] = collections.defaultdict(float)
        self.cv: dict[str, float] = collections.defaultdict(float)
        self.stack = ["(outside)"]

    def stage(self, name: str, f: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(f)
        def timed(*a: Any, **k: Any) -> Any:
            self.stack.append(name)
            t0 = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                dt = time.thread_time() - t0
                self.stack.pop()
                self.incl[name] += dt
                self.child[self.stack[-1]] += dt
        return timed


class _TimedCv2:
    """``cv2`` with every function call charged to the current stage."""

    def __init__(self, clock: _Clock) -> None:
        self._clock = clock

    def __getattr__(self, name: str) -> Any:
        f = getattr(cv2, name)
        if not callable(f) or name[:1].isupper():
            return f
        clock = self._clock

        def timed(*a: Any, **k: Any) -> Any:
            t0 = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                clock.cv[clock.stack[-1]] += time.thread_time() - t0
        return timed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--view", default="servo close, 1 m above the deck", choices=list(VIEWS))
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = load_sim_config(imaging__glare_probability=1.0)
    poses = view_poses(cfg, VIEWS[args.view], args.frames)
    clock = _Clock()
    originals = {(c, n): getattr(c, n) for c, n in STAGES}
    for (c, n), f in originals.items():
        setattr(c, n, clock.stage(stage_name(c, n), f))
    for m in CV2_MODULES:
        m.cv2 = _TimedCv2(clock)  # type: ignore[attr-defined]
    try:
        r = render_mod.Renderer(cfg, np.random.default_rng(0))
        t0 = time.thread_time()
        for i, (st, w_R_c, w_t_c, p, yaw) in enumerate(poses):
            r.render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw,
                     blur_px=(2.0, 0.5) if i % 4 == 0 else (0.0, 0.0))
        total = time.thread_time() - t0
    finally:
        for m in CV2_MODULES:
            m.cv2 = cv2  # type: ignore[attr-defined]
        for (c, n), f in originals.items():
            setattr(c, n, f)
    canny = reference_canny_ms()
    n = args.frames
    ms = 1e3 / n
    print(f"view: {args.view}; {n} frames, all effects on, blur every 4th frame; "
          f"cv2.Canny reference frame here {canny:.2f} ms")
    print(f"{'stage':32s} {'inclusive':>9s} {'own':>7s} {'own cv2':>8s} {'own rest':>8s}   "
          f"(ms/frame here; reference core = here / {canny:.2f})")
    tot_cv = tot_rest = 0.0
    for name in (stage_name(c, n) for c, n in STAGES):
        if name not in clock.incl:
            continue
        own = clock.incl[name] - clock.child[name]
        cvt = clock.cv[name]
        tot_cv += cvt
        tot_rest += own - cvt
        print(f"{name:32s} {clock.incl[name] * ms:9.3f} {own * ms:7.3f} {cvt * ms:8.3f} "
              f"{(own - cvt) * ms:8.3f}")
    print(f"{'all stages':32s} {total * ms:9.3f} {'':7s} {tot_cv * ms:8.3f} {tot_rest * ms:8.3f}"
          f"   -> {total * ms / canny:.3f} ms/frame on the reference core "
          f"({n / total * canny:.0f} frames/s; cv2 {tot_cv * ms / canny:.3f} ms, rest "
          f"{tot_rest * ms / canny:.3f} ms)")


if __name__ == "__main__":
    main()
