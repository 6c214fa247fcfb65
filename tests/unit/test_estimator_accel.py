"""The deck filter's acceleration state (traffic accelerating and braking) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.estimator import (
    DeckVelocityEstimator,
    EstimatorConfig,
    accel_displacement_factors,
    process_model,
    turn_transition,
)
from deckland.control.intercept import predict_constant_turn, predict_turn_accel
from deckland.control.road_map import RoadMap, predict_on_road
from deckland.mission.config import MissionConfig

# the highway's filter (trial.ENDLESS_ROAD_MISSION)
HW_CV = EstimatorConfig(accel_sigma_mps2=2.5, position_sigma_m=0.4, prior_speed_mps=None)
HW_CA = EstimatorConfig(accel_sigma_mps2=2.5, position_sigma_m=0.4, prior_speed_mps=None,
                        jerk_sigma_mps3=2.0)
DT_S = 1.0 / 30.0


def _ramp_errors(cfg: EstimatorConfig, seed: int = 3) -> tuple[float, float, float]:
    """A deck at 10 m/s that accelerates at 0.5 m/s^2 from t = 3 s, measured with 5 cm noise.

    Returns the largest |velocity error| over t in [5, 8] s, the largest |error| of the position
    predicted 1 s ahead blind (from t in [5, 7] s), and the acceleration estimate at 8 s.
    """
    rng = np.random.default_rng(seed)
    est = DeckVelocityEstimator(cfg)
    x, v = 0.0, 10.0
    v_err, p_err = 0.0, 0.0
    for i in range(round(8.0 / DT_S) + 1):
        t = i * DT_S
        a = 0.5 if t >= 3.0 else 0.0
        if i > 0:
            a_prev = 0.5 if t - DT_S >= 3.0 else 0.0
            x += v * DT_S + 0.5 * a_prev * DT_S * DT_S
            v += a_prev * DT_S
        assert est.update(np.array([x + rng.normal(0.0, 0.05), 0.0]), t)
        if t >= 5.0:
            v_err = max(v_err, abs(float(est.velocity_w_mps[0]) - v))
        if 5.0 <= t <= 7.0:
            x_1s = x + v * 1.0 + 0.5 * a * 1.0
            p = est.position_w_m(t + 1.0)
            assert p is not None
            p_err = max(p_err, abs(float(p[0]) - x_1s))
    return v_err, p_err, float(est.acceleration_w_mps2[0])


def test_acceleration_state_tracks_an_accelerating_deck() -> None:
    v_cv, p_cv, a_cv = _ramp_errors(HW_CV)
    v_ca, p_ca, a_ca = _ramp_errors(HW_CA)
    # constant velocity lags the ramp by ~a / omega and its 1 s blind prediction by more
    assert v_cv > 0.2 and p_cv > 0.45
    assert a_cv == 0.0
    # the acceleration state: 2 s after the onset within 0.15 m/s and its prediction 0.3 m
    assert v_ca < 0.15
    assert p_ca < 0.3
    assert a_ca == pytest.approx(0.5, abs=0.15)


def test_constant_velocity_deck_gives_no_acceleration() -> None:
    rng = np.random.default_rng(5)
    est = DeckVelocityEstimator(HW_CA)
    for i in range(150):
        t = i * DT_S
        est.update(np.array([12.0 * t + rng.normal(0.0, 0.05), 1.0 + rng.normal(0.0, 0.05)]), t)
    assert est.velocity_w_mps == pytest.approx([12.0, 0.0], abs=0.1)
    assert np.hypot(*est.acceleration_w_mps2) < 0.15


def test_process_model_reduces_to_constant_velocity_and_integrates_acceleration() -> None:
    dt, w = 0.1, 0.3
    F4, Q4 = process_model(dt, w, 2.0, None)
    assert F4 == pytest.approx(turn_transition(dt, w))
    G = np.array([[0.5 * dt * dt, 0.0], [0.0, 0.5 * dt * dt], [dt, 0.0], [0.0, dt]])
    assert Q4 == pytest.approx(4.0 * G @ G.T)
    F6, Q6 = process_model(dt, 0.0, 2.0, 1.5)
    x = np.array([1.0, 2.0, 3.0, -1.0, 0.5, -0.2])
    y = F6 @ x  # p + v dt + a dt^2 / 2, v + a dt, a
    assert y == pytest.approx([1.0 + 0.3 + 0.0025, 2.0 - 0.1 - 0.001, 3.05, -1.02, 0.5, -0.2])
    # white jerk: the acceleration's variance grows by q_j dt, the position's block is the CV one
    assert Q6[4, 4] == pytest.approx(1.5**2 * dt * dt)
    assert np.all(np.linalg.eigvalsh(Q6) >= -1e-15)
    # the prediction of the filter's position includes a t^2 / 2, its velocity a t
    est = DeckVelocityEstimator(HW_CA)
    est.update(np.array([0.0, 0.0]), 0.0)
    est._x[2:] = [10.0, 0.0, 1.0, 0.0]
    assert est.position_w_m(2.0) == pytest.approx([20.0 + 2.0, 0.0])
    assert est.velocity_at_w_mps(2.0) == pytest.approx([12.0, 0.0])


def test_constant_velocity_filter_is_unchanged_by_the_option() -> None:
    # the 4-state filter (every family but the highway) gives the same numbers as before:
    # its velocity at any time is its state's, its acceleration zero
    rng = np.random.default_rng(9)
    est = DeckVelocityEstimator(HW_CV)
    for i in range(60):
        t = i * DT_S
        est.update(np.array([5.0 * t + rng.normal(0.0, 0.05), 0.0]), t)
    assert est.velocity_at_w_mps(10.0) == pytest.approx(est.velocity_w_mps)
    assert est.acceleration_w_mps2 == pytest.approx([0.0, 0.0])
    p = est.position_w_m(3.0)
    assert p is not None
    assert p == pytest.approx(est._x[:2] + est._x[2:] * (3.0 - 59 * DT_S))


def test_predict_on_road_with_acceleration_and_a_stop() -> None:
    road = RoadMap.from_polyline([[0.0, 0.0], [200.0, 0.0]], closed=False)
    p, v = predict_on_road(road, [10.0, 1.0], [4.0, 0.3], 2.0, accel_w_mps2=[0.5, 0.0])
    assert p == pytest.approx([10.0 + 8.0 + 1.0, 1.0])
    assert v == pytest.approx([5.0, 0.3])
    # braking at 2 m/s^2 from 4 m/s stops after 2 s and 4 m: it does not reverse
    p, v = predict_on_road(road, [10.0, 0.0], [4.0, 0.0], 3.0, accel_w_mps2=[-2.0, 0.0])
    assert p == pytest.approx([14.0, 0.0])
    assert v == pytest.approx([0.0, 0.0], abs=1e-12)
    with pytest.raises(ValueError, match="accel_w_mps2"):
        predict_on_road(road, [10.0, 0.0], [4.0, 0.0], 1.0, accel_w_mps2=[math.nan, 0.0])


def test_jerk_option_is_checked() -> None:
    with pytest.raises(ValueError, match="jerk_sigma_mps3"):
        EstimatorConfig(jerk_sigma_mps3=0.0)
    with pytest.raises(ValueError, match="accel_prior_sigma_mps2"):
        EstimatorConfig(accel_prior_sigma_mps2=-1.0)
    with pytest.raises(ValueError, match="estimator_jerk_sigma_mps3"):
        MissionConfig(estimator_jerk_sigma_mps3=-1.0)
    assert MissionConfig(estimator_jerk_sigma_mps3=2.0).estimator_config().state_size == 6
    assert MissionConfig().estimator_config().state_size == 4


def test_predict_turn_accel_closed_forms() -> None:
    # straight, accelerating along: p + v t + a t^2 / 2, v + a t
    p, v = predict_turn_accel([1.0, 2.0], [10.0, 0.0], [0.5, 0.0], 0.0, 2.0)
    assert p == pytest.approx([1.0 + 20.0 + 1.0, 2.0])
    assert v == pytest.approx([11.0, 0.0])
    # an acceleration across the velocity is the turn's own: not integrated again
    p, v = predict_turn_accel([0.0, 0.0], [10.0, 0.0], [0.0, 3.0], 0.0, 1.0)
    assert p == pytest.approx([10.0, 0.0]) and v == pytest.approx([10.0, 0.0])
    # turning at constant speed: the constant-turn closed form (a circle of radius v / w)
    w, r = 0.05, 14.0 / 0.05
    p, v = predict_turn_accel([0.0, 0.0], [14.0, 0.0], [0.0, 0.0], w, 1.0)
    assert p == pytest.approx([r * math.sin(w), r * (1.0 - math.cos(w))])
    assert v == pytest.approx(predict_constant_turn([0.0, 0.0], [14.0, 0.0], w, 1.0)[1])
    # a 50 km/h deck entering a 300 m curve drifts 0.32 m sideways in a 1 s blind final, which
    # a straight prediction misses
    p_turn, _ = predict_turn_accel([0.0, 0.0], [13.9, 0.0], [0.0, 0.0], 13.9 / 300.0, 1.0)
    assert p_turn[1] == pytest.approx(0.5 * 13.9**2 / 300.0, rel=1e-3)
    # braking while turning: speed and arc shrink together
    p, v = predict_turn_accel([0.0, 0.0], [10.0, 0.0], [-0.5, 0.0], w, 1.0)
    assert float(np.hypot(*v)) == pytest.approx(9.5)
    with pytest.raises(ValueError, match="accel_w_mps2"):
        predict_turn_accel([0.0, 0.0], [1.0, 0.0], [math.inf, 0.0], 0.0, 1.0)


def test_singer_factors_integrate_a_decaying_acceleration() -> None:
    # k_v = int_0^t e^(-s/tau) ds, k_p = int_0^t k_v(s) ds (midpoint sums of the closed form)
    tau, t = 2.0, 1.3
    s = (np.arange(200000) + 0.5) * (t / 200000)
    k_v_num = float(np.sum(np.exp(-s / tau)) * (t / 200000))
    k_p_num = float(np.sum(tau * (1.0 - np.exp(-s / tau))) * (t / 200000))
    k_p, k_v = accel_displacement_factors(t, tau)
    assert k_v == pytest.approx(k_v_num, rel=1e-8)
    assert k_p == pytest.approx(k_p_num, rel=1e-8)
    # held constant: dt^2 / 2, dt; a very long time constant tends to it
    assert accel_displacement_factors(t, None) == pytest.approx((0.5 * t * t, t))
    assert accel_displacement_factors(t, 1e3) == pytest.approx(
        (0.5 * t * t - t**3 / 6e3, t - t * t / 2e3), rel=1e-6)
    # the transition decays the acceleration state by e^(-dt/tau)
    F, _ = process_model(0.1, 0.0, 1.0, 1.0, tau)
    assert F[4, 4] == pytest.approx(math.exp(-0.05)) and F[5, 5] == F[4, 4]
    with pytest.raises(ValueError, match="accel_time_constant_s"):
        EstimatorConfig(jerk_sigma_mps3=1.0, accel_time_constant_s=0.0)
    with pytest.raises(ValueError, match="estimator_accel_time_constant_s"):
        MissionConfig(estimator_accel_time_constant_s=-2.0)


def _ramp_end_overshoot(cfg: EstimatorConfig) -> float:
    """Largest velocity error after a 3 s ramp of 0.5 m/s^2 ends (t in [6, 9] s), m/s."""
    rng = np.random.default_rng(1)
    est = DeckVelocityEstimator(cfg)
    x, v, worst = 0.0, 10.0, 0.0
    for i in range(round(9.0 / DT_S) + 1):
        t = i * DT_S
        if i > 0:
            a = 0.5 if 3.0 <= t - DT_S < 6.0 else 0.0
            x += v * DT_S + 0.5 * a * DT_S * DT_S
            v += a * DT_S
        est.update(np.array([x + rng.normal(0.0, 0.05), 0.0]), t)
        if t >= 6.0:
            worst = max(worst, abs(float(est.velocity_w_mps[0]) - v))
    return worst


def test_decaying_acceleration_overshoots_less_when_the_manoeuvre_ends() -> None:
    # a curve's centripetal acceleration (or the traffic's) ends: a held acceleration state
    # carries it on, a decaying one (tau 2 s, the highway's) lets go
    held = _ramp_end_overshoot(HW_CA)
    singer = _ramp_end_overshoot(
        EstimatorConfig(accel_sigma_mps2=2.5, position_sigma_m=0.4, prior_speed_mps=None,
                        jerk_sigma_mps3=2.0, accel_time_constant_s=2.0))
    assert singer < 0.7 * held
    assert singer < 0.15
