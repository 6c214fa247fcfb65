"""The mission's defences against the crash mechanisms of the faults family (issue 12).

Each test checks one predicate on analytic cases: the blind final's drift-aware commitment
(long blind phases: frozen or dark camera, wind gusts), the deck track's innovation distance and
its velocity shift (a second deck-like circle; an odometry velocity-bias step), and the
fusion rules of the belief (stale odometry; an odometry gap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from deckland._validate import FloatArray
from deckland.control.estimator import INNOVATION_GATE_D2, DeckVelocityEstimator, EstimatorConfig
from deckland.control.guidance import (
    ServoFeatures,
    blind_committed,
    blind_contact_time_s,
    blind_final_command,
)
from deckland.mission.config import MissionConfig
from deckland.mission.odometry import (
    fusable_detection,
    odometry_velocity_step_w,
    yaw_jump_is_step,
    yaw_rate_bound_radps,
)


@dataclass(frozen=True)
class BlindBelief:
    position_w_m: FloatArray | None = field(default_factory=lambda: np.array([0.0, 0.0, 2.0]))
    yaw_rad: float = 0.0
    deck_velocity_w_mps: FloatArray = field(default_factory=lambda: np.array([4.0, 0.0]))
    deck_relative_w_m: FloatArray | None = field(default_factory=lambda: np.array([0.2, 0.0]))
    deck_relative_lagged_w_m: FloatArray | None = None
    deck_relative_velocity_w_mps: FloatArray | None = field(default_factory=lambda: np.zeros(2))
    height_above_deck_m: float = 1.0
    servo_features: ServoFeatures | None = None
    lost_s: float = 0.0
    landing_curve_change_per_m: float = 0.0
    landing_curvature_per_m: float = 0.0


PARAMS = replace(
    MissionConfig().guidance_params(), commit_offset_m=0.3, blind_drift_mps=0.2,
    contact_max_offset_m=0.45, lidar_landing_height_m=0.6, blind_descent_mps=1.0,
    touchdown_descent_mps=1.6,
)


def test_blind_contact_time_is_blind_then_touchdown_descent() -> None:
    # 0.4 m at 1 m/s, then 0.6 m at 1.6 m/s
    assert blind_contact_time_s(1.0, 0.6, 1.0, 1.6) == pytest.approx(0.4 + 0.375)
    # below the landing height: only the touchdown's descent
    assert blind_contact_time_s(0.3, 0.6, 1.0, 1.6) == pytest.approx(0.3 / 1.6)
    assert blind_contact_time_s(-0.1, 0.6, 1.0, 1.6) == 0.0
    assert math.isnan(blind_contact_time_s(math.nan, 0.6, 1.0, 1.6))
    assert math.isnan(blind_contact_time_s(1.0, 0.6, 0.0, 1.6))


def test_blind_commitment_counts_the_drift_of_the_unseen_time() -> None:
    b = BlindBelief()
    # 0.2 m offset + 0.2 m/s * (0 + 0.775 s) = 0.355 m <= 0.45 m: commit
    assert blind_committed(b, PARAMS)
    # the deck unseen for 0.5 s already: 0.2 + 0.2 * 1.275 = 0.455 m > 0.45 m: hold
    assert not blind_committed(replace(b, lost_s=0.5), PARAMS)
    # the limit exactly: lost_s such that 0.2 + 0.2 * (lost + 0.775) = 0.45
    edge = (0.45 - 0.2) / 0.2 - 0.775
    assert blind_committed(replace(b, lost_s=edge - 1e-6), PARAMS)
    assert not blind_committed(replace(b, lost_s=edge + 1e-6), PARAMS)
    # no drift margin: only the predicted offset counts (0.2 <= 0.3)
    assert blind_committed(replace(b, lost_s=5.0), replace(PARAMS, blind_drift_mps=0.0))
    # the predicted offset itself beyond commit_offset_m: never
    far = replace(b, deck_relative_w_m=np.array([0.25, 0.2]))
    assert not blind_committed(far, replace(PARAMS, blind_drift_mps=0.0))
    # no odometry: no dead reckoning, never blind
    assert not blind_committed(replace(b, position_w_m=None), PARAMS)


def test_blind_final_holds_height_when_the_drift_would_miss_the_deck() -> None:
    b = BlindBelief()
    assert blind_final_command(b, PARAMS)[2] == pytest.approx(-1.0)
    assert blind_final_command(replace(b, lost_s=0.8), PARAMS)[2] == pytest.approx(0.0)


def test_a_detection_after_stale_odometry_is_not_fused() -> None:
    assert fusable_detection(10.00, 10.02)  # frame older than the odometry (normal)
    assert fusable_detection(10.10, 10.00)  # 0.1 s ahead: the limit
    assert not fusable_detection(10.11, 10.00)  # an odometry dropout
    assert not fusable_detection(math.nan, 10.0)


def test_odometry_velocity_steps_beyond_the_tilt_limit() -> None:
    a_max = 9.81 * math.tan(math.radians(35.0))  # 6.87 m/s^2
    v0 = np.array([-2.5, 3.0, 0.1])
    # a physical change in 20 ms: at most 0.137 m/s + 0.3 m/s margin
    np.testing.assert_array_equal(
        odometry_velocity_step_w(v0, v0 + np.array([0.3, 0.0, 0.0]), 0.02, a_max), [0.0, 0.0])
    # a bias of 0.945 m/s appearing between two stamps is returned whole
    step = 0.945 * np.array([math.cos(-0.12), math.sin(-0.12), 0.0])
    np.testing.assert_allclose(odometry_velocity_step_w(v0, v0 + step, 0.02, a_max), step[:2])
    # over a 1 s gap the same change is physically possible
    np.testing.assert_array_equal(odometry_velocity_step_w(v0, v0 + step, 1.0, a_max), [0, 0])
    np.testing.assert_array_equal(odometry_velocity_step_w(v0, v0 + step, 0.0, a_max), [0, 0])


def _tracked_estimator() -> DeckVelocityEstimator:
    est = DeckVelocityEstimator(EstimatorConfig(prior_speed_mps=None))
    for k in range(20):
        t = 0.05 * k
        assert est.update(np.array([4.0 * t, 1.0]), t)
    return est


def test_innovation_distance_is_the_gate_of_update() -> None:
    est = _tracked_estimator()
    t = 1.0
    on_track = np.array([4.0 * t, 1.0])
    assert est.innovation_d2(on_track, t) == pytest.approx(0.0, abs=1e-3)
    # a second circle 2.5 m beside the deck: far outside the gate, and update rejects it
    other = on_track + np.array([0.0, 2.5])
    d2 = est.innovation_d2(other, t)
    assert d2 > 10.0 * INNOVATION_GATE_D2
    before = est.n_updates
    assert not est.update(other, t)
    assert est.n_updates == before
    # inside the gate: update takes it
    assert est.innovation_d2(on_track + np.array([0.0, 0.05]), t) < INNOVATION_GATE_D2
    # no track, out of order or non-finite: NaN
    assert math.isnan(DeckVelocityEstimator(EstimatorConfig()).innovation_d2(on_track, t))
    assert math.isnan(est.innovation_d2(on_track, 0.5))
    assert math.isnan(est.innovation_d2(np.array([np.nan, 0.0]), t))


def test_shift_velocity_moves_only_the_velocity() -> None:
    est = _tracked_estimator()
    v = est.velocity_w_mps
    p = est.position_w_m(0.95)
    assert est.shift_velocity(np.array([-0.9, 0.1]))
    np.testing.assert_allclose(est.velocity_w_mps, v + np.array([-0.9, 0.1]))
    np.testing.assert_allclose(est.position_w_m(0.95), p)
    assert not est.shift_velocity(np.array([np.inf, 0.0]))
    np.testing.assert_allclose(est.velocity_w_mps, v + np.array([-0.9, 0.1]))


def test_a_compass_step_beyond_the_yaw_rate_limit() -> None:
    rate = math.radians(100.0)  # the vehicle's yaw-rate limit
    dt = 1.0 / 30.0  # odometry as the mission sees it (one message a tick)
    # at most 1.745 * 0.0333 + 0.05 = 0.108 rad: a turn
    assert not yaw_jump_is_step(0.10, dt, rate)
    assert not yaw_jump_is_step(-0.10, dt, rate)
    # the faults family's smallest steps (0.1-0.35 rad) above that: steps
    assert yaw_jump_is_step(-0.1307, dt, rate)
    assert yaw_jump_is_step(0.35, dt, rate)
    # over a longer gap the same change can be a turn
    assert not yaw_jump_is_step(0.35, 0.2, rate)
    assert not yaw_jump_is_step(0.35, 0.0, rate)
    assert not yaw_jump_is_step(math.nan, dt, rate)


def test_the_yaw_rate_bound_follows_the_commands() -> None:
    limit = math.radians(150.0)
    # a 1 rad/s command raises the bound at once; it decays with 0.5 s after the command stops
    b = yaw_rate_bound_radps(0.0, 1.0, 1.0 / 30.0, limit)
    assert b == pytest.approx(1.0)
    b = yaw_rate_bound_radps(b, 0.0, 0.5, limit)
    assert b == pytest.approx(math.exp(-1.0))
    # never beyond the vehicle's limit; unknown inputs give the limit
    assert yaw_rate_bound_radps(0.0, 5.0, 0.03, limit) == pytest.approx(limit)
    assert yaw_rate_bound_radps(0.0, math.nan, 0.03, limit) == pytest.approx(limit)
    # holding yaw (servo): a -0.136 rad compass step in 40 ms is far beyond 0.5 rad/s of slack
    assert yaw_jump_is_step(-0.136, 0.04, 0.0 + 0.5)
    assert not yaw_jump_is_step(-0.136, 0.04, limit)  # the bare limit would miss it
