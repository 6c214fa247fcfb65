"""The five IBVS point features of a deck ellipse (Keipour et al., Sensors 2022, Section 3.4).

The features are the ellipse centre, then the four corners of the rectangle that circumscribes
the ellipse, aligned with its axes, in the order top-left, top-right, bottom-right, bottom-left
of that rectangle's own frame (for an axis-aligned ellipse: image top-left first, clockwise on
screen, i.e. the order of ``../shared/oracles``).

Ordering rule (why it cannot jump at OpenCV's angle wraps or near a circle):

1. The RotatedRect ``(w, h, angle)`` is reduced to the *orientation of the rectangle's axes*,
   which has period 90 deg: ``(w, h, a)``, ``(h, w, a + 90)`` and ``(w, h, a + 180)`` are the same
   ellipse and give the same rectangle. The corner-frame angle ``phi`` is the representative of
   ``a`` modulo 90 deg in ``(-45, 45]`` deg, so 0/90/180 deg wraps and the w <-> h swap of
   OpenCV's convention change nothing.
2. ``phi`` is blended toward 0 as the ellipse becomes a circle: ``phi_used = phi * min(1, e/e0)``
   with ``e = (a - b) / (a + b)`` and ``e0 = CIRCULARITY_BLEND``. For a near-circle the angle is
   ill-defined, so the rectangle turns to the image axes instead of following noise.
3. The rectangle's half sizes along ``phi_used`` are the ellipse's support function in those
   directions, so it circumscribes the ellipse exactly for any ``phi_used`` (it is the axis-
   aligned rectangle when ``phi_used`` equals the ellipse's angle), and every corner is a
   continuous function of the ellipse parameters.

The only place the features can jump is an *eccentric* ellipse whose axes pass 45 deg to the
image axes: that is unavoidable for any memoryless rule (after a 180 deg turn an ellipse is the
same ellipse, while corners that followed it have moved by two places). :class:`FeatureOrderer`
removes that jump too by choosing, frame to frame, the representative of ``phi`` modulo 90 deg
nearest to the previous one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float
from deckland.camera import PinholeCamera

#: Eccentricity ``(a - b) / (a + b)`` below which the rectangle turns toward the image axes.
CIRCULARITY_BLEND = 0.05


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in OpenCV RotatedRect convention.

    Attributes:
        center_px: (x, y) centre, pixels.
        axes_px: (width, height) full axis lengths, pixels (width along ``angle_deg``).
        angle_deg: Rotation of the width axis from the image x axis, degrees (clockwise on
            screen, since image y points down).
    """

    center_px: tuple[float, float]
    axes_px: tuple[float, float]
    angle_deg: float

    def __post_init__(self) -> None:
        c, ax = self.center_px, self.axes_px
        if (
            type(c) is tuple
            and type(ax) is tuple
            and len(c) == 2
            and len(ax) == 2
            and all(type(v) is float for v in (*c, *ax))
            and math.isfinite(c[0] + c[1])
            and math.isfinite(ax[0] + ax[1])
            and ax[0] > 0.0
            and ax[1] > 0.0
            and type(self.angle_deg) is float
            and math.isfinite(self.angle_deg)
        ):
            return  # plain finite floats (the detector's own ellipses): nothing to convert
        as_float_array(self.center_px, "center_px", (2,))
        axes = as_float_array(self.axes_px, "axes_px", (2,))
        if np.any(axes <= 0.0):
            raise ValueError(f"axes_px: both axes must be > 0, got {self.axes_px!r}")
        finite_float(self.angle_deg, "angle_deg")

    @classmethod
    def from_rotated_rect(
        cls, rect: tuple[tuple[float, float], tuple[float, float], float]
    ) -> Ellipse:
        """From ``cv2.fitEllipse``'s ``((cx, cy), (w, h), angle)``."""
        (cx, cy), (w, h), a = rect
        return cls((float(cx), float(cy)), (float(w), float(h)), float(a))

    def as_rotated_rect(self) -> tuple[tuple[float, float], tuple[float, float], float]:
        """``((cx, cy), (w, h), angle)`` as ``cv2.ellipse`` takes it."""
        return self.center_px, self.axes_px, self.angle_deg


