"""NED/FRD <-> ENU/FLU conversions of the MAVLink adapter against analytic values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.adapters.mavlink.conversions import (
    LaserSlot,
    attitude_ned_to_enu,
    distance_m,
    gimbal_from_quaternion,
    gimbal_pitch_to_mavlink_deg,
    heading_command_to_ned,
    odometry_from_local_ned,
    odometry_from_odometry_msg,
    quaternion_to_rotation,
    rotation_to_quaternion,
    slot_from_orientation,
)
from deckland.adapters.mavlink.dialect import Autopilot, Dialect, FlightMode, px4_custom_mode
from deckland.frames import rot_x, rot_y, rotation_from_rpy
from deckland.messages import VelocityCommand


@pytest.mark.parametrize("yaw_enu", [0.0, 0.3, math.pi / 2, -2.0, math.pi])
def test_heading_command_to_ned_analytic(yaw_enu: float) -> None:
    cmd = VelocityCommand(2.0, 0.5, -0.7, 0.4)
    sp = heading_command_to_ned(cmd, yaw_enu)
    psi = math.pi / 2 - yaw_enu  # NED heading
    # forward along psi, left = heading - 90 deg (clockwise NED)
    assert sp.vn_mps == pytest.approx(2.0 * math.cos(psi) + 0.5 * math.sin(psi), abs=1e-12)
    assert sp.ve_mps == pytest.approx(2.0 * math.sin(psi) - 0.5 * math.cos(psi), abs=1e-12)
    assert sp.vd_mps == pytest.approx(0.7)
    assert sp.yaw_rate_radps == pytest.approx(-0.4)


def test_heading_command_rejects_nan_yaw() -> None:
    with pytest.raises(ValueError, match="yaw_enu_rad"):
        heading_command_to_ned(VelocityCommand(), math.nan)


def test_local_ned_to_enu_odometry() -> None:
    od = odometry_from_local_ned(1.0, 10.0, 20.0, -5.0, 1.0, 2.0, 0.5, 0.1, 0.2, 0.3)
    np.testing.assert_allclose(od.position_w_m, [20.0, 10.0, 5.0])
    np.testing.assert_allclose(od.velocity_w_mps, [2.0, 1.0, -0.5])
    assert od.roll_rad == pytest.approx(0.1)
    assert od.pitch_rad == pytest.approx(-0.2)
    assert od.yaw_rad == pytest.approx(math.pi / 2 - 0.3)
    with pytest.raises(ValueError, match="non-finite"):
        odometry_from_local_ned(1.0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0)


def test_attitude_conversion_matches_frames() -> None:
    for r, p, y in ((0.0, 0.0, 0.0), (0.2, -0.1, 1.0), (-0.3, 0.25, -2.5)):
        re, pe, ye = attitude_ned_to_enu(r, p, y)
        assert re == pytest.approx(r)
        assert pe == pytest.approx(-p)
        assert math.remainder(ye - (math.pi / 2 - y), 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_quaternion_roundtrip_and_odometry_body_velocity() -> None:
    R = rotation_from_rpy(0.1, -0.2, 0.7)
    np.testing.assert_allclose(quaternion_to_rotation(rotation_to_quaternion(R)), R, atol=1e-12)
    q = rotation_to_quaternion(rotation_from_rpy(0.0, 0.0, math.pi / 2))  # facing east
    od = odometry_from_odometry_msg(0.0, (1.0, 2.0, -3.0), q, (1.0, 0.0, 0.0), True)
    # 1 m/s forward (FRD x) while facing east = 1 m/s east = ENU x
    np.testing.assert_allclose(od.velocity_w_mps, [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(od.position_w_m, [2.0, 1.0, 3.0])
    assert od.yaw_rad == pytest.approx(0.0, abs=1e-12)
    od2 = odometry_from_odometry_msg(0.0, (0, 0, 0), q, (1.0, 0.0, 0.0), False)
    np.testing.assert_allclose(od2.velocity_w_mps, [0.0, 1.0, 0.0], atol=1e-12)


def test_gimbal_sign_conventions() -> None:
    # MAVLink pitch -90 deg (looking down) = deckland pitch +90 deg
    q = rotation_to_quaternion(rotation_from_rpy(0.0, -math.pi / 2 + 1e-9, 0.0))
    g = gimbal_from_quaternion(q)
    assert g.pitch_rad == pytest.approx(math.pi / 2, abs=1e-6)
    q = rotation_to_quaternion(rotation_from_rpy(0.0, -0.5, 0.2))  # down 0.5, right 0.2
    g = gimbal_from_quaternion(q)
    assert g.pitch_rad == pytest.approx(0.5) and g.yaw_rad == pytest.approx(-0.2)
    assert gimbal_pitch_to_mavlink_deg(math.radians(60.0)) == pytest.approx(-60.0)


def test_distance_and_orientation_mapping() -> None:
    assert distance_m(500, 20, 5000) == 5.0
    assert math.isnan(distance_m(5001, 20, 5000))  # no return: beyond max
    assert math.isnan(distance_m(10, 20, 5000))
    assert slot_from_orientation(25, (1, 0, 0, 0)) is LaserSlot.DOWN
    assert slot_from_orientation(0, (1, 0, 0, 0)) is None  # forward: not one of ours
    tilt = math.radians(30)
    for sign, slot in ((-1.0, LaserSlot.LEFT), (1.0, LaserSlot.RIGHT)):
        # sensor x axis -> body FRD (0, sign*sin, cos): pitch down 90 deg, then roll
        R = rot_x(-sign * tilt) @ rot_y(-math.pi / 2)
        axis = R @ np.array([1.0, 0.0, 0.0])
        assert axis[2] > 0.8
        assert np.sign(axis[1]) == sign
        assert slot_from_orientation(100, rotation_to_quaternion(R)) is slot


def test_dialect_modes() -> None:
    px4 = Dialect.from_heartbeat(12)
    ap = Dialect.from_heartbeat(3)
    assert px4.autopilot is Autopilot.PX4 and ap.autopilot is Autopilot.ARDUPILOT
    assert px4.decode_mode(px4_custom_mode(6)).kind is FlightMode.COMPANION
    assert px4.decode_mode(px4_custom_mode(4, 3)).name == "AUTO.LOITER"
    assert px4.decode_mode(px4_custom_mode(3)).kind is FlightMode.HOLD
    assert ap.decode_mode(4).kind is FlightMode.COMPANION
    assert ap.decode_mode(9).kind is FlightMode.LAND
    assert px4.companion_mode_params() == (1.0, 6.0, 0.0)
    assert ap.companion_mode_params() == (1.0, 4.0, 0.0)
    assert px4.setpoint_timeout_param == "COM_OF_LOSS_T"
    assert ap.setpoint_timeout_param == "GUID_TIMEOUT"
    with pytest.raises(ValueError, match="autopilot"):
        Dialect.from_heartbeat(8)


def test_ids_match_pymavlink() -> None:
    pytest.importorskip("pymavlink")
    from deckland.adapters.mavlink import ids
    from deckland.adapters.mavlink.link import require_mavutil

    m = require_mavutil().mavlink
    for name in dir(ids):
        if name.startswith(("MAV_", "GIMBAL_")) and hasattr(m, name):
            assert getattr(ids, name) == getattr(m, name), name
    assert ids.MSG_ODOMETRY == m.MAVLINK_MSG_ID_ODOMETRY
    assert ids.MSG_GIMBAL_DEVICE_ATTITUDE_STATUS == m.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
    mask = (m.POSITION_TARGET_TYPEMASK_X_IGNORE | m.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | m.POSITION_TARGET_TYPEMASK_Z_IGNORE | m.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | m.POSITION_TARGET_TYPEMASK_AY_IGNORE | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
    assert ids.TYPE_MASK_VELOCITY_YAW_RATE == mask == 1479
