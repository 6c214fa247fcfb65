"""The least a close-view frame can cost: the renderer's pixel work without its geometry.

Issue 10 asks the renderer for 1500 frames/s on the reference core at the close servo view (the
camera 1 m above the deck, which fills the frame): 0.67 ms a frame. This benchmark measures how
much of that budget the unavoidable pixel work takes, in the same run as the renderer itself
(CPU time, ``time.thread_time``, one core, scaled to the reference core with the Canny
yardstick of ``benchmarks/_reference.py``):

- **renderer**: :meth:`Renderer.render` whole, as ``sim_render.py`` times it.
- **its warps and image formation**: each frame's own texture warps (the ground where the deck
  does not hide it, the deck's pieces), recorded from the renderer and replayed with the same
  homographies, sizes and border modes, plus the four image-formation passes every frame makes
  (``albedo * light``, vignetting, noise added and subtracted). Everything else is left out:
  the faces, shadows, glare, blur and every line of Python geometry, as if they cost nothing.
  A renderer built on OpenCV calls as this one is cannot be faster than this.
- **one warp and image formation**: one ``cv2.warpPerspective`` of the deck texture over the
  whole frame (all samples on the texture, OpenCV's fastest path) plus the same four passes: the
  floor of any renderer that samples a texture at every pixel with OpenCV.
- **fused compiled pass** (only when numba is installed; it is not a dependency of deckland):
  the same per-pixel work (a bilinear texture sample, light, vignetting, noise) in one loop
  compiled by numba, the "single-pass compiled rasteriser" route.

Run: .venv/bin/python benchmarks/render_floor.py [--frames N]
"""

from __future__ import annotations

import argparse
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

CLOSE_VIEW = "servo close, 1 m above the deck"
_BUDGET_MS = 1000.0 / 1500.0  # issue 10's target on the reference core
_MODULES = (render_mod, raster_mod, shadows_mod, truck_mod)

_Warp = tuple[np.ndarray, np.ndarray, tuple[int, int], np.ndarray, int, int, Any]


class _RecordingCv2:
    """``cv2`` with every ``warpPerspective`` call's arguments recorded, then made."""

    def __init__(self) -> None:
        self.calls: list[_Warp] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(cv2, name)

    def warpPerspective(self, src: np.ndarray, M: np.ndarray, dsize: tuple[int, int],
                        dst: np.ndarray | None = None, flags: int = cv2.INTER_LINEAR,
                        borderMode: int = cv2.BORDER_CONSTANT,
                        borderValue: Any = 0) -> np.ndarray:
        out = cv2.warpPerspective(src, M, dsize, dst=dst, flags=flags, borderMode=borderMode,
                                  borderValue=borderValue)
        self.calls.append((src, np.array(M), dsize, out, flags, borderMode, borderValue))
        return out


def _median_ms(f: Callable[[int], object], n: int, repeats: int) -> float:
    """Median over frames of the mean CPU time of ``f(i)`` over ``repeats`` calls, ms."""
    per = []
    for i in range(n):
        t0 = time.thread_time()
        for _ in range(repeats):
            f(i)
        per.append((time.thread_time() - t0) / repeats)
    return 1e3 * float(np.median(per))


