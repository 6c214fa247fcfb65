"""control.intercept against analytic cases (bang-bang rendezvous, intercept, PN, CTRV)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.intercept import (
    G_MPS2,
    Feasibility,
    InterceptLimits,
    closing_speed_limit_mps,
    curve_feed_forward_w,
    intercept_feasibility,
    intercept_time_s,
    moving_start_gap_m,
    pn_acceleration_w,
    predict_constant_turn,
    rendezvous_velocity_w,
)


def test_limits_acceleration_from_tilt() -> None:
    lim = InterceptLimits(accel_fraction=1.0)
    assert lim.max_accel_mps2 == pytest.approx(G_MPS2 * math.tan(math.radians(35.0)))
    assert lim.max_accel_mps2 == pytest.approx(6.867, abs=1e-3)
    for bad in ({"max_speed_mps": 0.0}, {"accel_fraction": 1.5}, {"max_tilt_rad": 2.0},
                {"speed_margin_mps": 20.0}, {"close_gain_per_s": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            InterceptLimits(**bad)  # type: ignore[arg-type]


def test_feasibility_refuses_a_deck_faster_than_the_uav() -> None:
    lim = InterceptLimits()  # 17 m/s, 1 m/s margin
    assert intercept_feasibility([13.9, 0.0], lim) is Feasibility.FEASIBLE
    assert intercept_feasibility([0.0, 16.5], lim) is Feasibility.TARGET_TOO_FAST
    assert intercept_feasibility([20.0, 0.0], lim) is Feasibility.TARGET_TOO_FAST
    assert intercept_feasibility([math.nan, 0.0], lim) is Feasibility.NO_ESTIMATE


def test_closing_speed_limit_reaches_the_speed_limit_exactly() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = rng.uniform(-10, 10, 2)
        u = rng.normal(size=2)
        c = closing_speed_limit_mps(v, u, 17.0)
        un = u / np.linalg.norm(u)
        assert np.linalg.norm(v + c * un) == pytest.approx(17.0, abs=1e-9)
    # along the road behind a 13.9 m/s deck: 17 - 13.9 left
    assert closing_speed_limit_mps([13.9, 0.0], [1.0, 0.0], 17.0) == pytest.approx(3.1)
    assert closing_speed_limit_mps([20.0, 0.0], [0.0, 1.0], 17.0) == 0.0
    assert closing_speed_limit_mps([1.0, 0.0], [0.0, 0.0], 17.0) == 0.0


def test_rendezvous_law_is_the_bang_bang_braking_curve() -> None:
    lim = InterceptLimits(accel_fraction=0.5, close_gain_per_s=100.0)
    a = lim.max_accel_mps2
    v_t = np.array([10.0, 0.0])
    for d in (0.5, 2.0, 5.0):
        v = rendezvous_velocity_w([d, 0.0], v_t, lim)
        assert v[0] - 10.0 == pytest.approx(min(math.sqrt(2 * a * d), 7.0))
        assert v[1] == 0.0
    assert rendezvous_velocity_w([0.0, 0.0], v_t, lim) == pytest.approx(v_t)
    # far: the ground speed limit binds, in any direction
    v = rendezvous_velocity_w([30.0, 40.0], v_t, lim)
    assert np.linalg.norm(v) == pytest.approx(17.0)
    # linear near the deck
    lin = InterceptLimits(close_gain_per_s=1.0)
    assert rendezvous_velocity_w([0.1, 0.0], v_t, lin)[0] == pytest.approx(10.1)


def test_rendezvous_closed_loop_arrives_in_bang_bang_time() -> None:
    # a point mass tracking the command with bounded acceleration reaches a deck 20 m ahead at
    # its speed; the time is the analytic bang-bang-with-cruise time (no gain limit)
    lim = InterceptLimits(accel_fraction=0.5, close_gain_per_s=50.0)
    a = lim.max_accel_mps2
    vt = 10.0
    d0 = 20.0
    p_u, v_u, p_t = 0.0, vt, d0
    dt = 1e-3
    t = 0.0
    while t < 20.0:
        cmd = rendezvous_velocity_w([p_t - p_u, 0.0], [vt, 0.0], lim)[0]
        v_u += float(np.clip((cmd - v_u) / dt, -a, a)) * dt
        p_u += v_u * dt
        p_t += vt * dt
        t += dt
        if p_t - p_u < 0.05:
            break
    # relative motion: accelerate to the 7 m/s closing cap, cruise, brake: T = d/c + c/a,
    # less the last 5 cm of braking, sqrt(2 * 0.05 / a)
    c = 17.0 - vt
    t_analytic = d0 / c + c / a - math.sqrt(2 * 0.05 / a)
    assert t == pytest.approx(t_analytic, rel=0.01)
    assert v_u - vt == pytest.approx(math.sqrt(2 * a * 0.05), abs=0.05)  # on the braking curve


def test_intercept_time_quadratic() -> None:
    # deck ahead running away: T = d / (s - v)
    assert intercept_time_s([20.0, 0.0], [13.9, 0.0], 17.0) == pytest.approx(20.0 / 3.1)
    # crossing at right angles: (s T)^2 = d^2 + (v T)^2
    t = intercept_time_s([30.0, 0.0], [0.0, 5.0], 10.0)
    assert t == pytest.approx(30.0 / math.sqrt(100.0 - 25.0))
    assert t is not None
    r, v = np.array([30.0, 0.0]), np.array([0.0, 5.0])
    assert np.linalg.norm(r + v * t) == pytest.approx(10.0 * t)
    assert intercept_time_s([20.0, 0.0], [17.0, 0.0], 17.0) is None
    assert intercept_time_s([20.0, 0.0], [-17.0, 0.0], 17.0) == pytest.approx(20.0 / 34.0)
    assert intercept_time_s([20.0, 0.0], [25.0, 0.0], 17.0) is None
    assert intercept_time_s([0.0, 0.0], [5.0, 0.0], 17.0) == 0.0


def test_proportional_navigation() -> None:
    # r = (10, 0), v_r = (-5, 1): lambda_dot = 0.1 rad/s, V_c = 5 m/s, a = N V_c lambda_dot
    a = pn_acceleration_w([10.0, 0.0], [-5.0, 1.0], 3.0)
    assert a == pytest.approx([0.0, 1.5])
    # collision course (constant bearing): no command
    assert pn_acceleration_w([10.0, 5.0], [-2.0, -1.0]) == pytest.approx([0.0, 0.0])
    assert pn_acceleration_w([0.0, 0.0], [1.0, 1.0]) == pytest.approx([0.0, 0.0])
    # acceleration perpendicular to the line of sight
    a = pn_acceleration_w([3.0, 4.0], [-1.0, 2.0])
    assert float(a @ np.array([3.0, 4.0])) == pytest.approx(0.0, abs=1e-12)


def test_constant_turn_prediction_stays_on_the_circle() -> None:
    v, w = np.array([10.0, 0.0]), 10.0 / 300.0  # 10 m/s on a 300 m left curve
    centre = np.array([0.0, 300.0])
    for t in (0.5, 3.0, 20.0, 2 * math.pi / w):
        p, vv = predict_constant_turn([0.0, 0.0], v, w, t)
        assert np.linalg.norm(p - centre) == pytest.approx(300.0, abs=1e-9)
        assert np.linalg.norm(vv) == pytest.approx(10.0)
        assert math.atan2(vv[1], vv[0]) == pytest.approx(math.remainder(w * t, 2 * math.pi),
                                                         abs=1e-9)
    p, _ = predict_constant_turn([0.0, 0.0], v, w, 2 * math.pi / w)
    assert p == pytest.approx([0.0, 0.0], abs=1e-9)
    # straight limit and continuity in the turn rate
    p0, v0 = predict_constant_turn([1.0, 2.0], v, 0.0, 2.0)
    assert p0 == pytest.approx([21.0, 2.0]) and v0 == pytest.approx(v)
    p1, _ = predict_constant_turn([1.0, 2.0], v, 1e-7, 2.0)
    assert p1 == pytest.approx(p0, abs=1e-5)
    with pytest.raises(ValueError, match="yaw_rate_radps"):
        predict_constant_turn([0.0, 0.0], v, math.nan, 1.0)
    ff = curve_feed_forward_w(v, w, 0.5)
    assert ff == pytest.approx(10.0 * np.array([math.cos(w * 0.5), math.sin(w * 0.5)]))


def test_moving_start_gap_matches_speed_at_the_meeting() -> None:
    v, a = 13.9, 4.0
    gap = moving_start_gap_m(v, a)
    assert gap == pytest.approx(v * v / (2 * a))
    t = v / a  # UAV reaches V; the deck, gap behind at V, is then level with it
    assert 0.5 * a * t * t == pytest.approx(-gap + v * t)
    with pytest.raises(ValueError, match="accel_mps2"):
        moving_start_gap_m(10.0, 0.0)
    with pytest.raises(ValueError, match="target_speed_mps"):
        moving_start_gap_m(-1.0, 1.0)
