"""Invariants of the simulator's geometry under random inputs (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from deckland.frames import rotation_from_rpy
from deckland.messages import GimbalAngles
from deckland.sim.config import LaserConfig, load_sim_config
from deckland.sim.render import IMAGE_GAIN, Renderer, camera_pose_w
from deckland.sim.sensors import Lasers
from deckland.sim.truck import TruckConfig, TruckState, ray_cast, truck_boxes
from deckland.sim.world import GroundMap, Track

TRACK = Track(18.0, 24.0)
BOXES = truck_boxes(TruckConfig())


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, TRACK.length_m, allow_nan=False), st.floats(-1.2, 1.2))
def test_track_nearest_inverts_point_at_away_from_the_crossing(s: float, lateral: float) -> None:
    p, h = TRACK.point_at(s)
    q = p + lateral * np.array([-math.sin(h), math.cos(h)])
    if np.hypot(*q) < 6.0:  # near the crossing both straights are candidates
        return
    got = TRACK.nearest(q)
    assert abs(math.remainder(got - s, TRACK.length_m)) < 1e-6


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-math.pi, math.pi),
       st.floats(0.5, 30.0))
def test_laser_ranges_over_flat_ground_are_analytic(roll: float, pitch: float, yaw: float,
                                                     h: float) -> None:
    las = Lasers(LaserConfig(noise_sigma_m=0.0, dropout_probability=0.0,
                             spurious_probability=0.0, max_range_m=1e4), BOXES,
                 np.random.default_rng(0))
    R = rotation_from_rpy(roll, pitch, yaw)
    o = np.array([3.0, -2.0, h]) + R @ np.array([0.0, 0.0, -0.10])
    r, _ = las.true_ranges(np.array([3.0, -2.0, h]), R, None)
    for i, d_b in enumerate(las.dirs_b):
        dz = (R @ d_b)[2]
        expect = -o[2] / dz if dz < 0 else math.inf
        assert math.isclose(r[i], expect, rel_tol=1e-9) or (r[i] == expect == math.inf)


@settings(max_examples=100, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi),
       st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(0.1, 20.0))
def test_vertical_ray_over_the_deck_hits_its_top(x: float, y: float, heading: float,
                                                 dx: float, dy: float, above: float) -> None:
    cfg = TruckConfig()
    stt = TruckState(0.0, 0.0, np.array([x, y, 0.0]), heading, np.zeros(3), 0.0, 0.0)
    p = stt.to_world(np.array([cfg.deck_center_x_m + dx, dy, cfg.deck.height_m + above]))
    r, what = ray_cast(p, np.array([0.0, 0.0, -1.0]), stt, BOXES)
    assert what == "deck"
    assert math.isclose(r, above, rel_tol=1e-9, abs_tol=1e-9)


CFG = load_sim_config(imaging__sun_elevation_deg=90.0)
REND = Renderer(CFG, np.random.default_rng(0),
                ground=GroundMap(np.full((8, 8), 40, np.uint8), 0.1, -40.0, 40.0, 40))


@settings(max_examples=30, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(0.2, 1.57), st.floats(-0.3, 0.3),
       st.floats(2.0, 10.0))
def test_sky_is_above_and_ground_below_the_horizon(yaw: float, pitch: float, roll: float,
                                                   h: float) -> None:
    w_R_c, w_t_c = camera_pose_w(np.array([0.0, 0.0, h]), np.eye(3), yaw,
                                 GimbalAngles(roll, pitch, 0.0), np.zeros(3))
    img = REND.render(w_R_c, w_t_c, None, effects=False)
    cam = CFG.camera.camera
    u, v = np.meshgrid(np.arange(cam.width_px) + 0.5, np.arange(cam.height_px) + 0.5)
    dz = (w_R_c @ np.linalg.inv(cam.K))[2]
    d = dz[0] * u + dz[1] * v + dz[2]
    norm = np.sqrt(((u - cam.cx_px) / cam.fx_px) ** 2 + ((v - cam.cy_px) / cam.fy_px) ** 2 + 1)
    ground = d / norm < -0.01  # clearly below the horizon (> ~3 px from it)
    sky = d / norm > 0.01
    assert ground.any()  # pitch >= 0.2 rad: the lower image always sees ground
    assert np.all(img[ground] == round(40 * IMAGE_GAIN))
    if sky.any():
        assert img[sky].min() > 150


FULL = Renderer(load_sim_config(imaging__glare_probability=1.0), np.random.default_rng(5))


@settings(max_examples=150, deadline=None)
@given(st.floats(-6, 6), st.floats(-6, 6), st.floats(0.05, 12.0), st.floats(-math.pi, math.pi),
       st.floats(-0.5, 1.6), st.floats(-0.4, 0.4), st.floats(-math.pi, math.pi),
       st.floats(-20, 20), st.floats(-20, 20))
def test_any_pose_near_the_truck_renders_a_valid_frame(
    x: float, y: float, z: float, yaw: float, pitch: float, roll: float, heading: float,
    bx: float, by: float
) -> None:
    truck = TruckState(0.0, 0.0, np.array([0.0, 0.0, 0.0]), heading, np.zeros(3), 0.0, 0.0)
    pos = np.array([x, y, z])
    img = FULL.render_view(pos, rotation_from_rpy(roll, 0.0, yaw), yaw,
                           GimbalAngles(roll, pitch, 0.0), truck, blur_px=(bx, by))
    assert img.shape == (360, 640) and img.dtype == np.uint8
    assert 0 < float(img.mean()) < 255
