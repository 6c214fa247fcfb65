"""The deck's position from its ellipse, the known circle size and the camera's attitude.

Position-based methods (Tzoumanikas et al. 2018, Bähnemann et al. 2017) need the deck's 3-D
position. With the deck plane's orientation known (horizontal; the camera's attitude comes from
odometry and the gimbal), the circle's position follows from its image exactly: every boundary
ray of the ellipse meets the plane at distance d below the camera in a circle whose radius is
proportional to d. Intersect the rays with the plane at unit distance, fit a circle there, and
scale by ``radius / fitted radius``. No assumption that the ellipse centre is the image of the
circle centre (it is not, under perspective).
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float, positive_float
from deckland.camera import PinholeCamera
from deckland.frames import check_rotation

#: Boundary samples of the ellipse used for the fit.
_SAMPLES = 48


def ellipse_boundary_px(
    center_px: object, axes_px: object, angle_deg: float, n: int = _SAMPLES
) -> FloatArray:
    """(n, 2) points on an ellipse given in OpenCV RotatedRect convention."""
    c = as_float_array(center_px, "center_px", (2,))
    ax = as_float_array(axes_px, "axes_px", (2,))
    th = math.radians(finite_float(angle_deg, "angle_deg"))
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    a, b = ax[0] / 2.0, ax[1] / 2.0
    x = a * np.cos(t)
    y = b * np.sin(t)
    return np.column_stack(
        [c[0] + x * math.cos(th) - y * math.sin(th), c[1] + x * math.sin(th) + y * math.cos(th)]
    )


def circle_center_from_ellipse(
    camera: PinholeCamera,
    w_R_c: object,
    center_px: object,
    axes_px: object,
    angle_deg: float,
    radius_m: float,
) -> FloatArray | None:
    """Centre of a horizontal circle of known radius relative to the camera, world axes.

    Args:
        camera: Intrinsics (distortion is removed from the boundary points).
        w_R_c: (3, 3) camera orientation in the world (ENU), from odometry and gimbal.
        center_px: (2,) ellipse centre, pixels.
        axes_px: (2,) full axis lengths, pixels.
        angle_deg: RotatedRect angle, degrees.
        radius_m: The circle's radius, metres.

    Returns:
        (3,) circle centre minus camera centre, ENU metres (z < 0: below), or None when the
        boundary rays do not all point down at the plane or the fit is degenerate.
    """
    R = check_rotation(w_R_c, "w_R_c")
    r = positive_float(radius_m, "radius_m")
    px = ellipse_boundary_px(center_px, axes_px, angle_deg)
    xy = camera.pixel_to_normalized(px)
    rays_w = np.column_stack([xy, np.ones(len(xy))]) @ R.T
    down = -rays_w[:, 2]
    if np.any(down <= 1e-6):
        return None
    pts = rays_w[:, :2] / down[:, None]  # on the plane one metre below the camera
    # Algebraic circle fit: x^2 + y^2 + D x + E y + F = 0.
    A = np.column_stack([pts, np.ones(len(pts))])
    rhs = -(pts**2).sum(axis=1)
    (D, E, F), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    cx, cy = -D / 2.0, -E / 2.0
    rho2 = cx * cx + cy * cy - F
    if not rho2 > 1e-12:
        return None
    depth = r / math.sqrt(rho2)
    return np.array([cx * depth, cy * depth, -depth])
