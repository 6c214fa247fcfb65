"""Detections whose ring leaves the frame: the geometric test and their weight in the filter.

Oracles: the axis-aligned extents of an ellipse (analytic), a filter whose measurement
sigma is scaled equals one configured with the scaled sigma, and the steady-state lag of a
constant-velocity Kalman filter behind a constant deceleration (its continuous-time limit).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deckland.control.deck_geometry import ellipse_leaves_frame
from deckland.control.estimator import DeckVelocityEstimator, EstimatorConfig
from deckland.mission.config import MissionConfig


def test_circle_inside_and_beyond_each_border() -> None:
    assert not ellipse_leaves_frame((320, 180), (200, 200), 0.0, 640, 360)
    assert not ellipse_leaves_frame((320, 180), (360, 360), 0.0, 640, 360)  # touches, not beyond
    assert ellipse_leaves_frame((320, 180), (362, 362), 0.0, 640, 360)
    assert ellipse_leaves_frame((50, 180), (102, 60), 0.0, 640, 360)  # left
    assert ellipse_leaves_frame((600, 180), (82, 60), 0.0, 640, 360)  # right
    assert ellipse_leaves_frame((320, 20), (60, 42), 0.0, 640, 360)  # top
    assert ellipse_leaves_frame((320, 340), (60, 42), 0.0, 640, 360)  # bottom


def test_rotated_ellipse_extent_is_the_analytic_one() -> None:
    # semi-axes 150 and 50 at 30 deg: half-height sqrt(150^2 sin^2 + 50^2 cos^2) = 90.14 px
    hy = math.sqrt(150**2 * 0.25 + 50**2 * 0.75)
    assert not ellipse_leaves_frame((320, hy + 0.01), (300, 100), 30.0, 640, 360)
    assert ellipse_leaves_frame((320, hy - 0.01), (300, 100), 30.0, 640, 360)
    # the same ellipse unrotated is only 50 px high
    assert not ellipse_leaves_frame((320, 51), (300, 100), 0.0, 640, 360)
    assert ellipse_leaves_frame((320, 180), (np.nan, 100), 0.0, 640, 360)


def test_scaled_sigma_equals_a_filter_with_that_sigma() -> None:
    base = EstimatorConfig(position_sigma_m=0.15)
    scaled = dataclasses.replace(base, position_sigma_m=0.45)
    a, b = DeckVelocityEstimator(base), DeckVelocityEstimator(scaled)
    rng = np.random.default_rng(3)
    for k in range(12):
        z = np.array([4.0 * k / 30.0, 0.2]) + rng.normal(0.0, 0.05, 2)
        if k < 6:  # the same first half
            a.update(z, k / 30.0)
            b.update(z, k / 30.0)
            b._P = a._P.copy()  # align the two states for the comparison
            b._x = a._x.copy()
        else:
            a.update(z, k / 30.0, sigma_scale=3.0)
            b.update(z, k / 30.0)
            assert a.velocity_w_mps == pytest.approx(b.velocity_w_mps, abs=1e-12)
    # below 1: a more precise measurement, the filter with that sigma
    fine = dataclasses.replace(base, position_sigma_m=0.03)
    e, f = DeckVelocityEstimator(base), DeckVelocityEstimator(fine)
    for k in range(8):
        z = np.array([4.0 * k / 30.0, 0.1 * k]) + rng.normal(0.0, 0.01, 2)
        if k == 0:
            e.update(z, 0.0)
            f.update(z, 0.0)
            f._P, f._x = e._P.copy(), e._x.copy()
            continue
        e.update(z, k / 30.0, sigma_scale=0.2)
        f.update(z, k / 30.0)
        assert e.velocity_w_mps == pytest.approx(f.velocity_w_mps, abs=1e-12)
    # not positive or non-finite counts as 1
    c, d = DeckVelocityEstimator(base), DeckVelocityEstimator(base)
    for k in range(5):
        z = np.array([k / 30.0, 0.0])
        c.update(z, k / 30.0, sigma_scale=0.0)
        d.update(z, k / 30.0, sigma_scale=math.nan)
    assert c.velocity_w_mps == pytest.approx(d.velocity_w_mps, abs=0.0)


def test_height_sigma_scale() -> None:
    from deckland.mission.belief import height_sigma_scale

    assert height_sigma_scale(1.5, 3.0) == pytest.approx(0.5)
    assert height_sigma_scale(0.3, 3.0) == pytest.approx(0.2)  # the floor
    assert height_sigma_scale(5.0, 3.0) == 1.0
    assert height_sigma_scale(math.nan, 3.0) == 1.0
    assert height_sigma_scale(1.0, 0.0) == 1.0  # off
    with pytest.raises(ValueError, match="estimator_sigma_height_m"):
        MissionConfig(estimator_sigma_height_m=-1.0)


def test_config_refuses_a_scale_below_one() -> None:
    with pytest.raises(ValueError, match="cut_ring_sigma_scale"):
        MissionConfig(cut_ring_sigma_scale=0.5)


def test_default_close_range_sigma_follows_a_braking_deck() -> None:
    """The default mission's deck filter lags a braking deck as the steady-state filter does.

    A constant-velocity Kalman filter on positions (white acceleration ``sigma_a``, position
    sigma ``sigma_p``) follows a constant deceleration ``a`` with a steady velocity error of
    ``sqrt(2) a / omega``, ``omega = sqrt(sigma_a / sigma_p)`` (its continuous-time limit: the
    30 Hz filter is within a few percent). Close over the deck the default
    ``estimator_sigma_height_m`` shrinks the sigma to a fifth at 0.6 m: the lag falls by
    ``sqrt(5)`` (0.55 -> 0.24 m/s at 1 m/s^2), the figure 8's braking truck at touchdown.
    """
    from deckland.mission.belief import height_sigma_scale

    cfg = MissionConfig(use_speed_prior=False)
    ec = cfg.estimator_config()
    accel, v0, dt = -1.0, 6.0, 1.0 / 30.0
    lags = {}
    for height in (5.0, 0.6):
        scale = height_sigma_scale(height, cfg.estimator_sigma_height_m)
        est = DeckVelocityEstimator(ec)
        t_brake = 0.0
        for k in range(12 * 30):  # 2 s at constant speed, then 10 s of braking
            t = k * dt
            t_brake = max(t - 2.0, 0.0)
            x = v0 * t + 0.5 * accel * t_brake**2
            assert est.update(np.array([x, 0.0]), t, sigma_scale=scale)
        lag = float(est.velocity_w_mps[0]) - (v0 + accel * t_brake)
        omega = math.sqrt(ec.accel_sigma_mps2 / (scale * ec.position_sigma_m))
        assert lag == pytest.approx(-math.sqrt(2.0) * accel / omega, rel=0.1)
        lags[height] = lag
    assert lags[0.6] / lags[5.0] == pytest.approx(math.sqrt(0.2), rel=0.1)
