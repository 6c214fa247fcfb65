"""Per-state guidance laws (deckland.control.guidance) on hand-built beliefs, against algebra."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from deckland._validate import FloatArray
from deckland.control.guidance import (
    ServoFeatures,
    abort_command,
    blind_committed,
    blind_final_command,
    catch_up_velocity_w,
    curve_hold,
    deck_within,
    depth_scheduled_ibvs,
    descent_guard,
    final_descent,
    goto_hover_command,
    predicted_touchdown_offset_m,
    touchdown_command,
)
from deckland.control.tracker import TrackerGains
from deckland.mission.config import MissionConfig


@dataclass(frozen=True)
class FakeBelief:
    position_w_m: FloatArray | None = None
    yaw_rad: float = 0.0
    deck_velocity_w_mps: FloatArray = field(default_factory=lambda: np.array([4.0, 0.0]))
    deck_relative_w_m: FloatArray | None = None
    deck_relative_lagged_w_m: FloatArray | None = None
    deck_relative_velocity_w_mps: FloatArray | None = None
    height_above_deck_m: float = math.nan
    height_from_odometry: bool = False
    servo_features: ServoFeatures | None = None
    lost_s: float = 0.0
    deck_velocity_sigma_mps: float = 0.0
    landing_curve_change_per_m: float = 0.0
    landing_curvature_per_m: float = 0.0


PARAMS = MissionConfig().guidance_params()


def test_depth_schedule_raises_the_correction_to_the_metric_gain() -> None:
    # constant-L IBVS gives gain * Z*/Z per metre at depth Z: at Z = 3.8 m with gain 2.5 and
    # Z* = 0.38 m that is 0.25 /s, so a 1 /s target multiplies the correction by 4.
    ff = np.array([4.0, 0.0, 0.0, 0.0])
    cmd = ff + np.array([0.2, -0.1, -0.3, 0.05])
    p = replace(PARAMS, servo_horizontal_gain_per_s=1.0, servo_vertical_gain_per_s=0.5,
                servo_descent_max_mps=5.0)
    out = depth_scheduled_ibvs(cmd, ff, 3.8, 2.5, 0.38, p)
    np.testing.assert_allclose(out, [4.0 + 0.8, -0.4, -0.6, 0.05], atol=1e-12)
    # not aligned: the descent keeps the paper's law
    out = depth_scheduled_ibvs(cmd, ff, 3.8, 2.5, 0.38, p, fast_descent=False)
    assert out[2] == pytest.approx(-0.3)
    # near the landing pose (the law is already stronger than the target) nothing changes
    np.testing.assert_array_equal(depth_scheduled_ibvs(cmd, ff, 0.5, 2.5, 0.38, p), cmd)
    # unknown depth: unchanged; the descent cap always holds
    np.testing.assert_array_equal(depth_scheduled_ibvs(cmd, ff, math.nan, 2.5, 0.38, p), cmd)
    capped = replace(p, servo_descent_max_mps=0.25)
    assert depth_scheduled_ibvs(cmd, ff, 0.5, 2.5, 0.38, capped)[2] == pytest.approx(-0.25)


def test_depth_schedule_is_bounded() -> None:
    ff = np.zeros(4)
    cmd = np.array([0.01, 0.0, -0.01, 0.0])
    p = replace(PARAMS, servo_horizontal_gain_per_s=100.0, servo_vertical_gain_per_s=100.0)
    out = depth_scheduled_ibvs(cmd, ff, 50.0, 2.5, 0.38, p)
    np.testing.assert_allclose(out[:3], [0.1, 0.0, -0.1])  # at most 10 times


def test_predicted_touchdown_offset_carries_the_relative_velocity() -> None:
    b = FakeBelief(deck_relative_w_m=np.array([0.1, 0.0]),
                   deck_relative_velocity_w_mps=np.array([0.0, 0.4]), height_above_deck_m=0.5)
    # time to go 0.5 m / 1 m/s = 0.5 s: (0.1, 0.2)
    assert predicted_touchdown_offset_m(b, 1.0) == pytest.approx(math.hypot(0.1, 0.2))
    # the horizon is at most 1 s
    high = replace(b, height_above_deck_m=5.0)
    assert predicted_touchdown_offset_m(high, 1.0) == pytest.approx(math.hypot(0.1, 0.4))
    assert predicted_touchdown_offset_m(FakeBelief(), 1.0) == 0.0  # unknown counts as 0


def test_predicted_touchdown_offset_adds_the_vertical_response_time() -> None:
    b = FakeBelief(deck_relative_w_m=np.array([0.1, 0.0]),
                   deck_relative_velocity_w_mps=np.array([0.0, 0.4]), height_above_deck_m=0.5)
    # 0.5 s kinematic + 0.1 s response: (0.1, 0.24)
    assert predicted_touchdown_offset_m(b, 1.0, 0.1) == pytest.approx(math.hypot(0.1, 0.24))
    # the 1 s cap is on the kinematic part; the response time comes on top
    high = replace(b, height_above_deck_m=5.0)
    assert predicted_touchdown_offset_m(high, 1.0, 0.1) == pytest.approx(math.hypot(0.1, 0.44))


def test_blind_final_descends_only_when_committed() -> None:
    p = replace(PARAMS, commit_offset_m=0.3, blind_descent_mps=1.0, blind_position_gain_per_s=1.0)
    base = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.5]), yaw_rad=math.pi / 2,
                      deck_relative_w_m=np.array([0.1, 0.2]),
                      deck_relative_velocity_w_mps=np.zeros(2), height_above_deck_m=1.0)
    out = blind_final_command(base, p)
    # heading frame of a UAV yawed to the north: x_H = north, y_H = west
    np.testing.assert_allclose(out, [0.0 + 0.2, -4.0 - 0.1, -1.0, 0.0], atol=1e-12)
    sliding = replace(base, deck_relative_velocity_w_mps=np.array([0.0, 0.5]))
    assert blind_final_command(sliding, p)[2] == 0.0  # (0.1, 0.7) predicted: hold height


def test_touchdown_steers_and_descends() -> None:
    p = replace(PARAMS, touchdown_position_gain_per_s=2.0, touchdown_descent_mps=1.6)
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.0]),
                   deck_relative_w_m=np.array([0.05, -0.1]))
    np.testing.assert_allclose(touchdown_command(b, p), [4.1, -0.2, -1.6, 0.0], atol=1e-12)


def test_an_abort_low_over_the_deck_flies_with_it_then_climbs_in_place() -> None:
    """0.6 m above a deck moving at 4 m/s, 0.05 m ahead and 0.1 m to the right: the abort
    climbs with TOUCHDOWN's horizontal command (the deck's velocity plus the correction toward
    its centre, gain 2 /s); from abort_clear_height_m up it climbs in place."""
    p = replace(PARAMS, touchdown_position_gain_per_s=2.0, abort_clear_height_m=1.0)
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.1]),
                   deck_relative_w_m=np.array([0.05, -0.1]), height_above_deck_m=0.6)
    np.testing.assert_allclose(abort_command(b, p), [4.1, -0.2, p.abort_climb_mps, 0.0],
                               atol=1e-12)
    high = replace(b, height_above_deck_m=1.0)
    np.testing.assert_allclose(abort_command(high, p)[:3], [0.0, 0.0, p.abort_climb_mps],
                               atol=1e-12)
    # 0 turns it off; no deck position: in place
    off = replace(p, abort_clear_height_m=0.0)
    np.testing.assert_allclose(abort_command(b, off)[:3], [0.0, 0.0, p.abort_climb_mps],
                               atol=1e-12)
    unknown = replace(b, deck_relative_w_m=None)
    np.testing.assert_allclose(abort_command(unknown, p)[:3], [0.0, 0.0, p.abort_climb_mps],
                               atol=1e-12)


def test_catch_up_aims_behind_the_deck_and_caps_the_speed() -> None:
    p = replace(PARAMS, catch_up_standoff_m=1.0, catch_up_gain_per_s=1.0,
                catch_up_speed_margin_mps=2.0, road_direction_rad=0.0, hover_height_m=5.0)
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 5.0]), deck_relative_w_m=np.array([1.5, 0.2]))
    v = catch_up_velocity_w(b, p)
    assert v is not None
    np.testing.assert_allclose(v, [4.0 + 0.5, 0.2, 0.0], atol=1e-12)
    far = replace(b, deck_relative_w_m=np.array([30.0, 0.0]))
    v = catch_up_velocity_w(far, p)
    assert v is not None and v[0] == pytest.approx(6.0)  # deck speed + margin


def test_position_laws_need_odometry_but_the_abort_climbs_anyway() -> None:
    b = FakeBelief()
    assert goto_hover_command(b, PARAMS) is None
    np.testing.assert_allclose(abort_command(b, PARAMS), [0.0, 0.0, PARAMS.abort_climb_mps, 0.0])
    assert catch_up_velocity_w(b, PARAMS) is None


def test_deck_within_treats_unknown_as_inside() -> None:
    assert deck_within(None, 2.0, 1.0)
    assert deck_within(np.array([5.0, 0.0]), math.nan, 1.0)
    assert deck_within(np.array([2.3, 0.0]), 2.0, 1.0)
    assert not deck_within(np.array([2.31, 0.0]), 2.0, 1.0)


def test_slower_vehicles_get_proportionally_lower_servo_gains() -> None:
    nominal = MissionConfig().guidance_params()
    slow = MissionConfig(velocity_response_tau_s=0.98).guidance_params()
    assert slow.servo_horizontal_gain_per_s == pytest.approx(
        0.5 * nominal.servo_horizontal_gain_per_s)
    assert isinstance(nominal.gains, TrackerGains)


def test_final_descent_keeps_descending_when_low_and_centred() -> None:
    p = replace(PARAMS, final_descent_mps=1.0, low_guard_height_m=1.5, commit_offset_m=0.3,
                lidar_landing_height_m=0.6, blind_descent_mps=1.0)
    cmd = np.array([4.0, 0.1, -0.25, 0.0])  # the law creeping down near Z*
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.5]), deck_relative_w_m=np.array([0.1, 0.1]),
                   deck_relative_velocity_w_mps=np.zeros(2), height_above_deck_m=0.9)
    np.testing.assert_array_equal(final_descent(cmd, b, p), [4.0, 0.1, -1.0, 0.0])
    # a faster descent is kept; off centre at touchdown (0.1 + 0.5 m/s * 0.9 s), high above the
    # deck, at the lidar's landing height, or with the floor off: unchanged
    fast = np.array([4.0, 0.1, -1.2, 0.0])
    np.testing.assert_array_equal(final_descent(fast, b, p), fast)
    sliding = replace(b, deck_relative_velocity_w_mps=np.array([0.0, 0.5]))
    for off in (sliding, replace(b, height_above_deck_m=2.0),
                replace(b, height_above_deck_m=0.5)):
        np.testing.assert_array_equal(final_descent(cmd, off, p), cmd)
    np.testing.assert_array_equal(final_descent(cmd, b, replace(p, final_descent_mps=0.0)), cmd)
    # the forced descent is a blind descent begun early: a deck velocity known only to
    # 1.2 m/s drifts 0.1 + 1.2 * (0.3 s to the landing height + the touchdown) past the edge
    drifting = replace(p, blind_drift_mps=0.25, blind_drift_sigma_factor=1.0,
                       contact_max_offset_m=0.45, touchdown_descent_mps=1.6)
    assert blind_committed(b, drifting)
    np.testing.assert_array_equal(final_descent(cmd, b, drifting), [4.0, 0.1, -1.0, 0.0])
    unsure = replace(b, deck_velocity_sigma_mps=1.2)
    assert not blind_committed(unsure, drifting)
    np.testing.assert_array_equal(final_descent(cmd, unsure, drifting), cmd)


def test_an_uncertain_deck_velocity_is_no_ground_for_a_blind_descent() -> None:
    p = replace(PARAMS, commit_offset_m=0.3, blind_descent_mps=1.0, touchdown_descent_mps=1.6,
                lidar_landing_height_m=0.6, blind_drift_mps=0.5, contact_max_offset_m=0.45,
                blind_drift_sigma_factor=1.0)
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.2]), deck_relative_w_m=np.array([0.1, 0.0]),
                   deck_relative_velocity_w_mps=np.zeros(2), height_above_deck_m=0.7, lost_s=0.1)
    # unseen at contact: 0.1 s + 0.1 m at 1 m/s + 0.6 m at 1.6 m/s = 0.575 s
    # 0.1 + 0.5 * 0.575 = 0.39 m <= 0.45: committed; with sigma 1 m/s 0.1 + 0.575 > 0.45: not
    assert blind_committed(b, p)
    assert blind_committed(replace(b, deck_velocity_sigma_mps=0.4), p)  # below 0.5 m/s
    assert not blind_committed(replace(b, deck_velocity_sigma_mps=1.0), p)
    assert blind_committed(replace(b, deck_velocity_sigma_mps=1.0),
                           replace(p, blind_drift_sigma_factor=0.0))


def test_no_blind_descent_while_swinging_across_the_deck() -> None:
    p = replace(PARAMS, commit_offset_m=0.3, blind_descent_mps=1.0, touchdown_descent_mps=1.6,
                lidar_landing_height_m=0.6, blind_drift_mps=0.0, contact_max_offset_m=0.45,
                blind_max_relative_speed_mps=0.4)
    # 0.2 m off, closing at 0.3 m/s (predicted 0.2 - 0.3 * 0.7 s = 0.01 m): committed; the
    # same prediction from 0.45 m off closing at 0.6 m/s is a swing: not
    b = FakeBelief(position_w_m=np.array([0.0, 0.0, 2.2]), deck_relative_w_m=np.array([0.2, 0.0]),
                   deck_relative_velocity_w_mps=np.array([-0.3, 0.0]), height_above_deck_m=0.7)
    assert blind_committed(b, p)
    swing = replace(b, deck_relative_w_m=np.array([0.45, 0.0]),
                    deck_relative_velocity_w_mps=np.array([-0.6, 0.0]))
    assert predicted_touchdown_offset_m(swing, 1.0) < 0.1
    assert not blind_committed(swing, p)
    assert blind_committed(swing, replace(p, blind_max_relative_speed_mps=0.0))


def test_curve_hold_stops_the_descent_at_the_safe_height_and_climbs_back_to_it() -> None:
    """While the landing would cross a change of the road's curvature, SERVO descends at most
    ``servo_vertical_gain_per_s`` x (height - safe height): it settles at the safe height, and
    below it climbs back (at most 0.5 m/s); a climb is never held; no blind commitment."""
    cfg = MissionConfig()
    assert cfg.curve_hold_per_m == 0.02 and cfg.safe_height_m == 1.5
    p = cfg.guidance_params()
    assert p.curve_hold_height_m == 1.5 and p.servo_vertical_gain_per_s == 1.0
    centred = FakeBelief(position_w_m=np.array([0.0, 0.0, 3.0]),
                         deck_relative_w_m=np.zeros(2), deck_relative_lagged_w_m=np.zeros(2),
                         deck_relative_velocity_w_mps=np.zeros(2), height_above_deck_m=3.0)
    cmd = np.array([6.0, 0.1, -1.2, 0.0])
    curve = replace(centred, landing_curve_change_per_m=1.0 / 18.0)
    assert not curve_hold(centred, p) and curve_hold(curve, p)
    np.testing.assert_array_equal(descent_guard(cmd, centred, p), cmd)
    for h, vz in ((3.0, -1.2), (1.9, -0.4), (1.5, 0.0), (1.3, 0.2), (0.6, 0.5)):
        out = descent_guard(cmd, replace(curve, height_above_deck_m=h), p)
        assert out[2] == pytest.approx(vz, abs=1e-12), h
        np.testing.assert_array_equal(out[[0, 1, 3]], cmd[[0, 1, 3]])
    climb = np.array([6.0, 0.0, 0.3, 0.0])
    np.testing.assert_array_equal(descent_guard(climb, replace(curve, height_above_deck_m=0.6),
                                                p), climb)
    # the threshold, and the check off
    assert not curve_hold(replace(curve, landing_curve_change_per_m=0.019), p)
    assert not curve_hold(replace(curve, landing_curve_change_per_m=math.nan), p)
    off = MissionConfig(curve_hold_per_m=0.0).guidance_params()
    assert off.curve_hold_height_m == 0.0 and not curve_hold(curve, off)
    # a blind descent is not committed to across the curve's entry
    low = replace(centred, height_above_deck_m=1.0, position_w_m=np.array([0.0, 0.0, 2.5]))
    assert blind_committed(low, p)
    assert not blind_committed(replace(low, landing_curve_change_per_m=1.0 / 18.0), p)
