"""mission.path: the deck's speed, course and turn rate from its track (analytic paths)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.intercept import predict_constant_turn
from deckland.mission.path import DeckPathConfig, DeckPathEstimator


def _circle(t: float, v: float = 13.9, r: float = 300.0) -> np.ndarray:
    w = v / r
    return np.array([r * math.sin(w * t), r * (1.0 - math.cos(w * t))])  # left turn from 0


def test_exact_curve_gives_speed_course_and_turn_rate() -> None:
    est = DeckPathEstimator()
    for k in range(60):
        assert est.update(_circle(k / 30.0), k / 30.0)
    p = est.path
    assert p is not None
    t = 59 / 30.0
    assert p.speed_mps == pytest.approx(13.9, rel=1e-3)
    assert p.yaw_rate_radps == pytest.approx(13.9 / 300.0, rel=0.02)
    assert p.curvature_per_m == pytest.approx(1.0 / 300.0, rel=0.02)
    assert p.course_rad == pytest.approx(13.9 / 300.0 * t, abs=1e-3)
    # a quadratic has no jerk: at the window end the bias is about v w^2 * window / 2 (0.02)
    assert p.along_accel_mps2 == pytest.approx(0.0, abs=13.9 * (13.9 / 300) ** 2)
    assert not est.diverged
    # its prediction agrees with the constant-turn model a second ahead
    pred = est.predict_w_m(t + 1.0)
    assert pred is not None
    assert pred == pytest.approx(_circle(t + 1.0), abs=0.05)
    ctrv, _ = predict_constant_turn(p.position_w_m, p.velocity_w_mps, p.yaw_rate_radps, 1.0)
    assert ctrv == pytest.approx(_circle(t + 1.0), abs=0.02)


def test_braking_on_a_straight() -> None:
    est = DeckPathEstimator()
    for k in range(45):
        t = k / 30.0
        est.update([15.0 * t - 0.25 * t * t, 2.0], t)  # braking at 0.5 m/s^2
    p = est.path
    assert p is not None
    assert p.along_accel_mps2 == pytest.approx(-0.5, abs=1e-6)
    assert p.speed_mps == pytest.approx(15.0 - 0.5 * 44 / 30.0, abs=1e-6)
    assert p.yaw_rate_radps == pytest.approx(0.0, abs=1e-9)


def test_noisy_track_within_expected_error() -> None:
    rng = np.random.default_rng(5)
    errs_v, errs_w = [], []
    for _ in range(30):
        est = DeckPathEstimator()
        for k in range(45):
            est.update(_circle(k / 30.0) + rng.normal(0.0, 0.1, 2), k / 30.0)
        p = est.path
        assert p is not None
        errs_v.append(p.speed_mps - 13.9)
        errs_w.append(p.yaw_rate_radps - 13.9 / 300.0)
    assert np.sqrt(np.mean(np.square(errs_v))) < 0.4
    assert np.sqrt(np.mean(np.square(errs_w))) < 0.05


def test_jumps_are_rejected_and_a_diverging_track_is_flagged() -> None:
    est = DeckPathEstimator(DeckPathConfig(diverge_count=3))
    for k in range(30):
        est.update([10.0 * k / 30.0, 0.0], k / 30.0)
    assert est.path is not None
    assert not est.update([50.0, 0.0], 1.01)  # a distractor 49 m off
    assert not est.diverged
    assert est.update([10.0 * 31 / 30.0, 0.0], 31 / 30.0)  # back on the track: streak reset
    for k in range(32, 35):
        assert not est.update([10.0 * k / 30.0, 8.0], k / 30.0)
    assert est.diverged
    est.reset()
    assert est.path is None and not est.diverged


def test_bad_input_is_ignored() -> None:
    est = DeckPathEstimator()
    assert est.update([0.0, 0.0], 1.0)
    assert not est.update([1.0, 0.0], 0.5)  # time going backwards
    assert not est.update([math.nan, 0.0], 2.0)
    assert not est.update([1.0, 0.0], math.inf)
    assert est.path is None  # too few samples
    assert est.predict_w_m(3.0) is None
    with pytest.raises(ValueError, match="min_samples"):
        DeckPathConfig(min_samples=2)
    with pytest.raises(ValueError, match="min_span_s"):
        DeckPathConfig(window_s=0.5, min_span_s=0.6)


def test_after_a_gap_longer_than_the_window_the_fit_starts_over() -> None:
    # a braking deck, unseen for 2 s (it passed under the UAV): the stale quadratic would
    # predict it 2 * 0.5 * 2^2 / 2 = 2 m off (the 2 m gate); it is re-acquired, not diverged
    est = DeckPathEstimator(DeckPathConfig(diverge_count=2))
    for k in range(45):
        t = k / 30.0
        est.update([15.0 * t - 0.5 * t * t, 0.0], t)
    t_back = 44 / 30.0 + 2.0
    for k in range(10):
        t = t_back + k / 30.0
        assert est.update([15.0 * t - 0.5 * t * t + 3.0, 0.5], t)  # 3 m off the old track
    assert not est.diverged
    assert est.path is None or est.path.samples <= 10
    # within the window a jump still counts toward divergence
    t = t_back + 10 / 30.0
    assert not est.update([15.0 * t - 0.5 * t * t + 10.0, 0.5], t)
    assert not est.update([15.0 * t - 0.5 * t * t + 10.0, 0.5], t + 1 / 30.0)
    assert est.diverged
