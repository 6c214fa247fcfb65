"""Image-based visual servoing law of Keipour et al. (Sensors 2022, Section 3.4).

The command is

    v = -gain * pinv(L(s*, Z*) @ cVb @ bJb) @ (s - s*) + v_ff

with ``s`` five normalized point features (the deck ellipse's centre and the four corners of its
circumscribing rectangle), ``L`` the point interaction matrix evaluated once at the desired
features ``s*`` and depth ``Z*`` (kept constant for robustness, ViSP's ``DESIRED`` option),
``cVb`` the camera-from-body velocity twist (computed every tick from the gimbal angles), ``bJb``
the selector of the four controllable velocities ``(vx, vy, vz, yaw_rate)`` and ``v_ff`` the
vehicle's velocity in the body frame as feed-forward. This is ViSP's ``vpServo`` with
``EYEINHAND_L_cVe_eJe`` and a pseudo-inverse threshold of 1e-6 relative to the largest singular
value. Two misprints in the paper are corrected: the y-row of ``L`` holds ``1 + y^2`` and the
leading sign is minus for the error ``s - s*``.
"""

from __future__ import annotations

import numpy as np

from deckland._validate import FloatArray, as_float_array, positive_float
from deckland.frames import check_rotation, velocity_twist

__all__ = [
    "PINV_RCOND",
    "UAV_JACOBIAN",
    "IbvsController",
    "ibvs_command",
    "point_interaction_matrix",
    "velocity_twist",
]

#: Relative singular-value threshold of the pseudo-inverse (ViSP's default 1e-6).
PINV_RCOND = 1e-6

#: ``bJb``: (6, 4) selector mapping ``(vx, vy, vz, yaw_rate)`` to the body twist
#: ``(vx, vy, vz, wx, wy, wz)``; roll and pitch rates are not controlled directly.
UAV_JACOBIAN: FloatArray = np.zeros((6, 4))
UAV_JACOBIAN[0, 0] = UAV_JACOBIAN[1, 1] = UAV_JACOBIAN[2, 2] = UAV_JACOBIAN[5, 3] = 1.0
UAV_JACOBIAN.setflags(write=False)


def point_interaction_matrix(points: object, depth_m: object) -> FloatArray:
    """Interaction matrix of normalized image points (Chaumette & Hutchinson 2006).

    Args:
        points: (N, 2) normalized image coordinates ``(x, y)``.
        depth_m: Depth of the points along the optical axis, metres: a scalar for all points or
            an (N,) array; every depth must be > 0.

    Returns:
        (2N, 6) matrix; rows ``2i`` and ``2i + 1`` are
        ``[-1/Z, 0, x/Z, x*y, -(1+x^2), y]`` and ``[0, -1/Z, y/Z, 1+y^2, -x*y, -x]``.

    Raises:
        ValueError: On a wrong shape, NaN/inf, or a non-positive depth.
    """
    p = as_float_array(points, "points", (None, 2))
    z = np.asarray(depth_m, dtype=np.float64)
    if z.ndim == 0:
        z = np.full(p.shape[0], positive_float(z, "depth_m"))
    else:
        z = as_float_array(z, "depth_m", (p.shape[0],))
        if np.any(z <= 0.0):
            raise ValueError(f"depth_m: every depth must be > 0, got {z!r}")
    x, y = p[:, 0], p[:, 1]
    inv_z = 1.0 / z
    L = np.zeros((2 * p.shape[0], 6))
    L[0::2, 0] = -inv_z
    L[0::2, 2] = x * inv_z
    L[0::2, 3] = x * y
    L[0::2, 4] = -(1.0 + x * x)
    L[0::2, 5] = y
    L[1::2, 1] = -inv_z
    L[1::2, 2] = y * inv_z
    L[1::2, 3] = 1.0 + y * y
    L[1::2, 4] = -x * y
    L[1::2, 5] = -x
    return L


def _check_features(value: object, name: str) -> FloatArray:
    return as_float_array(value, name, (5, 2))


def _command(
    L: FloatArray,
    s: FloatArray,
    s_star: FloatArray,
    gain: float,
    c_R_b: FloatArray,
    c_t_b_m: FloatArray,
    v_ff: FloatArray,
) -> FloatArray:
    task_jacobian = L @ velocity_twist(c_R_b, c_t_b_m) @ UAV_JACOBIAN
    error = (s - s_star).ravel()
    return np.asarray(-gain * (np.linalg.pinv(task_jacobian, rcond=PINV_RCOND) @ error) + v_ff)


def ibvs_command(
    s: object,
    s_star: object,
    z_star_m: float,
    gain: float,
    c_R_b: object,
    c_t_b_m: object,
    v_ff: object,
) -> FloatArray:
    """One IBVS velocity command (stateless form of :class:`IbvsController`).

    Args:
        s: (5, 2) current normalized features (ellipse centre first, then the four corners).
        s_star: (5, 2) desired normalized features, same order.
        z_star_m: Desired depth of the deck along the optical axis, metres (> 0).
        gain: Proportional gain lambda, 1/s (> 0).
        c_R_b: (3, 3) rotation from the body (heading) frame to the camera frame.
        c_t_b_m: (3,) origin of the body frame expressed in the camera frame, metres.
        v_ff: (4,) feed-forward ``[vx, vy, vz, yaw_rate]`` in the body frame (m/s, rad/s).

    Returns:
        (4,) command ``[vx_mps, vy_mps, vz_mps, yaw_rate_radps]`` in the body frame.

    Raises:
        ValueError: On wrong shapes, NaN/inf, ``z_star_m <= 0``, ``gain <= 0`` or a ``c_R_b`` that
            is not a rotation.
    """
    s_arr = _check_features(s, "s")
    s_star_arr = _check_features(s_star, "s_star")
    z = positive_float(z_star_m, "z_star_m")
    g = positive_float(gain, "gain")
    R = check_rotation(c_R_b, "c_R_b")
    t = as_float_array(c_t_b_m, "c_t_b_m", (3,))
    ff = as_float_array(v_ff, "v_ff", (4,))
    return _command(point_interaction_matrix(s_star_arr, z), s_arr, s_star_arr, g, R, t, ff)


class IbvsController:
    """IBVS with the interaction matrix computed once at ``(s*, Z*)``.

    The gimbal moves, so the camera-from-body twist is passed every tick.

    Args:
        s_star: (5, 2) desired normalized features.
        z_star_m: Desired depth, metres (> 0).
        gain: Proportional gain, 1/s (> 0).
    """

    def __init__(self, s_star: object, z_star_m: float, gain: float) -> None:
        self.s_star: FloatArray = _check_features(s_star, "s_star")
        self.z_star_m = positive_float(z_star_m, "z_star_m")
        self.gain = positive_float(gain, "gain")
        self.interaction_matrix: FloatArray = point_interaction_matrix(self.s_star, self.z_star_m)

    def error(self, s: object) -> FloatArray:
        """Feature error ``s - s*`` as a (10,) vector."""
        return (_check_features(s, "s") - self.s_star).ravel()

    def command(self, s: object, c_R_b: object, c_t_b_m: object, v_ff: object) -> FloatArray:
        """Velocity command for the current features; see :func:`ibvs_command`."""
        s_arr = _check_features(s, "s")
        R = check_rotation(c_R_b, "c_R_b")
        t = as_float_array(c_t_b_m, "c_t_b_m", (3,))
        ff = as_float_array(v_ff, "v_ff", (4,))
        return _command(self.interaction_matrix, s_arr, self.s_star, self.gain, R, t, ff)
