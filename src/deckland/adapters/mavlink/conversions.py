"""Pure conversions between MAVLink's NED/FRD quantities and deckland's ENU/FLU ones.

The autopilot's LOCAL_NED origin is the world origin (ENU, ground level); every axis swap goes
through :mod:`deckland.frames` (``NED_R_ENU``, ``FRD_R_FLU``). Angles: MAVLink attitudes are
Z-Y-X Euler angles of ``ned_R_frd``; deckland's are of ``enu_R_flu`` (roll equal, pitch and yaw
rate negated, yaw ``pi/2 - yaw_ned``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from deckland._validate import FloatArray
from deckland.frames import (
    enu_to_ned,
    ned_frd_to_enu_flu,
    ned_to_enu,
    rotation_from_rpy,
    rpy_from_rotation,
    wrap_angle,
    yaw_ned_from_enu,
)
from deckland.messages import GimbalAngles, Odometry, VelocityCommand


@dataclass(frozen=True)
class NedSetpoint:
    """A velocity + yaw-rate set-point of SET_POSITION_TARGET_LOCAL_NED.

    Attributes:
        vn_mps: North velocity, m/s.
        ve_mps: East velocity, m/s.
        vd_mps: Down velocity, m/s.
        yaw_rate_radps: Yaw rate, NED sense (positive clockwise seen from above), rad/s.
    """

    vn_mps: float
    ve_mps: float
    vd_mps: float
    yaw_rate_radps: float

    def is_finite(self) -> bool:
        """Whether every component is finite."""
        return all(
            math.isfinite(v) for v in (self.vn_mps, self.ve_mps, self.vd_mps, self.yaw_rate_radps)
        )


#: The set-point that holds position-ish: zero velocity, zero yaw rate.
ZERO_SETPOINT = NedSetpoint(0.0, 0.0, 0.0, 0.0)


def heading_command_to_ned(command: VelocityCommand, yaw_enu_rad: float) -> NedSetpoint:
    """The mission's heading-frame velocity command as a LOCAL_NED velocity set-point.

    Args:
        command: Velocity in the heading frame H (forward, left, up), m/s; yaw rate
            counter-clockwise, rad/s.
        yaw_enu_rad: Current yaw of the vehicle in ENU (what H is aligned with), radians.

    Returns:
        North/east/down velocity and the clockwise yaw rate.

    Raises:
        ValueError: If the yaw is not finite.
    """
    if not math.isfinite(yaw_enu_rad):
        raise ValueError(f"yaw_enu_rad: must be finite, got {yaw_enu_rad!r}")
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    v_enu = np.array(
        [c * command.vx_mps - s * command.vy_mps, s * command.vx_mps + c * command.vy_mps,
         command.vz_mps]
    )
    v_ned = enu_to_ned(v_enu)
    return NedSetpoint(float(v_ned[0]), float(v_ned[1]), float(v_ned[2]),
                       -float(command.yaw_rate_radps))


def attitude_ned_to_enu(roll_rad: float, pitch_rad: float, yaw_rad: float
                        ) -> tuple[float, float, float]:
    """ATTITUDE angles (of ``ned_R_frd``) -> deckland's (roll, pitch, yaw) of ``enu_R_flu``."""
    R = ned_frd_to_enu_flu(rotation_from_rpy(roll_rad, pitch_rad, yaw_rad))
    return rpy_from_rotation(R)


