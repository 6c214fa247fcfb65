"""Image features of a moving deck propagated from a frame's capture time to the command's time.

A detection describes the deck as it was when its frame was exposed; by the time the mission
commands on it, the frame has aged by the camera's transport, the detector's compute time and
the wait for the next detection (tens to hundreds of milliseconds onboard). Flight stacks
propagate the landing target over that lag with the target's estimated motion and the
vehicle's own (ArduPilot's ``PLND_LAG``, PX4's landing-target estimator). For IBVS the features
themselves are propagated: each normalized feature ``(x, y)`` is back-projected onto the deck
plane (known height of the camera above it), moved by the deck's displacement minus the
camera's over the lag, and re-projected into a camera with the same orientation relative to
the heading frame ``H`` (which turns with the UAV's yaw).

Derivation (frames as in DESIGN.md; ``L`` is a level frame with world axes at the camera):
the ray of a feature is ``r_H = h_R_c (x, y, 1)``; it meets the plane ``z_H = -h`` at
``P_H = h r_H / (-r_H[2])``; in level world axes ``P_L = R_z(psi_0) P_H``; after the lag the
point relative to the camera is ``P_L' = P_L + d`` with ``d`` the deck's displacement minus the
camera's; back in the new heading frame ``P_H' = R_z(psi_1)^T P_L'`` and in the camera
``P_c' = h_R_c^T P_H'``, whose perspective division gives the propagated feature. For points on
the plane this is exact (the test projects a deck moving at known velocity seen from a moving,
turning UAV at both times).
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float, positive_float
from deckland.frames import check_rotation, rot_z

__all__ = ["camera_displacement_w", "propagate_plane_features"]


def propagate_plane_features(
    s: object,
    h_R_c: object,
    camera_height_m: float,
    relative_displacement_w_m: object,
    yaw_capture_rad: float,
    yaw_now_rad: float,
) -> FloatArray:
    """Normalized features of points on a horizontal plane, propagated over a time lag.

    Args:
        s: (N, 2) normalized features ``(x, y)`` at the capture time.
        h_R_c: (3, 3) camera orientation in the heading frame ``H`` (the same at both times:
            a stabilised gimbal or the virtual camera of the servo).
        camera_height_m: Height of the optical centre above the plane at capture, metres (> 0).
        relative_displacement_w_m: (3,) displacement of the plane's points minus that of the
            optical centre over the lag, ENU axes, metres.
        yaw_capture_rad: Heading of ``H`` at capture (ENU yaw), radians.
        yaw_now_rad: Heading of ``H`` at the command time, radians.

    Returns:
        (N, 2) the features the camera would see at the command time.

    Raises:
        ValueError: On bad shapes, NaN/inf, a non-positive height, a feature whose ray does not
            meet the plane below the camera, or a point that ends behind the camera.
    """
    pts = as_float_array(s, "s", (None, 2))
    R = check_rotation(h_R_c, "h_R_c")
    h = positive_float(camera_height_m, "camera_height_m")
    d = as_float_array(relative_displacement_w_m, "relative_displacement_w_m", (3,))
    psi0 = finite_float(yaw_capture_rad, "yaw_capture_rad")
    psi1 = finite_float(yaw_now_rad, "yaw_now_rad")
    rays_h = np.column_stack([pts, np.ones(pts.shape[0])]) @ R.T  # (N, 3) in H
    down = -rays_h[:, 2]
    if np.any(down <= 1e-9):
        raise ValueError("s: a feature's ray does not meet the plane below the camera")
    p_h = rays_h * (h / down)[:, None]
    p_l = p_h @ rot_z(psi0).T + d
    p_c = p_l @ rot_z(psi1) @ R  # (R_z(psi1)^T p)^T = p^T R_z(psi1); then h_R_c^T
    if np.any(p_c[:, 2] <= 1e-9):
        raise ValueError("s: a propagated point is behind the camera")
    return np.asarray(p_c[:, :2] / p_c[:, 2:3])


def camera_displacement_w(
    body_displacement_w_m: object,
    b_t_c_m: object,
    yaw_capture_rad: float,
    yaw_now_rad: float,
) -> FloatArray:
    """Displacement of a body-mounted optical centre, ENU metres (level body: roll, pitch 0).

    Args:
        body_displacement_w_m: (3,) displacement of the body origin, ENU, metres.
        b_t_c_m: (3,) optical centre in the body frame FLU, metres.
        yaw_capture_rad: Yaw at the start, radians.
        yaw_now_rad: Yaw at the end, radians.

    Returns:
        (3,) ``d_body + (R_z(psi_1) - R_z(psi_0)) b_t_c``.
    """
    db = as_float_array(body_displacement_w_m, "body_displacement_w_m", (3,))
    t = as_float_array(b_t_c_m, "b_t_c_m", (3,))
    if not (math.isfinite(yaw_capture_rad) and math.isfinite(yaw_now_rad)):
        raise ValueError("yaw: must be finite")
    return np.asarray(db + (rot_z(yaw_now_rad) - rot_z(yaw_capture_rad)) @ t)
