"""The renderer's deck-cover speed-ups: what the deck's image hides is not drawn, pixels unchanged.

Oracles: rendering with the cover switched off (every face, shadow and the whole ground drawn,
then overwritten by the deck), brute force over the pixel grid, ``cv2.pointPolygonTest``, the
two-warp premultiplied compositing the single transparent-border warp replaces.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import deckland.sim.raster as raster
from deckland.messages import GimbalAngles
from deckland.sim.config import load_sim_config
from deckland.sim.render import Renderer, camera_pose_w
from deckland.sim.truck import Truck
from deckland.sim.world import Track

VIEWS = [((-0.6, 0.0, 2.5), 0.0, 80.0), ((-0.4, 0.1, 1.9), 0.0, 88.0),
         ((-0.9, 0.2, 3.5), 0.1, 75.0), ((0.0, 0.0, 6.0), 0.0, 90.0),
         ((-6.0, 0.0, 4.0), 0.0, 45.0), ((-2.0, 0.3, 1.2), 0.1, 10.0)]


def _frames(no_cover: bool, monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    cfg = load_sim_config(imaging__glare_probability=1.0)
    if no_cover:
        monkeypatch.setattr(Renderer, "_deck_cover_px", lambda self, *a: None)
    r = Renderer(cfg, np.random.default_rng(0))
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
    b_t_c = np.array(cfg.camera.b_t_c_m)
    out = []
    for off, dyaw, pitch in VIEWS:
        for _ in range(3):
            truck.step(0.1)
            st = truck.state
            c, s = math.cos(st.heading_rad), math.sin(st.heading_rad)
            p = st.position_w_m + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1],
                                            off[2]])
            w_R_c, w_t_c = camera_pose_w(p, np.eye(3), st.heading_rad + dyaw,
                                         GimbalAngles(0.0, math.radians(pitch), 0.0), b_t_c)
            # no UAV shadow: on the deck it is clipped by masks with the cover, by polygons
            # without it (equal to within the anti-aliased edge, not bit for bit)
            out.append(r.render(w_R_c, w_t_c, st, blur_px=(2.0, 0.5)))
    return out


def test_deck_cover_culling_changes_no_pixel(monkeypatch: pytest.MonkeyPatch) -> None:
    with_cover = _frames(False, monkeypatch)
    without = _frames(True, monkeypatch)
    for a, b in zip(with_cover, without, strict=True):
        np.testing.assert_array_equal(a, b)


def test_uncovered_pieces_hold_every_pixel_not_well_inside() -> None:
    """Every pixel whose centre is not at least the margin inside the cover lies in a piece;
    pieces do not overlap; skipped pixels are inside (brute force on the 640x360 grid)."""
    rng = np.random.default_rng(2)
    w, h = 640, 360
    yy, xx = np.mgrid[0:h, 0:w]
    grid = np.column_stack([xx.ravel(), yy.ravel()]).astype(np.float64)
    for _ in range(12):
        c = rng.uniform([-100, -100], [740, 460])
        rad = rng.uniform(50, 500)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        quad = c + rad * np.column_stack([np.cos(ang), np.sin(ang) * rng.uniform(0.3, 1.0)])
        pieces = raster.uncovered_pieces(quad, w, h)
        count = np.zeros((h, w), np.int32)
        for x0, y0, x1, y1 in pieces:
            assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
            count[y0:y1, x0:x1] += 1
        assert count.max() <= 1
        inside = raster.inside_convex(quad, grid, raster.COVER_MARGIN_PX).reshape(h, w)
        assert np.all(inside[count == 0])  # what is skipped is hidden by the deck


def test_inside_convex_matches_point_polygon_test() -> None:
    rng = np.random.default_rng(4)
    quad = np.array([[100.0, 50.0], [400.0, 80.0], [380.0, 300.0], [90.0, 260.0]])
    pts = rng.uniform(0, 500, (500, 2))
    for poly in (quad, quad[::-1]):
        got = raster.inside_convex(poly, pts, 2.0)
        want = [cv2.pointPolygonTest(poly.astype(np.float32), (float(x), float(y)), True) >= 2.0
                for x, y in pts]
        d = np.array([cv2.pointPolygonTest(poly.astype(np.float32), (float(x), float(y)), True)
                      for x, y in pts])
        near = np.abs(d - 2.0) < 1e-3
        assert np.array_equal(got[~near], np.array(want)[~near])


def test_shadow_parts_fill_as_a_union() -> None:
    """The UAV's shadow parts overlap (propeller discs over the body plate): their overlap is in
    shadow. Filling several contours in one ``cv2.fillPoly`` (even-odd rule) left a hole there."""
    cfg = load_sim_config()
    r = Renderer(cfg, np.random.default_rng(0))
    uav = np.array([0.0, 0.0, 6.0])
    s = r.sun_w
    above_shadow = uav - (uav[2] / s[2]) * s + np.array([0.0, 0.0, 3.0])  # looking down at it
    w_R_c, w_t_c = camera_pose_w(above_shadow, np.eye(3), 0.0,
                                 GimbalAngles(0.0, math.pi / 2, 0.0), np.zeros(3))
    r._light.fill(255)
    r.shadows.uav_shadow(uav, 0.0, 0.0, w_R_c.T, w_t_c, None)
    shade = round(255.0 * r._ambient)
    # body point (0.12, 0.12): inside the plate and the front-left disc; and the plate's centre
    for body_xy in ((0.12, 0.12), (0.0, 0.0), (0.23, 0.23)):
        p = np.array([body_xy[0], body_xy[1], 6.0])
        g = p - (p[2] / s[2]) * s
        u, v = r.project_w(g[np.newaxis], w_R_c.T, w_t_c)[0] - 0.5
        assert r._light[round(v), round(u)] == shade


def test_transparent_warp_equals_premultiplied_compositing() -> None:
    """One warp with a transparent border == texture and coverage warped with a zero border,
    composited ``dst * (1 - a) + tex`` (to rounding: 2 grey levels)."""
    rng = np.random.default_rng(7)
    tex = rng.integers(0, 256, (120, 120), dtype=np.uint8)
    tex = cv2.GaussianBlur(tex, (0, 0), 2.0)
    for _ in range(5):
        bg = rng.integers(0, 256, (200, 260), dtype=np.uint8)
        M = np.array([[rng.uniform(0.6, 1.8), rng.uniform(-0.3, 0.3), rng.uniform(10, 60)],
                      [rng.uniform(-0.3, 0.3), rng.uniform(0.6, 1.8), rng.uniform(10, 60)],
                      [rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), 1.0]])
        a = bg.copy()
        cv2.warpPerspective(tex, M, (260, 200), dst=a, flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_TRANSPARENT)
        t = cv2.warpPerspective(tex, M, (260, 200), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        al = cv2.warpPerspective(np.full_like(tex, 255), M, (260, 200), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        b = cv2.add(cv2.multiply(bg, cv2.bitwise_not(al), scale=1.0 / 255.0), t)
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 2
        assert np.any(a != bg) and np.any((al > 0) & (al < 255))
