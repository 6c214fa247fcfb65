"""The renderer's piecewise warps and the in-place ground build change (almost) no pixel.

Oracles: the deck texture's single transparent-border warp over the deck's bounding box (what
the pieces replace), the ground formula written out in full-size arrays (what the in-place build
replaces), brute force over the pixel grid for the bands' inner spans.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

import deckland.sim.raster as raster
import deckland.sim.world as world_mod
from deckland.messages import GimbalAngles
from deckland.sim.config import WorldConfig, load_sim_config
from deckland.sim.render import Renderer, camera_pose_w
from deckland.sim.truck import Truck
from deckland.sim.truck_painter import TruckPainter
from deckland.sim.world import GroundMap, Track

VIEWS = [((-0.6, 0.0, 2.5), 80.0), ((-0.4, 0.1, 1.9), 88.0), ((-0.9, 0.2, 3.5), 75.0),
         ((0.0, 0.0, 6.0), 90.0), ((-6.0, 0.0, 4.0), 45.0), ((-1.5, 1.0, 2.2), 60.0)]


def _single_warp(self: TruckPainter, H: np.ndarray, M: np.ndarray, x0: int, y0: int, x1: int,
                 y1: int) -> None:
    cv2.warpPerspective(self.deck_texture, M, (x1 - x0, y1 - y0),
                        dst=self.canvas.albedo[y0:y1, x0:x1], flags=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_TRANSPARENT)


def _frames(monkeypatch: pytest.MonkeyPatch, single: bool) -> list[np.ndarray]:
    cfg = load_sim_config()
    if single:
        monkeypatch.setattr(TruckPainter, "_warp_deck_pieces", _single_warp)
    r = Renderer(cfg, np.random.default_rng(0), ground=GroundMap(
        np.full((64, 64), 90, np.uint8), 0.5, -64.0, 64.0, 90))
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
    b_t_c = np.array(cfg.camera.b_t_c_m)
    out = []
    for off, pitch in VIEWS:
        for _ in range(3):
            truck.step(0.1)
            st = truck.state
            c, s = math.cos(st.heading_rad), math.sin(st.heading_rad)
            p = st.position_w_m + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1],
                                            off[2]])
            w_R_c, w_t_c = camera_pose_w(p, np.eye(3), st.heading_rad,
                                         GimbalAngles(0.0, math.radians(pitch), 0.0), b_t_c)
            out.append(r.render(w_R_c, w_t_c, st, effects=False))
    return out


def test_deck_warp_in_pieces_matches_one_transparent_warp(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Inner pieces use another border mode and every piece its own translated homography:
    at most a grey level or two on a few pixels (the translated matrix's last bits)."""
    pieces = _frames(monkeypatch, single=False)
    single = _frames(monkeypatch, single=True)
    changed = 0
    for a, b in zip(pieces, single, strict=True):
        d = np.abs(a.astype(np.int16) - b.astype(np.int16))
        assert d.max() <= 2
        changed += int(np.count_nonzero(d))
    assert changed <= 1e-4 * sum(a.size for a in pieces)


def test_inner_bands_are_inside_and_cover_the_inner_part() -> None:
    """Brute force: the bands tile the rows in order, and every pixel of a band's span is at
    least the margin inside the quad (what the fast border mode may warp); most of the quad's
    inner part is in some span (the pieces are worth it)."""
    rng = np.random.default_rng(5)
    w, h = 640, 360
    yy, xx = np.mgrid[0:h, 0:w]
    grid = np.column_stack([xx.ravel(), yy.ravel()]).astype(np.float64)
    for _ in range(10):
        c = rng.uniform([100, 50], [540, 310])
        rad = rng.uniform(80, 500)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        quad = c + rad * np.column_stack([np.cos(ang), np.sin(ang) * rng.uniform(0.3, 1.0)])
        bands = raster.inner_bands(quad, 0, 0, w, h, 30, 1.0, 24, 1500)
        assert bands[0][0] == 0 and bands[-1][1] == h
        inner = np.zeros((h, w), bool)
        for (ya, yb, xa, xb), nxt in zip(bands, [*bands[1:], (h, h, 0, 0)], strict=True):
            assert ya < yb == nxt[0] and 0 <= xa <= xb <= w
            inner[ya:yb, xa:xb] = True
        inside = raster.inside_convex(quad, grid, 1.0).reshape(h, w)
        assert np.all(inside[inner])
        deep = raster.inside_convex(quad, grid, 30.0).reshape(h, w)
        if deep.sum() > 20000:
            assert inner[deep].mean() > 0.8