def quaternion_to_rotation(q_wxyz: object) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` -> rotation matrix (normalised first).

    Raises:
        ValueError: If it is not four finite numbers with a non-zero norm.
    """
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q: expected 4 finite numbers (w, x, y, z), got {q_wxyz!r}")
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise ValueError("q: zero quaternion")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quaternion(R: FloatArray) -> FloatArray:
    """Rotation matrix -> unit quaternion ``(w, x, y, z)`` with ``w >= 0``."""
    m = np.asarray(R, dtype=np.float64)
    tr = float(np.trace(m))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
                      (m[1, 0] - m[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-12))
        q = np.zeros(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = q / np.linalg.norm(q)
    out: FloatArray = q if q[0] >= 0.0 else -q
    return out


def odometry_from_local_ned(
    t_s: float,
    x_m: float, y_m: float, z_m: float,
    vx_mps: float, vy_mps: float, vz_mps: float,
    roll_rad: float, pitch_rad: float, yaw_rad: float,
) -> Odometry:
    """LOCAL_POSITION_NED + ATTITUDE (NED, FRD angles) -> :class:`Odometry` (ENU, FLU).

    Raises:
        ValueError: If a value is not finite.
    """
    vals = (x_m, y_m, z_m, vx_mps, vy_mps, vz_mps, roll_rad, pitch_rad, yaw_rad)
    if not all(math.isfinite(float(v)) for v in vals):
        raise ValueError(f"local position / attitude: non-finite value in {vals}")
    p = ned_to_enu([x_m, y_m, z_m])
    v = ned_to_enu([vx_mps, vy_mps, vz_mps])
    r, pt, yw = attitude_ned_to_enu(roll_rad, pitch_rad, yaw_rad)
    return Odometry(t_s, p, v, r, pt, yw, float(p[2]))


def odometry_from_odometry_msg(
    t_s: float,
    position_ned_m: object,
    q_wxyz: object,
    velocity_mps: object,
    velocity_in_body_frd: bool,
) -> Odometry:
    """ODOMETRY (331) -> :class:`Odometry`.

    Args:
        t_s: Receive time stamp, seconds.
        position_ned_m: (3,) x, y, z in LOCAL_NED, metres.
        q_wxyz: Attitude ``ned_R_frd`` as a quaternion.
        velocity_mps: (3,) velocity, m/s, in body FRD (``velocity_in_body_frd``, PX4's
            ``child_frame_id`` BODY_FRD) or in LOCAL_NED.
        velocity_in_body_frd: Which frame the velocity is in.

    Raises:
        ValueError: If a value is not finite.
    """
    p_ned = np.asarray(position_ned_m, dtype=np.float64).reshape(-1)
    v = np.asarray(velocity_mps, dtype=np.float64).reshape(-1)
    if p_ned.shape != (3,) or v.shape != (3,) or not (
        np.all(np.isfinite(p_ned)) and np.all(np.isfinite(v))
    ):
        raise ValueError("odometry: position and velocity must be 3 finite numbers each")
    n_R_f = quaternion_to_rotation(q_wxyz)
    v_ned = n_R_f @ v if velocity_in_body_frd else v
    roll, pitch, yaw = rpy_from_rotation(ned_frd_to_enu_flu(n_R_f))
    p = ned_to_enu(p_ned)
    return Odometry(t_s, p, ned_to_enu(v_ned), roll, pitch, yaw, float(p[2]))


def gimbal_from_mavlink(roll_rad: float, pitch_rad: float, yaw_rad: float) -> GimbalAngles:
    """MAVLink gimbal angles (FRD sense: pitch up, yaw right positive) -> :class:`GimbalAngles`.

    The angles are relative to the vehicle's heading frame (GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE
    _FRAME, or MOUNT_STATUS); deckland's pitch is positive *down* and its yaw positive left.
    """
    return GimbalAngles(float(roll_rad), -float(pitch_rad), wrap_angle(-float(yaw_rad)))


def gimbal_from_quaternion(q_wxyz: object) -> GimbalAngles:
    """GIMBAL_DEVICE_ATTITUDE_STATUS ``q`` (heading-aligned FRD frame) -> angles.

    Raises:
        ValueError: If the quaternion is not valid (e.g. NaN: no attitude reported).
    """
    r, p, y = rpy_from_rotation(quaternion_to_rotation(q_wxyz))
    return gimbal_from_mavlink(r, p, y)


def gimbal_pitch_to_mavlink_deg(pitch_rad: float) -> float:
    """Gimbal pitch: deckland's (positive down, rad) -> MAVLink's (positive up, deg)."""
    return -math.degrees(float(pitch_rad))


class LaserSlot(Enum):
    """Which of deckland's lasers a DISTANCE_SENSOR is (index into ``laser_ranges_m``)."""

    DOWN = 0
    LEFT = 1
    RIGHT = 2


def distance_m(current_cm: int, min_cm: int, max_cm: int) -> float:
    """DISTANCE_SENSOR reading in metres; NaN when out of range (ArduPilot/PX4 convention)."""
    if current_cm > max_cm or current_cm < min_cm or current_cm <= 0:
        return math.nan
    return float(current_cm) / 100.0


def slot_from_orientation(
    orientation: int, q_wxyz: object, side_threshold: float = 0.2
) -> LaserSlot | None:
    """Classify a distance sensor by its pointing direction.

    ``MAV_SENSOR_ROTATION_PITCH_270`` (25) points down. ``MAV_SENSOR_ROTATION_CUSTOM`` (100)
    uses the quaternion (body FRD -> sensor): the sensor axis is the rotated FRD x axis; a
    downward axis with a component to the left (FRD -y) is the left laser, to the right the
    right one.

    Returns:
        The slot, or None if the sensor does not point down (or the quaternion is invalid).
    """
    if orientation == 25:
        return LaserSlot.DOWN
    if orientation != 100:
        return None
    try:
        axis = quaternion_to_rotation(q_wxyz) @ np.array([1.0, 0.0, 0.0])
    except ValueError:
        return None
    if axis[2] < 0.5:  # must point mostly down (FRD z)
        return None
    if axis[1] < -side_threshold:
        return LaserSlot.LEFT
    if axis[1] > side_threshold:
        return LaserSlot.RIGHT
    return LaserSlot.DOWN


def yaw_ned(odometry_yaw_enu_rad: float) -> float:
    """NED yaw of an ENU yaw (re-exported for the commander's logs)."""
    return yaw_ned_from_enu(odometry_yaw_enu_rad)
