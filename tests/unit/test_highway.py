"""Issue 11's roads: the endless highway, the curve speed limit, the traffic speed profile."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deckland.frames import wrap_angle
from deckland.sim.config import TrackKind, WorldConfig, curve_speed_limit_mps, load_sim_config
from deckland.sim.highway import build_highway_ground, highway_segments, highway_track
from deckland.sim.render import GimbalAngles, Renderer, camera_pose_w
from deckland.sim.truck import TrafficProfile, Truck, curve_limited_speed_mps
from deckland.sim.world import SegmentKind, Track

# a coarse ground keeps the tests fast; the geometry does not depend on it but for < 1 px
HW = WorldConfig(track_kind=TrackKind.HIGHWAY, ground_px_per_m=5.0, ground_margin_m=20.0,
                 road_width_m=7.0, distractor_count=10)


def test_highway_period_is_analytic_and_closes_heading_and_lateral_offset() -> None:
    r, th, a = 300.0, math.radians(12.0), 50.0
    segs, period = highway_segments(a, r, th, 5.0)
    p0 = 2 * a + 2 * a * math.cos(th) + 4 * r * math.sin(th)
    assert p0 <= period < p0 + 1.0 / 5.0 + 1e-9
    assert abs(period * 5.0 - round(period * 5.0)) < 1e-9  # whole pixels
    tr = highway_track(HW)
    length = sum(sg.length_m for sg in segs)
    assert tr.length_m == pytest.approx(length)
    assert length == pytest.approx(2 * a + 2 * a + 4 * r * th + (period - p0), abs=1e-9)
    end, h_end = tr.point_at(tr.length_m)
    assert end == pytest.approx([period, 0.0], abs=1e-9)
    assert h_end == pytest.approx(0.0, abs=1e-12)
    # lateral excursion: two arcs and one slanted straight
    ys = tr.sample(0.5)[:, 1]
    assert ys.max() == pytest.approx(2 * r * (1 - math.cos(th)) + a * math.sin(th), abs=1e-3)
    assert tr.min_radius_m == 300.0 and not tr.closed


def test_highway_is_continuous_and_curvature_matches_heading_rate() -> None:
    tr = highway_track(HW)
    for seg in tr.segments:
        for k in (0, 3):  # joints of the first and a later repetition
            s = seg.s0_m + k * tr.length_m
            (p1, h1), (p2, h2) = tr.point_at(s - 1e-7), tr.point_at(s + 1e-7)
            assert np.linalg.norm(p1 - p2) < 1e-5
            assert abs(wrap_angle(h1 - h2)) < 1e-6
    # finite differences: d(heading)/ds = curvature, |d(position)/ds| = 1
    for s in np.linspace(1.0, 3 * tr.length_m, 37):
        ds = 1e-3
        (pa, ha), (pb, hb) = tr.point_at(s - ds), tr.point_at(s + ds)
        if any(abs(math.remainder(s - sg.s0_m, tr.length_m)) < 0.01 for sg in tr.segments):
            continue
        assert np.linalg.norm(pb - pa) / (2 * ds) == pytest.approx(1.0, abs=1e-6)
        assert wrap_angle(hb - ha) / (2 * ds) == pytest.approx(tr.curvature_at(s), abs=1e-7)
    kinds = [sg.kind for sg in tr.segments]
    assert kinds.count(SegmentKind.ARC) == 4 and kinds.count(SegmentKind.STRAIGHT) == 4


def test_nearest_on_the_endless_road_is_unwrapped() -> None:
    tr = highway_track(HW)
    for s in (3.0, 700.0, 2345.6, 5 * tr.length_m + 120.0):
        p, h = tr.point_at(s)
        off = 1.2 * np.array([-math.sin(h), math.cos(h)])
        assert tr.nearest(p + off) == pytest.approx(s, abs=1e-6)


def test_curve_speed_limit_and_its_errors() -> None:
    fig8 = WorldConfig()
    assert curve_speed_limit_mps(fig8, 3.0) == pytest.approx(math.sqrt(54.0))
    assert 3.6 * curve_speed_limit_mps(fig8, 3.0) == pytest.approx(26.4545, abs=1e-3)
    assert curve_speed_limit_mps(HW, 3.0) == pytest.approx(30.0)
    load_sim_config(truck__speed_mps=7.34)  # just inside
    with pytest.raises(ValueError, match=r"truck.speed_mps: 28.8 km/h .* 26.5 km/h"):
        load_sim_config(truck__speed_mps=8.0)
    with pytest.raises(ValueError, match=r"truck\.speed_mps"):
        load_sim_config(truck__speed_mps=6.0, truck__max_lateral_accel_mps2=1.5)
    with pytest.raises(ValueError, match=r"truck\.traffic_max_speed_mps"):
        load_sim_config(truck__speed_mps=5.0, truck__traffic_accel_mps2=0.5,
                        truck__traffic_min_speed_mps=4.0, truck__traffic_max_speed_mps=9.0)
    with pytest.raises(ValueError, match=r"truck\.max_lateral_accel_mps2"):
        load_sim_config(truck__max_lateral_accel_mps2=0.0)
    with pytest.raises(ValueError, match=r"world\.highway_curve_radius_m"):
        WorldConfig(track_kind=TrackKind.HIGHWAY, highway_curve_radius_m=200.0)
    with pytest.raises(ValueError, match=r"truck\.traffic_min_speed_mps"):
        load_sim_config(truck__speed_mps=5.0, truck__traffic_accel_mps2=0.5,
                        truck__traffic_min_speed_mps=6.0, truck__traffic_max_speed_mps=7.0)
    cfg = load_sim_config("configs/highway.toml")
    assert cfg.world.track_kind is TrackKind.HIGHWAY
    assert cfg.truck.traffic_accel_mps2 == 0.5


def test_truck_never_exceeds_the_curve_limit() -> None:
    cfg = load_sim_config(truck__speed_mps=7.3, truck__speed_variation_frac=0.15)
    tr = Track.from_config(cfg.world)
    truck = Truck(cfg.truck, tr, np.random.default_rng(3))
    lim = curve_limited_speed_mps(cfg.truck, tr)
    speeds = []
    for _ in range(3000):
        truck.step(0.01)
        speeds.append(truck.state.speed_mps)
    assert max(speeds) <= lim + 1e-12
    assert max(speeds) == pytest.approx(lim)  # the variation does reach it
    # lateral acceleration on the curves: v^2 / R <= 3 m/s^2
    assert max(speeds) ** 2 / 18.0 <= 3.0 + 1e-9


def test_truck_velocity_is_the_derivative_of_its_position() -> None:
    # the figure 8 (curves of 18 m) at 20 km/h, the default wander: the state's velocity is the
    # finite difference of its position to rounding (the wander's lag, the curves' normal)
    cfg = load_sim_config(truck__speed_mps=20.0 / 3.6)
    tr = Track.from_config(cfg.world)
    truck = Truck(cfg.truck, tr, np.random.default_rng(5))
    dt = cfg.physics_dt_s
    pos, vel, lateral = [], [], []
    for _ in range(int(60.0 / dt)):
        truck.step(dt)
        st = truck.state
        pos.append(st.position_w_m[:2].copy())
        vel.append(st.velocity_w_mps[:2].copy())
        p_c, h = tr.point_at(st.s_m)
        lateral.append(float(np.dot(st.position_w_m[:2] - p_c, [-math.sin(h), math.cos(h)])))
    p, v = np.array(pos), np.array(vel)
    fd = np.diff(p, axis=0) / dt
    err = np.hypot(*(fd - v[1:]).T)
    assert float(np.percentile(err, 99.9)) < 0.01  # m/s
    assert float(err.max()) < 0.05  # where a curve begins or ends (the curvature steps)
    # a steered truck: lateral velocity of centimetres per second, not a white noise
    lat_rate = np.diff(np.array(lateral)) / dt
    assert 0.02 < float(np.std(lat_rate)) < 0.2
    assert float(np.std(lateral)) == pytest.approx(cfg.truck.lateral_wander_m, rel=0.6)


@pytest.mark.parametrize("value", [0.0, -0.5, math.nan])
def test_truck_lateral_response_must_be_positive(value: float) -> None:
    with pytest.raises(ValueError, match=r"truck\.lateral_response_tau_s"):
        load_sim_config(truck__lateral_response_tau_s=value)


def test_traffic_profile_accelerates_within_bounds_and_is_seeded() -> None:
    cfg = load_sim_config("configs/highway.toml").truck

    def run(seed: int) -> np.ndarray:
        prof = TrafficProfile(cfg, np.random.default_rng(seed))
        return np.array([prof.step(0.05) for _ in range(4000)])

    v = run(1)
    np.testing.assert_array_equal(v, run(1))
    assert not np.array_equal(v, run(2))
    acc = np.diff(v) / 0.05
    assert np.max(np.abs(acc)) <= 0.5 + 1e-9
    assert np.max(acc) == pytest.approx(0.5) and np.min(acc) == pytest.approx(-0.5)
    assert v.min() >= cfg.traffic_min_speed_mps - 1e-9
    assert v.max() <= cfg.traffic_max_speed_mps + 1e-9
    assert v.max() - v.min() > 3.0  # it does change speed in 200 s


def test_highway_ground_tiles_without_seam_and_renders_periodically() -> None:
    g = build_highway_ground(HW)
    tr = highway_track(HW)
    assert g.wrap
    assert g.image.shape[1] == round(tr.period_w_m[0] * HW.ground_px_per_m)
    img = g.image.astype(float)
    inner = np.abs(np.diff(img[:, 100:-100], axis=1)).mean()
    seam = np.abs(img[:, 0] - img[:, -1]).mean()
    assert seam < 1.3 * inner  # no step at the wrap: like any other pair of columns
    # the road's asphalt is where the centreline is, on both edges of the image
    row0 = round((g.y_max_m - 0.0) * g.px_per_m - 0.5)
    lane = slice(row0 - 13, row0 - 4)  # 1-2.5 m north of the centre line: asphalt
    grass = slice(row0 + 50, row0 + 60)  # 10-12 m south: grass
    for cols in (slice(0, 3), slice(-3, None)):
        assert img[lane, cols].mean() < img[grass, cols].mean() - 15
    # a camera one period east sees the same image (the renderer wraps the ground)
    cfg = dataclasses.replace(load_sim_config(), world=HW)
    r = Renderer(cfg, np.random.default_rng(0), ground=g)
    b_t_c = np.array(cfg.camera.b_t_c_m)
    frames = []
    for x in (30.0, 30.0 + tr.period_w_m[0], 30.0 + 4 * tr.period_w_m[0]):
        w_R_c, w_t_c = camera_pose_w(np.array([x, 2.0, 12.0]), np.eye(3), 0.3,
                                     GimbalAngles(0.0, math.radians(50.0), 0.0), b_t_c)
        frames.append(r.render(w_R_c, w_t_c, None, effects=False).astype(int))
    assert np.abs(frames[0] - frames[1]).mean() < 1.0
    assert np.abs(frames[0] - frames[2]).mean() < 1.0
    assert frames[0].std() > 5.0  # not a flat fill
