"""The SITL truth messages (SIM_STATE, HIL_STATE_QUATERNION) and their anchoring to local NED.

Oracles: the flat-earth geometry of the vehicle's own GLOBAL_POSITION_INT (home at the local
origin), MAVLink's units (1e-7 deg, mm, cm/s), an analytic rotation, the mean of known offsets.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from deckland.adapters.sim_vehicle import dialect as d
from deckland.adapters.sim_vehicle.telemetry import (
    TruthState,
    VehicleView,
    build_messages,
    geodetic_from_ned,
)
from deckland.adapters.sim_vehicle.truth import TruthAnchor, TruthFix, decode_truth, flat_ned_m

pytest.importorskip("pymavlink", reason="needs the mavlink extra")


def _mav() -> object:
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    return mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _view(truth: TruthState | None) -> VehicleView:
    return VehicleView(12.345, 3, True, 4, 2, (1.0, 2.0, -5.0), (0.5, 0.0, 0.0),
                       (0.0, 0.0, 0.3), 0.0, np.full(3, np.nan), 0.2, 50.0, math.radians(30),
                       math.radians(-45.0), 0.0, truth)


def _wire(mav: object, msg: object) -> object:
    """Pack and decode, as the proxy receives it."""
    return mav.decode(bytearray(msg.pack(mav)))  # type: ignore[attr-defined]


HOME = TruthFix(*geodetic_from_ned((0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("msg_id", [d.MSG_SIM_STATE, d.MSG_HIL_STATE_QUATERNION])
def test_truth_message_round_trip_gives_the_true_state(msg_id: int) -> None:
    mav = _mav()
    truth = TruthState((12.5, -7.25, -4.0), (3.0, -1.5, 0.4), (0.1, -0.2, 2.5), 0.3)
    (msg,) = build_messages(mav, msg_id, _view(truth))
    fix = decode_truth(_wire(mav, msg))
    assert fix is not None and fix.is_finite()
    # 1e-7 deg is 1.1 cm of latitude: the position comes back to about 1 cm
    np.testing.assert_allclose(flat_ned_m(fix, HOME), truth.position_ned_m, atol=0.012)
    np.testing.assert_allclose(fix.velocity_ned_mps, truth.velocity_ned_mps, atol=0.006)
    np.testing.assert_allclose(fix.rpy_ned_rad, truth.rpy_ned_rad, atol=1e-5)


def test_no_truth_no_message_and_other_messages_carry_no_truth() -> None:
    mav = _mav()
    assert build_messages(mav, d.MSG_SIM_STATE, _view(None)) == []
    (lp,) = build_messages(mav, d.MSG_LOCAL_POSITION_NED,
                           _view(TruthState((9.0, 9.0, -9.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
    assert (lp.x, lp.y, lp.z) == (1.0, 2.0, -5.0)  # the estimate, not the truth
    assert decode_truth(lp) is None


def test_each_dialect_names_its_sitl_truth_message() -> None:
    assert d.ARDUPILOT.truth_message == d.MSG_SIM_STATE == 108
    assert d.PX4.truth_message == d.MSG_HIL_STATE_QUATERNION == 115


def _fix(n: float, e: float, down: float, v: tuple[float, float, float] = (0.0, 0.0, 0.0)
         ) -> TruthFix:
    return TruthFix(*geodetic_from_ned((n, e, down)), v, (0.0, 0.0, 0.0))


def test_anchor_is_the_mean_offset_to_the_estimate_while_slow() -> None:
    rng = np.random.default_rng(3)
    a = TruthAnchor(samples=20, max_speed_mps=0.3)
    true = (-15.0, 10.0, -0.2)
    drift = np.array([0.8, -0.4, 0.3])  # the estimator's error
    noise = rng.normal(0.0, 0.1, size=(20, 3))
    # a fast sample does not count
    assert not a.add(_fix(*true, v=(2.0, 0.0, 0.0)), (0.0, 0.0, 0.0), 2.0)
    ready = [a.add(_fix(*true), tuple(np.array(true) + drift + noise[i]), 0.05)
             for i in range(20)]
    assert ready == [False] * 19 + [True]
    # a truth position 30 m north lands 30 m north of the anchored start, plus the mean offset
    got = a.local_ned_m(_fix(true[0] + 30.0, true[1], true[2] - 3.0))
    want = np.array(true) + np.array([30.0, 0.0, -3.0]) + drift + noise.mean(axis=0)
    np.testing.assert_allclose(got, want, atol=2e-3)
    # later samples do not move it
    off = a.offset_ned_m
    a.add(_fix(*true), (100.0, 100.0, 100.0), 0.0)
    assert a.offset_ned_m == off


def test_anchor_refuses_use_before_ready_and_bad_values() -> None:
    a = TruthAnchor(samples=2)
    with pytest.raises(RuntimeError, match="not anchored"):
        a.local_ned_m(_fix(0.0, 0.0, 0.0))
    assert not a.add(_fix(0.0, 0.0, 0.0), (math.nan, 0.0, 0.0), 0.0)
    bad = TruthFix(math.nan, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not bad.is_finite() and not a.add(bad, (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="samples"):
        TruthAnchor(samples=0)


def test_write_pose_reports_the_given_state_in_each_pose_message() -> None:
    from deckland.adapters.sim_vehicle.proxy import write_pose

    mav = _mav()
    state = TruthState((3.0, -4.0, -1.5), (4.1, 0.3, 0.0), (0.05, -0.1, 1.2), 0.02)
    view = _view(None)
    (lp,) = build_messages(mav, d.MSG_LOCAL_POSITION_NED, view)
    (att,) = build_messages(mav, d.MSG_ATTITUDE, view)
    (odo,) = build_messages(mav, d.MSG_ODOMETRY, view)
    (hb,) = build_messages(mav, d.MSG_HEARTBEAT, view)
    assert write_pose(lp, state) and write_pose(att, state) and write_pose(odo, state)
    assert not write_pose(hb, state)
    lp, att, odo = (_wire(mav, m) for m in (lp, att, odo))
    np.testing.assert_allclose((lp.x, lp.y, lp.z), state.position_ned_m, atol=1e-6)
    np.testing.assert_allclose((lp.vx, lp.vy, lp.vz), state.velocity_ned_mps, atol=1e-6)
    assert lp.time_boot_ms == 12345  # the autopilot's stamp is kept
    np.testing.assert_allclose((att.roll, att.pitch, att.yaw), state.rpy_ned_rad, atol=1e-6)
    # ODOMETRY: body-frame velocity; rotated back by its own quaternion it is the NED velocity
    w, x, y, z = odo.q
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(R @ np.array([odo.vx, odo.vy, odo.vz]), state.velocity_ned_mps,
                               atol=1e-5)
    np.testing.assert_allclose((odo.x, odo.y, odo.z), state.position_ned_m, atol=1e-6)
