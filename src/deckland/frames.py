"""Frame and unit conventions: rotations, twists and frame conversions (the one place for them).

Conventions (see DESIGN.md):

* World ``W`` is ENU (x east, y north, z up).
* Body ``B`` is FLU (x forward, y left, z up). Velocity commands are expressed in the *heading*
  frame ``H``: the body frame with roll and pitch removed (yaw-aligned, level), as the body-frame
  velocity setpoints of DJI's SDK and PX4's offboard mode are. For a level vehicle ``H == B``.
* Gimbal ``G`` is FLU-like, attached to the camera mount; ``b_R_g`` comes from the gimbal's
  roll, pitch and yaw angles (positive pitch looks *down*, the right-hand rule about FLU's y).
* Camera ``C`` is the optical frame (x right, y down, z forward along the optical axis).
* ``a_R_b`` maps vectors from frame b to frame a; ``a_t_b`` is the origin of b expressed in a.
* Roll-pitch-yaw are the aerospace Z-Y-X (intrinsic) angles: ``a_R_b = Rz(yaw) @ Ry(pitch) @
  Rx(roll)``.
* NED and FRD appear only in ``adapters/``; the conversions live here so there is one copy.
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float

#: ``g_R_c``: optical camera frame (x right, y down, z forward) expressed in an FLU mount frame.
G_R_C: FloatArray = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: ENU <-> NED axis swap (its own inverse): ``ned_R_enu``.
NED_R_ENU: FloatArray = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: FLU <-> FRD axis flip (its own inverse): ``frd_R_flu``.
FRD_R_FLU: FloatArray = np.diag([1.0, -1.0, -1.0])


def rot_x(angle_rad: float) -> FloatArray:
    """Rotation about the x axis by ``angle_rad`` (right-hand rule)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> FloatArray:
    """Rotation about the y axis by ``angle_rad`` (right-hand rule)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> FloatArray:
    """Rotation about the z axis by ``angle_rad`` (right-hand rule)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Rotation ``a_R_b = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (aerospace Z-Y-X order).

    Args:
        roll_rad: Rotation about the b frame's x axis, radians.
        pitch_rad: Rotation about the intermediate y axis, radians.
        yaw_rad: Rotation about a's z axis, radians.

    Returns:
        (3, 3) rotation matrix.

    Raises:
        ValueError: If an angle is not finite.
    """
    r = finite_float(roll_rad, "roll_rad")
    p = finite_float(pitch_rad, "pitch_rad")
    y = finite_float(yaw_rad, "yaw_rad")
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def rpy_from_rotation(a_R_b: FloatArray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_rpy`: ``(roll, pitch, yaw)`` in radians.

    Pitch is in ``[-pi/2, pi/2]``; at gimbal lock (|pitch| = pi/2) roll is set to 0.

    Raises:
        ValueError: If ``a_R_b`` is not a rotation matrix.
    """
    R = check_rotation(a_R_b, "a_R_b")
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) > 1.0 - 1e-12:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def is_rotation(matrix: FloatArray, tol: float = 1e-6) -> bool:
    """Whether ``matrix`` is a finite 3x3 proper rotation (orthonormal, det +1) within ``tol``."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        return False
    return bool(
        np.allclose(m.T @ m, np.eye(3), atol=tol) and abs(np.linalg.det(m) - 1.0) < tol
    )


def check_rotation(matrix: object, name: str, tol: float = 1e-6) -> FloatArray:
    """Return ``matrix`` as a float (3, 3) rotation or raise ``ValueError`` naming ``name``."""
    m = as_float_array(matrix, name, (3, 3))
    if not is_rotation(m, tol):
        raise ValueError(
            f"{name}: not a rotation matrix (needs R.T @ R = I and det(R) = +1 within {tol}); "
            f"det = {np.linalg.det(m):.6g}"
        )
    return m


def skew(v: object) -> FloatArray:
    """Skew-symmetric matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``."""
    a = as_float_array(v, "v", (3,))
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def velocity_twist(c_R_b: object, c_t_b_m: object) -> FloatArray:
    """Velocity twist transform ``cVb = [[R, skew(t) @ R], [0, R]]``.

    Maps a twist ``(v, w)`` of frame b expressed in b to the twist of a frame c rigidly attached
    to b, expressed in c (ViSP's ``vpVelocityTwistMatrix(cMb)``).

    Args:
        c_R_b: (3, 3) rotation from b to c.
        c_t_b_m: (3,) origin of b expressed in c, metres.

    Returns:
        (6, 6) matrix.

    Raises:
        ValueError: If ``c_R_b`` is not a rotation or an input is not finite or has a wrong shape.
    """
    R = check_rotation(c_R_b, "c_R_b")
    t = as_float_array(c_t_b_m, "c_t_b_m", (3,))
    out = np.zeros((6, 6))
    out[:3, :3] = R
    out[:3, 3:] = skew(t) @ R
    out[3:, 3:] = R
    return out


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to ``[-pi, pi)``."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def heading_R_body(roll_rad: float, pitch_rad: float) -> FloatArray:
    """``h_R_b``: body-frame vectors in the level, yaw-aligned heading frame."""
    return rotation_from_rpy(roll_rad, pitch_rad, 0.0)


def body_R_camera(
    gimbal_roll_rad: float, gimbal_pitch_rad: float, gimbal_yaw_rad: float
) -> FloatArray:
    """``b_R_c`` for a camera on a gimbal with the given angles relative to the frame ``b``.

    ``b`` is whatever frame the angles are measured against (the heading frame for a stabilised
    gimbal). Angles are Z-Y-X: zero looks forward, positive pitch looks down.
    """
    return rotation_from_rpy(gimbal_roll_rad, gimbal_pitch_rad, gimbal_yaw_rad) @ G_R_C


def camera_from_body(b_R_c: object, b_t_c_m: object) -> tuple[FloatArray, FloatArray]:
    """Invert a camera mount: ``(c_R_b, c_t_b_m)`` from ``(b_R_c, b_t_c_m)``.

    Args:
        b_R_c: (3, 3) camera orientation in the body (or heading) frame.
        b_t_c_m: (3,) camera optical centre in the body frame, metres.

    Returns:
        ``c_R_b`` and ``c_t_b_m`` (origin of b expressed in c), as used by :func:`velocity_twist`.
    """
    R = check_rotation(b_R_c, "b_R_c")
    t = as_float_array(b_t_c_m, "b_t_c_m", (3,))
    c_R_b = R.T
    return c_R_b, -(c_R_b @ t)


def enu_to_ned(v_enu: object) -> FloatArray:
    """Vector (3,) from ENU to NED (the same swap converts back: see :func:`ned_to_enu`)."""
    return NED_R_ENU @ as_float_array(v_enu, "v_enu", (3,))


def ned_to_enu(v_ned: object) -> FloatArray:
    """Vector (3,) from NED to ENU."""
    return NED_R_ENU @ as_float_array(v_ned, "v_ned", (3,))


def flu_to_frd(v_flu: object) -> FloatArray:
    """Vector (3,) from FLU to FRD."""
    return FRD_R_FLU @ as_float_array(v_flu, "v_flu", (3,))


def frd_to_flu(v_frd: object) -> FloatArray:
    """Vector (3,) from FRD to FLU."""
    return FRD_R_FLU @ as_float_array(v_frd, "v_frd", (3,))


def enu_flu_to_ned_frd(w_R_b: object) -> FloatArray:
    """Attitude ``enu_R_flu`` to ``ned_R_frd`` (e.g. for a MAVLink attitude)."""
    R = check_rotation(w_R_b, "w_R_b")
    return NED_R_ENU @ R @ FRD_R_FLU


def ned_frd_to_enu_flu(n_R_f: object) -> FloatArray:
    """Attitude ``ned_R_frd`` to ``enu_R_flu``."""
    R = check_rotation(n_R_f, "n_R_f")
    return NED_R_ENU @ R @ FRD_R_FLU


def yaw_enu_from_ned(yaw_ned_rad: float) -> float:
    """Heading in NED (0 north, clockwise) to ENU yaw (0 east, counter-clockwise)."""
    return wrap_angle(math.pi / 2.0 - finite_float(yaw_ned_rad, "yaw_ned_rad"))


def yaw_ned_from_enu(yaw_enu_rad: float) -> float:
    """ENU yaw (0 east, counter-clockwise) to NED heading (0 north, clockwise)."""
    return wrap_angle(math.pi / 2.0 - finite_float(yaw_enu_rad, "yaw_enu_rad"))