def _fused_kernel() -> Callable[..., None] | None:
    """numba's compiled per-pixel loop (texture sample, light, vignetting, noise), or None."""
    try:
        import numba  # type: ignore[import-not-found]
    except ImportError:
        return None

    @numba.njit(fastmath=True, boundscheck=False)  # type: ignore[misc]
    def fused(tex: np.ndarray, m: np.ndarray, light: np.ndarray, vig: np.ndarray,
              noise: np.ndarray, gain: float, out: np.ndarray) -> None:  # pragma: no cover
        h, w = out.shape
        th, tw = tex.shape
        for i in range(h):
            x_h, y_h, w_h = m[0, 1] * i + m[0, 2], m[1, 1] * i + m[1, 2], m[2, 1] * i + m[2, 2]
            for j in range(w):
                inv = 1.0 / w_h
                u, v = x_h * inv, y_h * inv
                x_h += m[0, 0]
                y_h += m[1, 0]
                w_h += m[2, 0]
                u0 = min(max(int(u), 0), tw - 2)
                v0 = min(max(int(v), 0), th - 2)
                fu, fv = u - u0, v - v0
                a = tex[v0, u0] + (tex[v0, u0 + 1] - float(tex[v0, u0])) * fu
                b = tex[v0 + 1, u0] + (tex[v0 + 1, u0 + 1] - float(tex[v0 + 1, u0])) * fu
                p = (a + (b - a) * fv) * light[i, j] * vig[i, j] * gain + noise[i, j]
                out[i, j] = min(max(p, 0.0), 255.0) + 0.5

    return fused  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per frame")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = load_sim_config(imaging__glare_probability=1.0)
    poses = view_poses(cfg, VIEWS[CLOSE_VIEW], args.frames)
    r = render_mod.Renderer(cfg, np.random.default_rng(0))
    h, w = r.height_px, r.width_px

    # each frame's warps, recorded from the renderer (outside the timing)
    rec = _RecordingCv2()
    warps: list[list[_Warp]] = []
    for m in _MODULES:
        m.cv2 = rec  # type: ignore[attr-defined]
    try:
        for st, w_R_c, w_t_c, p, yaw in poses:
            rec.calls = []
            r.render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw)
            warps.append(rec.calls)
    finally:
        for m in _MODULES:
            m.cv2 = cv2  # type: ignore[attr-defined]
    n_warped = [sum(c[2][0] * c[2][1] for c in calls) for calls in warps]

    alb, light = r.canvas.albedo, r.canvas.light
    vig = r._vignette
    pad = r._noise_pad
    noise_pos = r._noise_pos[pad // 2:pad // 2 + h, pad // 2:pad // 2 + w]
    noise_neg = r._noise_neg[pad // 2:pad // 2 + h, pad // 2:pad // 2 + w]
    gain = render_mod.IMAGE_GAIN * cfg.imaging.exposure / 255.0

    def formation() -> None:
        out = cv2.multiply(alb, light, scale=gain)
        cv2.multiply(out, vig, dst=out, scale=1.0 / 255.0)
        cv2.add(out, noise_pos, dst=out)
        cv2.subtract(out, noise_neg, dst=out)

    def render(i: int) -> None:
        st, w_R_c, w_t_c, p, yaw = poses[i]
        r.render(w_R_c, w_t_c, st, uav_position_w_m=p, uav_yaw_rad=yaw)

    def own_warps(i: int) -> None:
        for src, M, dsize, dst, flags, border, value in warps[i]:
            cv2.warpPerspective(src, M, dsize, dst=dst, flags=flags, borderMode=border,
                                borderValue=value)
        formation()

    # one warp of the deck texture over the frame, all samples on it (texel ~ pixel, as at 1 m)
    tex = r.truck_painter.deck_texture
    scale = min(tex.shape[0] / h, tex.shape[1] / w) * 0.98
    M_one = np.array([[scale, 0.01, 1.0], [-0.01, scale, 1.0], [0.0, 0.0, 1.0]])
    full = np.empty((h, w), np.uint8)

    def one_warp(i: int) -> None:
        cv2.warpPerspective(tex, M_one, (w, h), dst=full, flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE)
        formation()

    canny0 = reference_canny_ms()
    rows = [("renderer (Renderer.render, all effects)", _median_ms(render, args.frames, 1)),
            ("its own warps + image formation", _median_ms(own_warps, args.frames,
                                                            args.repeats)),
            ("one full-frame warp + image formation", _median_ms(one_warp, args.frames,
                                                                  args.repeats))]
    fused = _fused_kernel()
    if fused is not None:
        m_inv = np.linalg.inv(M_one)
        light_f = light.astype(np.float32)
        vig_f = vig.astype(np.float32) / 255.0
        noise_f = noise_pos.astype(np.float32) - noise_neg.astype(np.float32)
        fused(tex, m_inv, light_f, vig_f, noise_f, gain, full)  # compile outside the timing
        rows.append(("fused compiled pass (numba)", _median_ms(
            lambda i: fused(tex, m_inv, light_f, vig_f, noise_f, gain, full), args.frames,
            args.repeats)))
    canny = 0.5 * (canny0 + reference_canny_ms())
    print(f"view: {CLOSE_VIEW}; {args.frames} frames; cv2 threads {cv2.getNumThreads()}; "
          f"Canny reference frame here {canny:.2f} ms; median frame, CPU time")
    print(f"pixels the renderer's own warps write: median {int(np.median(n_warped))} of {w * h}")
    print(f"{'':42s} {'ms here':>8s} {'ms ref':>7s} {'frames/s ref':>12s} {'of budget':>9s}")
    for name, ms in rows:
        ref = ms / canny
        print(f"{name:42s} {ms:8.3f} {ref:7.3f} {1000.0 / ref:12.0f} {ref / _BUDGET_MS:8.0%}")
    if fused is None:
        print("fused compiled pass: numba is not installed (pip install numba to measure it)")
    print(f"issue 10's target: 1500 frames/s reference = {_BUDGET_MS:.3f} ms a frame")


if __name__ == "__main__":
    main()
