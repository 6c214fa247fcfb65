"""Geometry of the deck seen by the gimbaled camera: poses, circle projection, back-projection.

Frames (DESIGN.md): world ``W`` ENU, body ``B`` FLU, heading ``H`` (level, yaw-aligned), camera
``C`` optical. Gimbal angles are relative to ``H``; the camera's optical centre sits at
``b_t_c_m`` in the body frame. The deck is a horizontal plane (normal = world up) carrying a
circle of known diameter. Pure functions only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float, positive_float
from deckland.camera import PinholeCamera
from deckland.frames import body_R_camera, heading_R_body, rot_z
from deckland.messages import GimbalAngles

__all__ = [
    "CameraPose",
    "ConicEllipse",
    "back_project_to_plane",
    "camera_pose_world",
    "circle_center_px",
    "conic_from_ellipse",
    "down_lidar_spot_deck_m",
    "ellipse_from_conic",
    "ellipse_leaves_frame",
    "lidar_body_z_w_m",
    "project_circle",
    "rotate_ellipse",
]


@dataclass(frozen=True)
class CameraPose:
    """Camera pose in the world.

    Attributes:
        w_R_c: (3, 3) rotation from the camera optical frame to ENU.
        w_t_c_m: (3,) camera optical centre in ENU, metres.
    """

    w_R_c: FloatArray
    w_t_c_m: FloatArray


@dataclass(frozen=True)
class ConicEllipse:
    """An image ellipse in OpenCV RotatedRect convention (pixels).

    Attributes:
        center_px: (2,) centre of the ellipse (not the image of the circle's centre), pixels.
        axes_px: (2,) full axis lengths ``(width, height)``; width is along ``angle_deg``.
        angle_deg: Direction of the width axis from the image x axis, degrees.
    """

    center_px: FloatArray
    axes_px: FloatArray
    angle_deg: float


def camera_pose_world(
    position_w_m: object,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    gimbal: GimbalAngles,
    b_t_c_m: object,
) -> CameraPose:
    """Camera pose from the UAV's pose and the gimbal angles (relative to ``H``).

    Args:
        position_w_m: (3,) body origin in ENU, metres.
        roll_rad: Body roll, radians.
        pitch_rad: Body pitch, radians.
        yaw_rad: Body yaw (ENU, 0 = east), radians.
        gimbal: Gimbal angles relative to the heading frame.
        b_t_c_m: (3,) camera optical centre in the body frame, metres.

    Returns:
        The camera pose ``(w_R_c, w_t_c_m)``.
    """
    p = as_float_array(position_w_m, "position_w_m", (3,))
    t = as_float_array(b_t_c_m, "b_t_c_m", (3,))
    w_R_h = rot_z(finite_float(yaw_rad, "yaw_rad"))
    h_R_b = heading_R_body(roll_rad, pitch_rad)
    h_R_c = body_R_camera(gimbal.roll_rad, gimbal.pitch_rad, gimbal.yaw_rad)
    return CameraPose(w_R_h @ h_R_c, p + w_R_h @ h_R_b @ t)


def project_circle(
    camera: PinholeCamera,
    pose: CameraPose,
    center_w_m: object,
    diameter_m: float,
) -> ConicEllipse | None:
    """Exact image of a horizontal circle under the ideal pinhole ``K`` (distortion ignored).

    The circle (centre ``center_w_m``, normal = world up) maps by the plane-to-image homography
    ``G = K @ [c_R_w e1, c_R_w e2, c_R_w (c - t)]`` to the conic ``G^-T diag(1, 1, -r^2) G^-1``.

    Args:
        camera: Intrinsics.
        pose: Camera pose in the world.
        center_w_m: (3,) circle centre in ENU, metres.
        diameter_m: Circle diameter, metres (> 0).

    Returns:
        The image ellipse, or None when part of the circle is not in front of the camera (its
        image is then not a bounded ellipse).
    """
    c = as_float_array(center_w_m, "center_w_m", (3,))
    r = positive_float(diameter_m, "diameter_m") / 2.0
    c_R_w = pose.w_R_c.T
    H = np.column_stack([c_R_w[:, 0], c_R_w[:, 1], c_R_w @ (c - pose.w_t_c_m)])
    # Every circle point must have camera z > 0 (with a margin against a degenerate conic).
    if H[2, 2] - r * math.hypot(H[2, 0], H[2, 1]) <= 1e-6 * max(1.0, abs(H[2, 2])):
        return None
    G = camera.K @ H
    G_inv = np.linalg.inv(G)
    return ellipse_from_conic(G_inv.T @ np.diag([1.0, 1.0, -r * r]) @ G_inv)


def conic_from_ellipse(center_px: object, axes_px: object, angle_deg: float) -> FloatArray:
    """(3, 3) symmetric conic matrix ``C`` with ``x^T C x = 0`` on the ellipse (homogeneous px).

    Args:
        center_px: (2,) centre, pixels.
        axes_px: (2,) full axis lengths ``(width, height)``, pixels (> 0).
        angle_deg: Direction of the width axis from the image x axis, degrees.
    """
    c = as_float_array(center_px, "center_px", (2,))
    ax = as_float_array(axes_px, "axes_px", (2,))
    if np.any(ax <= 0.0):
        raise ValueError(f"axes_px: both axes must be > 0, got {ax!r}")
    a = math.radians(finite_float(angle_deg, "angle_deg"))
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    A = np.outer(u, u) / (0.5 * ax[0]) ** 2 + np.outer(v, v) / (0.5 * ax[1]) ** 2
    C = np.zeros((3, 3))
    C[:2, :2] = A
    C[:2, 2] = C[2, :2] = -A @ c
    C[2, 2] = float(c @ A @ c) - 1.0
    return C


def ellipse_from_conic(C: FloatArray) -> ConicEllipse | None:
    """The ellipse of a conic matrix, or None if the conic is not a real bounded ellipse."""
    if not np.all(np.isfinite(C)):
        return None
    A = C[:2, :2]
    b = C[:2, 2]
    if np.linalg.det(A) <= 0.0:
        return None
    center = np.asarray(-np.linalg.solve(A, b), dtype=np.float64)
    k = float(C[2, 2] + b @ center)
    eigval, eigvec = np.linalg.eigh(A)
    if k * eigval[0] >= 0.0 or k * eigval[1] >= 0.0:
        return None
    semi = np.asarray(np.sqrt(-k / eigval), dtype=np.float64)  # ascending eigval: semi desc.
    major = eigvec[:, 0]
    angle_deg = math.degrees(math.atan2(major[1], major[0]))
    return ConicEllipse(center, 2.0 * semi, angle_deg)


def rotate_ellipse(
    camera: PinholeCamera,
    center_px: object,
    axes_px: object,
    angle_deg: float,
    v_R_c: object,
) -> ConicEllipse | None:
    """The ellipse as a camera rotated by ``v_R_c`` about its optical centre would see it.

    A pure rotation maps the image by the homography ``K v_R_c K^-1`` (ideal pinhole), so the
    conic maps exactly; this is how the mission "de-rotates" a detection into a virtual camera
    with the landing pose's orientation.

    Args:
        camera: Intrinsics (distortion ignored: the ellipse is taken as fitted).
        center_px: (2,) ellipse centre, pixels.
        axes_px: (2,) full axes, pixels.
        angle_deg: Width-axis angle, degrees.
        v_R_c: (3, 3) rotation from the real camera frame to the virtual camera frame.

    Returns:
        The ellipse in the virtual image (pixels), or None if it is not a bounded ellipse there
        (the circle crosses the virtual camera's focal plane).
    """
    R = as_float_array(v_R_c, "v_R_c", (3, 3))
    K = camera.K
    Hm = K @ R @ np.linalg.inv(K)
    H_inv = np.linalg.inv(Hm)
    C = conic_from_ellipse(center_px, axes_px, angle_deg)
    return ellipse_from_conic(H_inv.T @ C @ H_inv)


def circle_center_px(
    camera: PinholeCamera,
    center_px: object,
    axes_px: object,
    angle_deg: float,
    w_R_c: object,
) -> FloatArray | None:
    """The image of a horizontal circle's centre (not the centre of its image ellipse), pixels.

    Under perspective the centre of a circle's image ellipse is not the image of the circle's
    centre: the near half of the circle looks larger, so the ellipse's centre lies nearer the
    camera (centimetres at a few metres, growing with the obliqueness of the view and the
    circle's size). The image of the centre is the pole of the plane's vanishing line with
    respect to the ellipse's conic: ``x_c ~ C^-1 l``, ``l = K^-T n_c``, ``n_c`` the plane's normal
    (world up) in the camera frame (Hartley & Zisserman, Multiple View Geometry, 8.6).

    Args:
        camera: Intrinsics (ideal pinhole; distortion ignored: the ellipse is taken as fitted).
        center_px: (2,) ellipse centre, pixels.
        axes_px: (2,) full axes, pixels.
        angle_deg: Width-axis angle, degrees.
        w_R_c: (3, 3) rotation from the camera optical frame to ENU.

    Returns:
        (2,) pixel of the circle's centre, or None if it is not finite (a degenerate view).
    """
    R = as_float_array(w_R_c, "w_R_c", (3, 3))
    C = conic_from_ellipse(center_px, axes_px, angle_deg)
    n_c = R.T @ np.array([0.0, 0.0, 1.0])
    line = np.linalg.solve(camera.K.T, n_c)
    try:
        x = np.linalg.solve(C, line)
    except np.linalg.LinAlgError:
        return None
    if not (np.all(np.isfinite(x)) and abs(float(x[2])) > 1e-12):
        return None
    return np.asarray(x[:2] / x[2], dtype=np.float64)


def back_project_to_plane(
    camera: PinholeCamera, pixel: object, pose: CameraPose, plane_z_w_m: float
) -> FloatArray | None:
    """Intersect the viewing ray of a pixel with the horizontal plane ``z = plane_z_w_m``.

    Args:
        camera: Intrinsics (distortion is removed).
        pixel: (2,) pixel coordinates.
        pose: Camera pose in the world.
        plane_z_w_m: Height of the plane in ENU, metres.

    Returns:
        (3,) intersection in ENU, metres, or None if the ray does not hit the plane in front of
        the camera (or the inputs are not finite).
    """
    px = np.asarray(pixel, dtype=np.float64).reshape(-1)
    if px.shape != (2,) or not np.all(np.isfinite(px)) or not math.isfinite(plane_z_w_m):
        return None
    xy = camera.pixel_to_normalized(px.reshape(1, 2))[0]
    ray_w = pose.w_R_c @ np.array([xy[0], xy[1], 1.0])
    dz = plane_z_w_m - pose.w_t_c_m[2]
    if abs(ray_w[2]) < 1e-9:
        return None
    s = dz / ray_w[2]
    if not s > 0.0 or not math.isfinite(s):
        return None
    out: FloatArray = pose.w_t_c_m + s * ray_w
    return out


def lidar_body_z_w_m(
    deck_plane_z_w_m: float, down_m: float, laser_mount_z_m: float, vz_mps: float,
    dt_s: float,
) -> float:
    """The body's ENU height from the down lidar's vertical range to the deck, metres.

    The lidar (``laser_mount_z_m`` along body z, FLU: negative below the body origin) sees the
    deck plane ``down_m`` below it: the body is at ``deck_plane_z + down - laser_mount_z``,
    carried ``dt_s`` at ``vz_mps`` (from the reading's time to the time wanted). Over the deck
    this is the camera height that back-projects a close detection, where a GPS height's
    decimetres scale every measured offset (0.45 m too high at 1 m scales them by 1.5).
    NaN for a non-finite input.

    Args:
        deck_plane_z_w_m: ENU z of the deck's surface, metres.
        down_m: Vertical distance from the lidar down to the deck, metres.
        laser_mount_z_m: The lidar's body-z offset (FLU), metres.
        vz_mps: The body's vertical velocity (ENU), m/s.
        dt_s: Time from the reading to the time wanted, seconds.
    """
    vals = (deck_plane_z_w_m, down_m, laser_mount_z_m, vz_mps, dt_s)
    if not all(math.isfinite(float(x)) for x in vals):
        return math.nan
    return float(deck_plane_z_w_m + down_m - laser_mount_z_m + vz_mps * dt_s)


def down_lidar_spot_deck_m(
    range_m: float,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    deck_relative_w_m: object,
    deck_heading_rad: float,
) -> FloatArray:
    """Where the body-fixed down lidar's beam meets the deck's plane, in the deck's frame.

    The beam is the body's -z axis (FLU): tilted with the UAV, it meets the plane ``range_m``
    along it, ``range_m * (w_R_b @ [0, 0, -1])[:2]`` from the lidar horizontally (the lidar's
    small offset from the body origin neglected).

    Args:
        range_m: The down lidar's range, metres.
        roll_rad: Body roll, radians.
        pitch_rad: Body pitch, radians (positive: nose down, the beam swings backward).
        yaw_rad: Body yaw (ENU, 0 = east), radians.
        deck_relative_w_m: (2,) or (3,) the deck centre minus the UAV, ENU metres.
        deck_heading_rad: The deck's (the vehicle's) heading, ENU radians.

    Returns:
        (2,) the spot from the deck's centre, metres: along the vehicle's heading, and to its
        left.
    """
    rel = np.asarray(deck_relative_w_m, dtype=np.float64).ravel()
    if rel.shape[0] not in (2, 3) or not np.all(np.isfinite(rel)):
        raise ValueError(f"deck_relative_w_m: expected 2 or 3 finite values, got {rel!r}")
    beam_h = heading_R_body(finite_float(roll_rad, "roll_rad"),
                            finite_float(pitch_rad, "pitch_rad")) @ np.array([0.0, 0.0, -1.0])
    beam_w = rot_z(finite_float(yaw_rad, "yaw_rad")) @ beam_h
    spot = finite_float(range_m, "range_m") * beam_w[:2] - rel[:2]
    c, s = math.cos(finite_float(deck_heading_rad, "deck_heading_rad")), math.sin(deck_heading_rad)
    return np.array([c * spot[0] + s * spot[1], -s * spot[0] + c * spot[1]])


def ellipse_leaves_frame(
    center_px: object, axes_px: object, angle_deg: float, width_px: float, height_px: float
) -> bool:
    """Whether an ellipse reaches beyond the image ``[0, width] x [0, height]`` (pixels).

    The ellipse's axis-aligned half-extents are ``sqrt(a^2 cos^2 t + b^2 sin^2 t)`` and
    ``sqrt(a^2 sin^2 t + b^2 cos^2 t)`` (``a, b`` the semi-axes, ``t`` the angle): a ring that
    leaves the frame was fitted to the arcs inside it only. Non-finite input: True (not to be
    trusted).

    Args:
        center_px: (2,) centre, pixels (the camera model's convention).
        axes_px: (2,) full axis lengths (OpenCV RotatedRect ``(width, height)``), pixels.
        angle_deg: RotatedRect angle, degrees.
        width_px: Image width, pixels.
        height_px: Image height, pixels.
    """
    c = np.asarray(center_px, dtype=np.float64).reshape(-1)[:2]
    ax = np.asarray(axes_px, dtype=np.float64).reshape(-1)[:2]
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(ax)) and math.isfinite(angle_deg)):
        return True
    a, b = 0.5 * float(ax[0]), 0.5 * float(ax[1])
    t = math.radians(angle_deg)
    ct, st = math.cos(t), math.sin(t)
    hx = math.sqrt(a * a * ct * ct + b * b * st * st)
    hy = math.sqrt(a * a * st * st + b * b * ct * ct)
    return bool(c[0] - hx < 0.0 or c[0] + hx > width_px or c[1] - hy < 0.0
                or c[1] + hy > height_px)