def test_row_spans_match_the_scalar_row_span() -> None:
    quad = np.array([[42.6, -61.4], [-52.4, 521.8], [623.7, 521.8], [546.0, -61.4]])
    ys = np.linspace(-100.0, 600.0, 141)
    lo, hi = raster.row_spans(quad, ys)
    for y, a, b in zip(ys, lo, hi, strict=True):
        ea, eb = raster.row_span(quad, float(y))
        if ea > eb:
            assert a > b
        else:
            assert a == pytest.approx(ea, abs=1e-9) and b == pytest.approx(eb, abs=1e-9)


def _ground_formula(world: WorldConfig) -> np.ndarray:
    """The ground as the full-size array formula (the build before the in-place one)."""
    track = Track.from_config(world)
    rng = np.random.default_rng(np.random.SeedSequence([world.texture_seed, 2017]))
    ppm = world.ground_px_per_m
    w_m = world.arena_x_m + 2.0 * world.ground_margin_m
    h_m = world.arena_y_m + 2.0 * world.ground_margin_m
    cols, rows = round(w_m * ppm), round(h_m * ppm)
    gm = GroundMap(np.zeros((1, 1), np.uint8), ppm, -0.5 * w_m, 0.5 * h_m, 0)
    field_ = np.full((rows, cols), 142.0, np.float32)
    for cell_m, amp in ((12.0, 10.0), (3.0, 8.0), (0.6, 8.0), (0.12, 10.0)):
        field_ += world_mod._value_noise(rng, (rows, cols), cell_m * ppm, amp)
    field_ += world_mod._tiled_grain(rng, (rows, cols), 16.0)
    img = np.clip(field_, 0, 255).astype(np.uint8)
    line = track.sample(0.2)
    road = np.zeros_like(img)
    world_mod._draw_polyline(road, gm.world_to_px(line[:, :2]), 255, world.road_width_m * ppm,
                             closed=True)
    asphalt = np.clip(112.0 + world_mod._value_noise(rng, (rows, cols), 1.0 * ppm, 6.0)
                      + world_mod._tiled_grain(rng, (rows, cols), 9.0), 0, 255).astype(np.uint8)
    alpha = road.astype(np.float32) / 255.0
    out: np.ndarray = (img * (1.0 - alpha) + asphalt * alpha).astype(np.uint8)
    return out


def test_in_place_ground_build_is_the_full_size_formula() -> None:
    """Lane lines off (drawn the same way after either); a small arena with 1024-px tiles cut
    at its edges, so the tile-by-tile grain is exercised on partial tiles."""
    world = dataclasses.replace(load_sim_config().world, arena_x_m=40.0, arena_y_m=20.0,
                                ground_margin_m=2.0, ground_px_per_m=30.0, lane_lines=False,
                                distractor_count=0, track_radius_m=6.0,
                                track_center_offset_m=8.0)
    got = world_mod._base_ground_image(world)
    want = _ground_formula(world)
    assert got.shape == want.shape and got.shape[1] > 1024
    np.testing.assert_array_equal(got, want)


def _loop_instead(self: TruckPainter, truck, c_R_w, w_t_c, order, uv, cam_t, lits,  # type: ignore[no-untyped-def]
                  out_view, hidden_box, hidden_corner):
    nb = len(self.boxes)
    return self._draw_faces_loop(truck, c_R_w, w_t_c, order, uv, cam_t, lits, [True] * nb,
                                 [True] * nb, out_view, hidden_box, hidden_corner)