def _fold_quarter(angle_rad: float) -> float:
    """Representative of ``angle`` modulo pi/2 in (-pi/4, pi/4]."""
    q = math.pi / 2.0
    out = angle_rad - q * math.floor(angle_rad / q + 0.5)
    return q / 2.0 if out <= -q / 2.0 else out


def _support_half_widths(
    half_a: float, half_b: float, angle_rad: float, phi_rad: float
) -> tuple[float, float]:
    """Half extents of the ellipse along the unit directions at ``phi`` and ``phi + 90 deg``."""
    d = phi_rad - angle_rad
    c, s = math.cos(d), math.sin(d)
    along = math.sqrt((half_a * c) ** 2 + (half_b * s) ** 2)
    across = math.sqrt((half_a * s) ** 2 + (half_b * c) ** 2)
    return along, across


def corner_frame_angle(ellipse: Ellipse) -> float:
    """The memoryless corner-frame angle ``phi_used`` of the module docstring, radians."""
    w, h = ellipse.axes_px
    e = abs(w - h) / (w + h)
    phi = _fold_quarter(math.radians(ellipse.angle_deg))
    return phi * min(1.0, e / CIRCULARITY_BLEND)


def rectangle_corners_px(ellipse: Ellipse, phi_rad: float) -> FloatArray:
    """Corners (4, 2) of the rectangle circumscribing ``ellipse`` with axes along ``phi_rad``.

    Order: top-left, top-right, bottom-right, bottom-left of the rectangle's own frame
    (u along ``phi``, v along ``phi + 90 deg``; image y points down).
    """
    corners: FloatArray = np.array(_corners(ellipse, phi_rad))
    return corners


_SIGNS = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))


def _corners(ellipse: Ellipse, phi_rad: float) -> list[list[float]]:
    """:func:`rectangle_corners_px` as nested lists (the same arithmetic, in Python floats)."""
    cx, cy = (float(v) for v in ellipse.center_px)
    w, h = (float(v) for v in ellipse.axes_px)
    along, across = _support_half_widths(w / 2.0, h / 2.0, math.radians(ellipse.angle_deg), phi_rad)
    ux, uy = math.cos(phi_rad), math.sin(phi_rad)
    vx, vy = -math.sin(phi_rad), math.cos(phi_rad)
    out = []
    for s_u, s_v in _SIGNS:
        a, b = s_u * along, s_v * across
        out.append([cx + a * ux + b * vx, cy + a * uy + b * vy])
    return out


def ellipse_features_px(ellipse: Ellipse, phi_rad: float | None = None) -> FloatArray:
    """The five point features (5, 2) in pixels: the centre, then the rectangle's corners.

    Args:
        ellipse: The deck's outer ellipse.
        phi_rad: Corner-frame angle; default the memoryless rule :func:`corner_frame_angle`.
    """
    phi = corner_frame_angle(ellipse) if phi_rad is None else finite_float(phi_rad, "phi_rad")
    cx, cy = (float(v) for v in ellipse.center_px)
    out: FloatArray = np.array([[cx, cy], *_corners(ellipse, phi)])
    return out


def ellipse_features_normalized(
    ellipse: Ellipse, camera: PinholeCamera, phi_rad: float | None = None
) -> FloatArray:
    """The five point features (5, 2) in normalized image coordinates of ``camera``.

    The features are computed in pixels (where the ellipse was fitted), then undistorted.
    """
    return camera.pixel_to_normalized(ellipse_features_px(ellipse, phi_rad))


class FeatureOrderer:
    """Keeps the corner order continuous across frames, including the 45 deg fold.

    Each call picks, among ``phi + k * 90 deg``, the corner-frame angle nearest to the previous
    frame's; the first call (or after :meth:`reset`) uses the memoryless rule.
    """

    def __init__(self) -> None:
        self._phi_rad: float | None = None

    def reset(self) -> None:
        """Forget the previous frame (e.g. after the deck was lost)."""
        self._phi_rad = None

    def features_px(self, ellipse: Ellipse) -> FloatArray:
        """The five features (5, 2) in pixels with an order continuous in time."""
        phi = corner_frame_angle(ellipse)
        if self._phi_rad is not None:
            q = math.pi / 2.0
            phi = phi + q * round((self._phi_rad - phi) / q)
        self._phi_rad = phi
        return ellipse_features_px(ellipse, phi)
