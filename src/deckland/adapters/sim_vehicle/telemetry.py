"""MAVLink telemetry of the simulated vehicle, built from a snapshot of its state.

:class:`VehicleView` is what the vehicle reports (its estimator's local NED state, the lasers,
the gimbal, modes); :func:`build_messages` turns it into pymavlink messages for one message id.
Conventions (``/work/mavlink_contract.md``): local NED = world ENU axes swapped, FRD body, yaw
0 north clockwise; DISTANCE_SENSOR in cm with id 0/1/2 = down/left/right; gimbal pitch positive
up in MAVLink.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from deckland._validate import FloatArray
from deckland.adapters.sim_vehicle import dialect as d
from deckland.frames import rot_x, rot_y, rot_z

MAV_TYPE_QUADROTOR = 2
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_DISTANCE_SENSOR_LASER = 0
MAV_SENSOR_ROTATION_PITCH_270 = 25
MAV_SENSOR_ROTATION_CUSTOM = 100
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_PARAM_TYPE_REAL32 = 9
MAV_MOUNT_MODE_MAVLINK_TARGETING = 2
#: AUTOPILOT_VERSION capabilities: PARAM_FLOAT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED,
#: MAVLINK2.
CAPABILITIES = 2 | 8 | 128 | 8192

#: Geodetic position of the local NED origin (reported in GLOBAL_POSITION_INT/HOME_POSITION).
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_AMSL_M = 488.0
EARTH_RADIUS_M = 6378137.0


def quaternion_from_matrix(R: FloatArray) -> tuple[float, float, float, float]:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    w, x, y, z = (float(v) for v in q)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


def laser_quaternion_frd(index: int, tilt_rad: float) -> tuple[float, float, float, float]:
    """Rotation body FRD -> sensor (sensor x axis along the beam) of laser ``index``.

    0 = down (pitch 270), 1 = left, 2 = right (rolled +-``tilt`` about the body x axis, the
    order of :data:`deckland.messages.LASER_NAMES`).
    """
    roll = (0.0, tilt_rad, -tilt_rad)[index]
    return quaternion_from_matrix(rot_x(roll) @ rot_y(-math.pi / 2.0))


def gimbal_quaternion(pitch_up_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """Gimbal attitude in the vehicle's heading-aligned FRD frame (pitch positive up)."""
    return quaternion_from_matrix(rot_z(yaw_rad) @ rot_y(pitch_up_rad))


@dataclass(frozen=True)
class TruthState:
    """The simulator's true state of the vehicle (not its estimate), local NED.

    Attributes:
        position_ned_m: (north, east, down) position from the local origin (home), metres.
        velocity_ned_mps: (north, east, down) velocity, m/s.
        rpy_ned_rad: FRD roll, pitch and NED yaw, radians.
        yaw_rate_ned_radps: Yaw rate, rad/s (clockwise positive).
    """

    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    rpy_ned_rad: tuple[float, float, float]
    yaw_rate_ned_radps: float = 0.0


@dataclass(frozen=True)
class VehicleView:
    """What the vehicle reports at one instant (its estimate, not the truth).

    Attributes:
        t_boot_s: Time since boot (world time), seconds.
        autopilot_id: HEARTBEAT autopilot (MAV_AUTOPILOT).
        armed: Motors armed.
        custom_mode: HEARTBEAT custom mode.
        landed_state: MAV_LANDED_STATE.
        position_ned_m: Local NED position, metres.
        velocity_ned_mps: Local NED velocity, m/s.
        rpy_ned_rad: FRD roll, pitch, NED yaw, radians.
        yaw_rate_ned_radps: Yaw rate, rad/s (clockwise positive).
        lasers_m: (3,) down/left/right ranges, metres (NaN: no return).
        laser_min_m: Minimum range, metres.
        laser_max_m: Maximum range, metres.
        laser_tilt_rad: Tilt of the side lasers, radians.
        gimbal_pitch_up_rad: Gimbal pitch (positive up), radians.
        gimbal_yaw_rad: Gimbal yaw relative to the heading, radians.
        truth: The simulator's true state (SIM_STATE / HIL_STATE_QUATERNION), or None.
    """

    t_boot_s: float
    autopilot_id: int
    armed: bool
    custom_mode: int
    landed_state: int
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    rpy_ned_rad: tuple[float, float, float]
    yaw_rate_ned_radps: float
    lasers_m: FloatArray
    laser_min_m: float
    laser_max_m: float
    laser_tilt_rad: float
    gimbal_pitch_up_rad: float
    gimbal_yaw_rad: float
    truth: TruthState | None = None

    @property
    def boot_ms(self) -> int:
        """``time_boot_ms``."""
        return int(self.t_boot_s * 1000.0) & 0xFFFFFFFF