def test_batched_face_selection_draws_the_per_face_loops_pixels(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The faces selected in one batch (every corner in front) are the box-by-box loop's: the
    same frames, bit for bit, from close above the deck to the catch-up view."""
    batched = _frames(monkeypatch, single=False)
    monkeypatch.setattr(TruckPainter, "_draw_faces_batched", _loop_instead)
    looped = _frames(monkeypatch, single=False)
    assert len(batched) == len(looped) == 3 * len(VIEWS)
    for a, b in zip(batched, looped, strict=True):
        assert np.array_equal(a, b)


def test_batched_face_selection_is_used_and_agrees_on_random_poses(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Random camera poses around the truck (all in front of every box or not): the frames of
    the batched selection equal the loop's, and the batched path is taken for most of them."""
    cfg = load_sim_config()
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(3))
    truck.step(0.5)
    st = truck.state
    b_t_c = np.array(cfg.camera.b_t_c_m)
    rng = np.random.default_rng(7)
    poses = []
    for _ in range(40):
        off = rng.uniform([-8.0, -4.0, 1.7], [8.0, 4.0, 7.0])
        c, s = math.cos(st.heading_rad), math.sin(st.heading_rad)
        p = st.position_w_m + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
        yaw = st.heading_rad + float(rng.uniform(-math.pi, math.pi))
        poses.append(camera_pose_w(p, np.eye(3), yaw, GimbalAngles(
            0.0, math.radians(float(rng.uniform(20.0, 90.0))), 0.0), b_t_c))
    ground = GroundMap(np.full((64, 64), 90, np.uint8), 0.5, -64.0, 64.0, 90)
    calls = []
    orig = TruckPainter._draw_faces_batched

    def counting(self: TruckPainter, *a: object) -> object:
        calls.append(1)
        return orig(self, *a)  # type: ignore[arg-type]

    monkeypatch.setattr(TruckPainter, "_draw_faces_batched", counting)
    r = Renderer(cfg, np.random.default_rng(0), ground=ground)
    batched = [r.render(R, t, st, effects=False) for R, t in poses]
    monkeypatch.setattr(TruckPainter, "_draw_faces_batched", _loop_instead)
    r = Renderer(cfg, np.random.default_rng(0), ground=ground)
    looped = [r.render(R, t, st, effects=False) for R, t in poses]
    assert len(calls) >= 20
    for a, b in zip(batched, looped, strict=True):
        assert np.array_equal(a, b)


def test_python_shrink_equals_the_batched_one_and_numpys_rounding() -> None:
    """:func:`_fixed_each` (plain Python, for few polygons) gives the fixed-point vertices of
    :func:`_fixed_quads` and of ``np.round`` of the scalar shrink, None where they vanish."""
    rng = np.random.default_rng(11)
    for k in (1, 3, 7, 12):
        base = np.array([[0.0, 0.0], [40.0, 3.0], [44.0, 30.0], [2.0, 35.0]])
        quads = np.stack([base * rng.uniform(0.01, 3.0) + rng.normal(0, 2.0, (4, 2))
                          + rng.uniform(-50, 600, 2) for _ in range(k)])
        quads[0] = quads[0][::-1]  # the other winding
        each = raster.fixed_each(quads)
        batch = raster.fixed_quads(quads)
        for q, a, b in zip(quads, each, batch, strict=True):
            s = raster.shrink_convex(q)
            want = None if s is None else np.round(np.array(s) * 16.0).astype(
                np.int32).reshape(-1, 1, 2)
            for got in (a, b):
                assert (got is None) == (want is None)
                if want is not None:
                    assert got is not None and np.array_equal(got, want)
    flat = np.array([[[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [3.0, 0.0]]])  # no area: nothing
    assert raster.fixed_each(flat) == [None]
