"""Deck geometry/texture, figure-8 track and simulator configuration."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from deckland.sim.config import GimbalMode, SimConfig, load_sim_config
from deckland.sim.deck import (
    DeckGeometry,
    deck_texture,
    pattern_reflectance,
    texture_px_to_deck_m,
)
from deckland.sim.world import SegmentKind, Track

REPO = Path(__file__).resolve().parents[2]


def test_deck_texture_pattern_matches_geometry() -> None:
    g = DeckGeometry()
    ppm = 200.0
    tex = deck_texture(g, ppm)
    assert tex.shape == (300, 300)
    A = texture_px_to_deck_m(g, ppm)

    def value_at(x: float, y: float) -> int:
        col, row, _ = np.linalg.solve(A, [x, y, 1.0])
        return int(tex[round(row), round(col)])

    r_mid_ring = g.circle_outer_radius_m - 0.5 * g.ring_width_m
    assert value_at(0.0, 0.0) == 0  # cross centre
    assert value_at(r_mid_ring, 0.0) == 0  # ring
    assert value_at(0.0, -r_mid_ring) == 0
    assert value_at(0.3, 0.0) == 255  # between cross arms (cross is an X)
    assert value_at(0.6, 0.0) == 255  # between ring and border
    assert value_at(0.7, 0.1) == 0  # border band (0.65..0.75)
    d = 0.3 / math.sqrt(2.0)
    assert value_at(d, d) == 0  # along the cross's diagonal arm
    assert value_at(-d, d) == 0
    # black area fraction within the ring's annulus = 1 (anti-aliased edges aside)
    ring_px = (math.pi * (0.5**2 - 0.4**2)) * ppm**2
    border_px = (1.5**2 - 1.3**2) * ppm**2
    cross_px = (2 * 0.74 * 0.1 - 0.1**2) * ppm**2
    dark = np.sum(255 - tex.astype(float)) / 255.0
    assert dark == pytest.approx(ring_px + border_px + cross_px, rel=0.01)


def test_pattern_reflectance_outer_circle_edge() -> None:
    g = DeckGeometry()
    r = np.array([0.499, 0.501, 0.401, 0.399])
    v = pattern_reflectance(g, r, np.zeros(4))
    np.testing.assert_array_equal(v, [0.0, 1.0, 0.0, 1.0])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"side_m": -1.0}, "deck.side_m"),
        ({"circle_outer_diameter_m": 1.4}, "deck.circle_outer_diameter_m"),
        ({"ring_width_m": 0.6}, "deck.ring_width_m"),
    ],
)
def test_deck_geometry_rejects_bad_values(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        DeckGeometry(**kwargs)


def test_track_is_closed_continuous_and_tangent() -> None:
    tr = Track(18.0, 24.0)
    alpha = math.asin(18.0 / 24.0)
    expected = 4 * math.sqrt(24.0**2 - 18.0**2) + 2 * 18.0 * (math.pi + 2 * alpha)
    assert tr.length_m == pytest.approx(expected)
    ds = 0.01
    prev_p, prev_h = tr.point_at(0.0)
    for s in np.arange(ds, tr.length_m + ds / 2, ds):
        p, h = tr.point_at(float(s))
        step = p - prev_p
        assert np.hypot(*step) == pytest.approx(ds, abs=1e-6)
        # heading is the direction of motion (finite difference)
        mid = math.atan2(step[1], step[0])
        assert abs(math.remainder(mid - 0.5 * (h + prev_h + (
            2 * math.pi if abs(h - prev_h) > math.pi else 0.0)), 2 * math.pi)) < 1e-3
        prev_p, prev_h = p, h
    np.testing.assert_allclose(tr.point_at(tr.length_m)[0], [0.0, 0.0], atol=1e-9)


def test_track_fits_arena_and_crosses_at_origin() -> None:
    cfg = SimConfig()
    tr = Track.from_config(cfg.world)
    pts = tr.sample(0.1)
    half_w = 0.5 * cfg.world.road_width_m
    assert np.max(np.abs(pts[:, 0])) + half_w <= 45.0
    assert np.max(np.abs(pts[:, 1])) + half_w <= 30.0
    # the two straights pass through the origin at +-alpha
    s_cross_2 = tr.segments[2].s0_m + tr.segments[2].length_m / 2
    p, h = tr.point_at(s_cross_2)
    np.testing.assert_allclose(p, [0.0, 0.0], atol=1e-9)
    assert h == pytest.approx(math.pi - tr.crossing_angle_rad)
    kinds = [seg.kind for seg in tr.segments]
    assert kinds.count(SegmentKind.ARC) == 2
    assert tr.curvature_at(50.0) == pytest.approx(-1.0 / 18.0)  # right lobe: clockwise


def test_track_nearest_recovers_arc_length() -> None:
    tr = Track(18.0, 24.0)
    rng = np.random.default_rng(0)
    for s in rng.uniform(0.0, tr.length_m, 200):
        if min(abs(s - x) for x in (0.0, tr.length_m, tr.segments[2].s0_m + 15.87)) < 3.0:
            continue  # near the crossing two arc lengths are equally near
        p, h = tr.point_at(float(s))
        off = 0.8 * np.array([-math.sin(h), math.cos(h)])  # 0.8 m to the left of the road
        got = tr.nearest(p + off)
        assert math.remainder(got - s, tr.length_m) == pytest.approx(0.0, abs=1e-6)


def test_default_config_equals_documented_toml() -> None:
    assert load_sim_config(REPO / "configs" / "mbzirc2017.toml") == load_sim_config()


def test_config_values_and_overrides() -> None:
    cfg = load_sim_config(
        REPO / "configs" / "sim_fixed_camera.toml", truck__speed_mps=7.0, wind={"direction_deg": 90}
    )
    assert cfg.gimbal.mode is GimbalMode.FIXED
    assert cfg.gimbal.fixed_pitch_rad == pytest.approx(math.pi / 4)
    assert cfg.truck.speed_mps == 7.0
    assert cfg.wind.direction_rad == pytest.approx(math.pi / 2)
    assert cfg.camera.camera.fx_px == pytest.approx(342.38, abs=0.01)
    assert cfg.steps_per(cfg.control_hz) == 10


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"truck__speed_mps": -1.0}, "truck.speed_mps"),
        ({"truck__speed_mps": 20.0}, "truck.speed_mps"),
        ({"control_hz": 0.0}, "sim.control_hz"),
        ({"control_hz": 70.0}, "sim.control_hz"),
        ({"camera__rate_hz": 0.0}, "camera.rate_hz"),
        ({"lasers__rate_hz": 7.0}, "lasers.rate_hz"),
        ({"odometry__rate_hz": -50.0}, "odometry.rate_hz"),
        ({"multirotor__mass_kg": 0.0}, "multirotor.mass_kg"),
        ({"lasers__dropout_probability": 1.5}, "lasers.dropout_probability"),
        ({"truck__bogus": 1.0}, "truck.bogus"),
        ({"gimbal__mode": "wobbly"}, "gimbal.mode"),
        ({"truck__deck__side_m": -1.5}, "deck.side_m"),
        ({"wind__steady_speed_mps": -3.0}, "wind.steady_speed_mps"),
    ],
)
def test_bad_config_values_name_the_field(overrides: dict[str, object], field: str) -> None:
    with pytest.raises((ValueError, TypeError), match=field.replace(".", r"\.")):
        load_sim_config(**overrides)  # type: ignore[arg-type]