def heartbeat(mav: Any, view: VehicleView) -> Any:
    """HEARTBEAT of the vehicle."""
    base = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
            | MAV_MODE_FLAG_GUIDED_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if view.armed else 0))
    status = MAV_STATE_ACTIVE if view.armed else MAV_STATE_STANDBY
    return mav.heartbeat_encode(MAV_TYPE_QUADROTOR, view.autopilot_id, base, view.custom_mode,
                                status)


def geodetic_from_ned(position_ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_amsl_m)`` of a local NED position (flat earth at home)."""
    n, e, dn = position_ned_m
    lat = HOME_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(
        HOME_LAT_DEG))))
    return lat, lon, HOME_AMSL_M - dn


def _global(view: VehicleView) -> tuple[int, int, int, int]:
    lat, lon, alt = geodetic_from_ned(view.position_ned_m)
    dn = view.position_ned_m[2]
    return int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(-dn * 1000)


def truth_message(mav: Any, msg_id: int, view: VehicleView) -> list[Any]:
    """SIM_STATE (ArduPilot SITL) or HIL_STATE_QUATERNION (PX4 SITL) of the true state.

    Accelerations are not simulated (zero); the yaw rate is the only angular rate reported.
    """
    t = view.truth
    if t is None:
        return []
    r, p, y = t.rpy_ned_rad
    q = quaternion_from_matrix(rot_z(y) @ rot_y(p) @ rot_x(r))
    lat, lon, alt = geodetic_from_ned(t.position_ned_m)
    vn, ve, vd = t.velocity_ned_mps
    if msg_id == d.MSG_SIM_STATE:
        return [mav.sim_state_encode(*q, r, p, y, 0.0, 0.0, 0.0, 0.0, 0.0,
                                     t.yaw_rate_ned_radps, lat, lon, alt, 0.0, 0.0, vn, ve, vd,
                                     round(lat * 1e7), round(lon * 1e7))]
    if msg_id == d.MSG_HIL_STATE_QUATERNION:
        return [mav.hil_state_quaternion_encode(
            int(view.t_boot_s * 1e6), q, 0.0, 0.0, t.yaw_rate_ned_radps, round(lat * 1e7),
            round(lon * 1e7), round(alt * 1000.0), round(vn * 100.0), round(ve * 100.0),
            round(vd * 100.0), 0, 0, 0, 0, 0)]
    return []


def distance_sensors(mav: Any, view: VehicleView) -> list[Any]:
    """The three DISTANCE_SENSOR messages (no return: current_distance > max_distance)."""
    out = []
    max_cm = round(view.laser_max_m * 100.0)
    min_cm = round(view.laser_min_m * 100.0)
    for i in range(3):
        r = float(view.lasers_m[i])
        cur = max_cm + 1 if not math.isfinite(r) else max(0, min(65535, round(r * 100.0)))
        if i == 0:
            orient, q = MAV_SENSOR_ROTATION_PITCH_270, (0.0, 0.0, 0.0, 0.0)
        else:
            orient, q = MAV_SENSOR_ROTATION_CUSTOM, laser_quaternion_frd(i, view.laser_tilt_rad)
        out.append(mav.distance_sensor_encode(
            view.boot_ms, min_cm, max_cm, cur, MAV_DISTANCE_SENSOR_LASER, i, orient, 0,
            0.0, 0.0, q, 100 if math.isfinite(r) else 0))
    return out


def gimbal_status(mav: Any, view: VehicleView) -> Any:
    """GIMBAL_DEVICE_ATTITUDE_STATUS (yaw in the vehicle frame)."""
    nan = math.nan
    return mav.gimbal_device_attitude_status_encode(
        0, 0, view.boot_ms, GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        gimbal_quaternion(view.gimbal_pitch_up_rad, view.gimbal_yaw_rad), nan, nan, nan, 0,
        view.gimbal_yaw_rad, nan, 0)


def mount_status(mav: Any, view: VehicleView) -> Any:
    """MOUNT_STATUS (ArduPilot): pitch, roll, yaw in centidegrees."""
    return mav.mount_status_encode(0, 0, round(math.degrees(view.gimbal_pitch_up_rad) * 100),
                                   0, round(math.degrees(view.gimbal_yaw_rad) * 100),
                                   MAV_MOUNT_MODE_MAVLINK_TARGETING)


def _attitude_matrix(view: VehicleView) -> FloatArray:
    r, p, y = view.rpy_ned_rad
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def build_messages(mav: Any, msg_id: int, view: VehicleView) -> list[Any]:
    """The messages of one stream id at this instant (empty if the id is not built here)."""
    r, p, y = view.rpy_ned_rad
    n, e, dn = view.position_ned_m
    vn, ve, vd = view.velocity_ned_mps
    if msg_id == d.MSG_HEARTBEAT:
        return [heartbeat(mav, view)]
    if msg_id == d.MSG_ATTITUDE:
        return [mav.attitude_encode(view.boot_ms, r, p, y, 0.0, 0.0, view.yaw_rate_ned_radps)]
    if msg_id == d.MSG_LOCAL_POSITION_NED:
        return [mav.local_position_ned_encode(view.boot_ms, n, e, dn, vn, ve, vd)]
    if msg_id == d.MSG_ODOMETRY:
        R = _attitude_matrix(view)
        v_b = R.T @ np.array([vn, ve, vd])
        cov = [math.nan] + [0.0] * 20
        return [mav.odometry_encode(
            int(view.t_boot_s * 1e6), MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, n, e, dn,
            quaternion_from_matrix(R), float(v_b[0]), float(v_b[1]), float(v_b[2]), 0.0, 0.0,
            view.yaw_rate_ned_radps, cov, cov, 0, 0, 100)]
    if msg_id == d.MSG_DISTANCE_SENSOR:
        return distance_sensors(mav, view)
    if msg_id == d.MSG_GIMBAL_DEVICE_ATTITUDE_STATUS:
        return [gimbal_status(mav, view)]
    if msg_id == d.MSG_MOUNT_STATUS:
        return [mount_status(mav, view)]
    if msg_id == d.MSG_EXTENDED_SYS_STATE:
        return [mav.extended_sys_state_encode(0, view.landed_state)]
    if msg_id == d.MSG_SYSTEM_TIME:
        import time

        return [mav.system_time_encode(int(time.time() * 1e6), view.boot_ms)]
    if msg_id == d.MSG_SYS_STATUS:
        sensors = 1 | 2 | 4 | 8 | 32 | 0x8000 | 0x200000
        return [mav.sys_status_encode(sensors, sensors, sensors, 100, 16000, 1000, 90, 0, 0,
                                      0, 0, 0, 0)]
    if msg_id == d.MSG_GLOBAL_POSITION_INT:
        lat, lon, alt, rel = _global(view)
        hdg = round(math.degrees(y) % 360.0 * 100) % 36000
        return [mav.global_position_int_encode(view.boot_ms, lat, lon, alt, rel,
                                               round(vn * 100), round(ve * 100),
                                               round(vd * 100), hdg)]
    if msg_id == d.MSG_HOME_POSITION:
        return [mav.home_position_encode(int(HOME_LAT_DEG * 1e7), int(HOME_LON_DEG * 1e7),
                                         int(HOME_AMSL_M * 1000), 0.0, 0.0, 0.0,
                                         (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0)]
    if msg_id in (d.MSG_SIM_STATE, d.MSG_HIL_STATE_QUATERNION):
        return truth_message(mav, msg_id, view)
    if msg_id == 148:  # AUTOPILOT_VERSION
        return [mav.autopilot_version_encode(CAPABILITIES, 0x010E0000, 0, 0, 0,
                                             [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)]
    return []


#: Ids :func:`build_messages` can build.
BUILDABLE = {d.MSG_HEARTBEAT, d.MSG_ATTITUDE, d.MSG_LOCAL_POSITION_NED, d.MSG_ODOMETRY,
             d.MSG_DISTANCE_SENSOR, d.MSG_GIMBAL_DEVICE_ATTITUDE_STATUS, d.MSG_MOUNT_STATUS,
             d.MSG_EXTENDED_SYS_STATE, d.MSG_SYSTEM_TIME, d.MSG_SYS_STATUS,
             d.MSG_GLOBAL_POSITION_INT, d.MSG_HOME_POSITION, d.MSG_SIM_STATE,
             d.MSG_HIL_STATE_QUATERNION, 148}
