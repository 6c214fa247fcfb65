"""Multirotor velocity loop, limits, wind and gimbal against their specifications."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deckland.frames import rpy_from_rotation
from deckland.sim.config import GimbalConfig, GimbalMode, MultirotorConfig, WindConfig
from deckland.sim.dynamics import GRAVITY_MPS2, Gimbal, Multirotor, Wind

DT = 1.0 / 300.0


def fly(m: Multirotor, cmd: tuple[float, float, float, float], seconds: float,
        wind: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[tuple[float, ...]]:
    out = []
    for _ in range(round(seconds / DT)):
        prev_a = list(m.a_cmd)
        m.step(DT, cmd, False, wind)
        jerk = math.dist(prev_a, m.a_cmd) / DT
        tilt = math.acos(max(-1.0, min(1.0, m.n[2])))
        out.append((*m.v, tilt, jerk, math.hypot(m.a_cmd[0], m.a_cmd[1]), m.yaw_rate))
    return out


def test_forward_step_response_along_heading() -> None:
    cfg = MultirotorConfig(initial_yaw_rad=0.5, drag_linear_per_s=0.0, drag_quadratic_per_m=0.0)
    m = Multirotor(cfg)
    rec = np.array(fly(m, (5.0, 0.0, 0.0, 0.0), 6.0))
    v_h = rec[:, :2] @ np.array([math.cos(0.5), math.sin(0.5)])  # along the heading
    v_lat = rec[:, :2] @ np.array([-math.sin(0.5), math.cos(0.5)])
    t95 = np.argmax(v_h > 0.95 * 5.0) * DT
    assert 0.5 < t95 < 3.0  # a velocity loop of ~0.4 s plus accel/jerk limits
    assert v_h[-1] == pytest.approx(5.0, abs=0.05)
    assert np.max(np.abs(v_lat)) < 1e-9
    assert np.max(v_h) < 5.0 * 1.15  # modest overshoot from the integrator
    # the body pitched forward while accelerating: thrust tilted towards +heading
    assert rec[:, 3].max() > math.radians(10.0)


def test_speed_and_tilt_limits_hold_for_an_excessive_command() -> None:
    cfg = MultirotorConfig()
    m = Multirotor(cfg)
    rec = np.array(fly(m, (40.0, 10.0, 9.0, 0.0), 12.0))
    hs = np.hypot(rec[:, 0], rec[:, 1])
    assert hs[-1] == pytest.approx(cfg.max_horizontal_speed_mps, rel=0.02)
    assert hs.max() <= cfg.max_horizontal_speed_mps * 1.03
    assert rec[:, 2].max() <= cfg.max_vertical_speed_mps * 1.03
    assert rec[-1, 2] == pytest.approx(cfg.max_vertical_speed_mps, rel=0.02)
    assert rec[:, 3].max() <= cfg.max_tilt_rad + 1e-9
    assert rec[:, 4].max() <= cfg.max_jerk_mps3 * (1 + 1e-9)
    rec = np.array(fly(m, (0.0, 0.0, 0.0, 10.0), 2.0))
    assert rec[-1, 6] == pytest.approx(cfg.max_yaw_rate_radps, rel=1e-3)
    assert rec[:, 6].max() <= cfg.max_yaw_rate_radps + 1e-9


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-10, 10),
                          st.floats(-5, 5)), min_size=1, max_size=6))
def test_limits_never_exceeded_under_random_commands(
    cmds: list[tuple[float, float, float, float]]
) -> None:
    cfg = MultirotorConfig()
    m = Multirotor(cfg)
    for c in cmds:
        rec = np.array(fly(m, c, 0.7))
        assert rec[:, 3].max() <= cfg.max_tilt_rad + 1e-9
        assert rec[:, 4].max() <= cfg.max_jerk_mps3 * (1 + 1e-9)
        assert np.abs(rec[:, 6]).max() <= cfg.max_yaw_rate_radps + 1e-9
        a_lim = (GRAVITY_MPS2 + cfg.max_vertical_accel_mps2) * math.tan(cfg.max_tilt_rad)
        assert rec[:, 5].max() <= a_lim + 1e-9
        assert np.hypot(rec[:, 0], rec[:, 1]).max() <= cfg.max_horizontal_speed_mps * 1.05


def test_attitude_follows_commanded_acceleration() -> None:
    cfg = MultirotorConfig(initial_yaw_rad=0.0)
    m = Multirotor(cfg)
    fly(m, (0.0, 3.0, 0.0, 0.0), 0.3)  # accelerate to the left (+y)
    roll, pitch, yaw = rpy_from_rotation(m.w_R_b())
    # leaning left: body y axis points down-ish -> negative roll about x (FLU, Z-Y-X)
    assert roll < -math.radians(5.0)
    assert abs(pitch) < 1e-6 and abs(yaw) < 1e-9
    a = m.a_cmd
    assert math.tan(-roll) == pytest.approx(a[1] / (a[2] + GRAVITY_MPS2), rel=0.3)


@pytest.mark.parametrize("direction_deg", [0.0, 90.0, 225.0])
def test_wind_pushes_the_vehicle_downwind(direction_deg: float) -> None:
    u = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg))])
    # without integral action a hovering vehicle drifts with the wind until drag balances
    m = Multirotor(MultirotorConfig(disturbance_observer_bandwidth_per_s=0.0))
    w = (6.0 * u[0], 6.0 * u[1], 0.0)
    fly(m, (0.0, 0.0, 0.0, 0.0), 5.0, w)
    v = np.array(m.v[:2])
    assert v @ u > 0.05
    assert abs(v @ np.array([-u[1], u[0]])) < 1e-6
    # with the disturbance observer it is pushed downwind at first and then holds still
    m = Multirotor(MultirotorConfig())
    p0 = np.array(m.p[:2])
    rec = np.array(fly(m, (0.0, 0.0, 0.0, 0.0), 20.0, w))
    assert (np.array(m.p[:2]) - p0) @ u > 0.01
    assert np.hypot(*rec[-1, :2]) < 0.01


def test_wind_gusts_have_the_configured_intensity() -> None:
    wind = Wind(WindConfig(steady_speed_mps=3.0, direction_rad=0.0, gust_sigma_mps=1.0,
                           gust_length_scale_m=20.0), np.random.default_rng(0))
    samples = np.array([wind.step(DT, 5.0) for _ in range(300 * 400)])
    assert samples[:, 0].mean() == pytest.approx(3.0, abs=0.25)
    assert samples[:, 1].std() == pytest.approx(1.0, rel=0.25)
    assert samples[:, 2].std() == pytest.approx(0.3, rel=0.3)


def test_gimbal_pitch_is_rate_limited_and_reaches_the_command() -> None:
    cfg = GimbalConfig()
    g = Gimbal(cfg, np.random.default_rng(0))
    pitches = []
    for _ in range(round(1.5 / DT)):
        g.step(DT, 0.0)
        pitches.append(g.pitch_rad)
    rates = np.abs(np.diff(pitches)) / DT
    assert rates.max() <= cfg.max_pitch_rate_radps + 1e-9
    t_reach = np.argmax(np.array(pitches) <= 1e-9) * DT
    assert t_reach == pytest.approx(math.pi / 2 / cfg.max_pitch_rate_radps, abs=2 * DT)
    # stabilised: body attitude does not enter the reported angles
    ang = g.angles(np.eye(3), 0.3)
    assert (ang.roll_rad, ang.pitch_rad, ang.yaw_rad) == (0.0, pitches[-1], 0.0)


def test_fixed_camera_tilts_with_the_body() -> None:
    cfg = GimbalConfig(mode=GimbalMode.FIXED, fixed_pitch_rad=math.radians(45.0))
    g = Gimbal(cfg, np.random.default_rng(0))
    m = Multirotor(MultirotorConfig(initial_yaw_rad=1.0))
    fly(m, (5.0, 0.0, 0.0, 0.0), 0.4)  # pitching nose down to accelerate
    _, body_pitch, _ = rpy_from_rotation(m.w_R_b())
    ang = g.angles(m.w_R_b(), m.yaw)
    assert body_pitch > math.radians(5.0)
    assert ang.pitch_rad == pytest.approx(math.radians(45.0) + body_pitch, abs=1e-9)
    assert abs(ang.roll_rad) < 1e-9 and abs(ang.yaw_rad) < 1e-9
