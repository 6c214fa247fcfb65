"""The UAV's own state (mission.odometry) and the deck's track (mission.deck_track), directly.

Oracles: the trapezoid integral of a known velocity profile, the conditioner's documented gap
rules, a compass step of known size, a velocity-bias step of known size, and a constant-velocity
deck whose filtered velocity must survive a re-anchoring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.messages import Odometry
from deckland.mission.config import MissionConfig
from deckland.mission.deck_track import DeckTrack
from deckland.mission.odometry import OdometryConditioner

NO_RETURN = np.full(3, np.nan)


def odom(t_s: float, p: tuple[float, float, float], v: tuple[float, float, float],
         yaw_rad: float = 0.0) -> Odometry:
    return Odometry(t_s, np.array(p, dtype=np.float64), np.array(v, dtype=np.float64),
                    0.0, 0.0, yaw_rad)


def conditioner() -> OdometryConditioner:
    return OdometryConditioner(MissionConfig(estimate_heading_bias=False))


def feed(c: OdometryConditioner, o: Odometry, over_road: bool) -> Odometry | None:
    out, _ = c.condition(o, o.t_s, NO_RETURN, over_road=over_road, dt_s=0.02,
                         last_command_h=np.zeros(4))
    return out


def test_landing_frame_is_the_trapezoid_integral_of_the_odometry_velocity() -> None:
    c = conditioner()
    feed(c, odom(0.0, (10.0, 5.0, 6.0), (0.0, 1.0, 0.0)), over_road=True)  # anchored here
    # off the road the GPS position wanders by metres; the frame follows the velocity only
    ts = np.arange(1, 51) * 0.02
    vx = 2.0 * ts  # a constant acceleration of 2 m/s^2 east
    for t, v in zip(ts, vx, strict=True):
        o = feed(c, odom(float(t), (10.0 + 3.0 * math.sin(7 * t), -40.0, 5.5), (float(v), 1.0,
                                                                                 0.0)),
                 over_road=False)
        assert o is not None
    p = c.local_position(o)
    # trapezoid of a linear profile is exact: x = 10 + t^2, y = 5 + t; z stays the odometry's
    assert p[0] == pytest.approx(10.0 + 1.0**2, abs=1e-12)
    assert p[1] == pytest.approx(5.0 + 1.0, abs=1e-12)
    assert p[2] == pytest.approx(5.5, abs=1e-12)
    assert not c.frame_shifted
    # carried to a later tick by the odometry's own velocity (bounded age 0.1 s)
    ahead = c.uav_position_at_w(o, 1.0 + 0.05)
    assert ahead[0] == pytest.approx(11.0 + 2.0 * 0.05, abs=1e-12)
    assert c.uav_position_at_w(o, 5.0)[0] == pytest.approx(11.0 + 2.0 * 0.1, abs=1e-12)


def test_gaps_shift_the_frame_and_long_gaps_re_anchor_it() -> None:
    c = conditioner()
    feed(c, odom(0.0, (0.0, 0.0, 5.0), (4.0, 0.0, 0.0)), over_road=True)
    # a 0.5 s dropout at 4 m/s: bridged (the mean velocity), but the frame counts as shifted
    o = feed(c, odom(0.5, (9.0, 9.0, 5.0), (4.0, 0.0, 0.0)), over_road=False)
    assert o is not None
    assert c.local_position(o)[:2] == pytest.approx([2.0, 0.0], abs=1e-12)
    assert c.frame_shifted
    c.clear_frame_shift()
    assert not c.frame_shifted
    # beyond 3 s the frame is re-anchored to the odometry's position
    o = feed(c, odom(4.0, (30.0, 1.0, 5.0), (4.0, 0.0, 0.0)), over_road=False)
    assert o is not None
    assert c.local_position(o)[:2] == pytest.approx([30.0, 1.0], abs=1e-12)


def test_compass_step_is_taken_out_during_an_attempt_only() -> None:
    c = conditioner()
    feed(c, odom(0.0, (0, 0, 5), (0, 0, 0), yaw_rad=0.3), over_road=False)
    o = feed(c, odom(0.02, (0, 0, 5), (0, 0, 0), yaw_rad=0.3 + math.radians(40)), over_road=False)
    assert o is not None
    # 40 deg in 20 ms exceeds any yaw rate the vehicle can have: a step, absorbed
    assert c.yaw_step_rad == pytest.approx(math.radians(40), abs=1e-12)
    assert o.yaw_rad == pytest.approx(0.3, abs=1e-12)
    # over the road the jump is taken as it comes and the absorbed step is given up
    o = feed(c, odom(0.04, (0, 0, 5), (0, 0, 0), yaw_rad=1.0), over_road=True)
    assert o is not None
    assert c.yaw_step_rad == 0.0 and o.yaw_rad == pytest.approx(1.0, abs=1e-12)


def test_velocity_bias_step_is_reported_whole() -> None:
    c = conditioner()
    feed(c, odom(0.0, (0, 0, 5), (3.0, 0.0, 0.0)), over_road=False)
    _, step = c.condition(odom(0.02, (0, 0, 5), (3.0, 1.5, 0.0)), 0.02, NO_RETURN,
                          over_road=False, dt_s=0.02, last_command_h=np.zeros(4))
    assert step == pytest.approx([0.0, 1.5], abs=1e-12)  # 75 m/s^2: no vehicle does that
    _, step = c.condition(odom(0.04, (0, 0, 5), (3.05, 1.5, 0.0)), 0.04, NO_RETURN,
                          over_road=False, dt_s=0.02, last_command_h=np.zeros(4))
    assert np.all(step == 0.0)  # 2.5 m/s^2: physical


def test_invalid_odometry_is_dropped() -> None:
    c = conditioner()
    bad = odom(0.0, (math.nan, 0.0, 5.0), (0.0, 0.0, 0.0))
    out, step = c.condition(bad, 0.0, NO_RETURN, over_road=True, dt_s=0.0,
                            last_command_h=np.zeros(4))
    assert out is None and np.all(step == 0.0)
    stale = odom(0.0, (0.0, 0.0, 5.0), (0.0, 0.0, 0.0))
    out, _ = c.condition(stale, 10.0, NO_RETURN, over_road=True, dt_s=0.0,
                         last_command_h=np.zeros(4))
    assert out is None  # older than odometry_timeout_s


def test_deck_track_re_anchor_keeps_the_velocity() -> None:
    track = DeckTrack(MissionConfig(velocity_trim_gain_per_s=0.5))
    v = np.array([4.0, -1.0])
    for k in range(40):  # a noiseless constant-velocity deck, 30 Hz
        t = k / 30.0
        track.fuse(np.array([1.0, 2.0]) + v * t, t, reanchor=False)
    assert track.estimator.velocity_w_mps == pytest.approx(v, abs=0.05)
    t = 40 / 30.0
    # the landing frame shifted by 3 m: the position re-seeds, the velocity stays
    track.fuse(np.array([1.0, 2.0]) + v * t + np.array([3.0, 0.0]), t, reanchor=True)
    assert track.estimator.velocity_w_mps == pytest.approx(v, abs=0.05)
    assert track.position_now_w(t) == pytest.approx([1.0 + 4.0 * t + 3.0, 2.0 - t], abs=1e-6)
    # forgetting keeps the trim, a reset clears it
    track.step_trim(np.array([3.8, -1.0, 0.0]), None, 1.0)
    trim = track.trim_w_mps
    assert float(np.hypot(*trim)) > 0.0
    track.forget()
    assert track.estimator.n_updates == 0
    assert track.trim_w_mps == pytest.approx(trim, abs=0.0)
    track.reset()
    assert np.all(track.trim_w_mps == 0.0)
