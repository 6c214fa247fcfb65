"""Pinhole camera model: intrinsics, projection, pixel <-> normalized coordinates.

Points are in the optical camera frame ``C`` (x right, y down, z forward), metres. Pixel
coordinates have their origin at the centre of the top-left pixel's top-left corner
(OpenCV's convention: pixel (0, 0) covers [0, 1) x [0, 1), so the image centre of a W x H
image is (W/2, H/2) when ``cx = W/2``). Optional radial-tangential (Brown-Conrady, OpenCV's
``k1, k2, p1, p2, k3``) distortion is applied with OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from deckland._validate import FloatArray, as_float_array, float_in_range, positive_float

#: Add to OpenCV pixel coordinates (pixel centres at integers: ``cv2.fitEllipse``,
#: ``cv2.ellipse``, the dataset labels, :class:`deckland.messages.DeckDetection`) to get this
#: module's pixel coordinates (pixel (0, 0) covers [0, 1) x [0, 1), its centre is at 0.5).
OPENCV_TO_CAMERA_PX = 0.5

#: Diagonal field of view of the DJI Zenmuse X3 the paper flew (94 deg, 20 mm equivalent).
ZENMUSE_X3_DIAGONAL_FOV_DEG = 94.0


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics with optional radial-tangential distortion.

    Attributes:
        width_px: Image width, pixels.
        height_px: Image height, pixels.
        fx_px: Focal length along x, pixels.
        fy_px: Focal length along y, pixels.
        cx_px: Principal point x, pixels.
        cy_px: Principal point y, pixels.
        distortion: OpenCV ``(k1, k2, p1, p2, k3)``; all zero for an ideal pinhole.
    """

    width_px: int = 640
    height_px: int = 360
    fx_px: float = 342.38
    fy_px: float = 342.38
    cx_px: float = 320.0
    cy_px: float = 180.0
    distortion: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: must be a positive integer, got {value!r}")
        positive_float(self.fx_px, "fx_px")
        positive_float(self.fy_px, "fy_px")
        float_in_range(self.cx_px, "cx_px", 0.0, float(self.width_px))
        float_in_range(self.cy_px, "cy_px", 0.0, float(self.height_px))
        as_float_array(self.distortion, "distortion", (5,))

    @classmethod
    def from_diagonal_fov(
        cls,
        width_px: int = 640,
        height_px: int = 360,
        diagonal_fov_deg: float = ZENMUSE_X3_DIAGONAL_FOV_DEG,
    ) -> PinholeCamera:
        """Square-pixel camera centred on the image with the given diagonal field of view.

        Raises:
            ValueError: If the field of view is not in (0, 180) degrees.
        """
        fov = float_in_range(diagonal_fov_deg, "diagonal_fov_deg", 1e-3, 179.0)
        half_diag = 0.5 * math.hypot(width_px, height_px)
        f = half_diag / math.tan(math.radians(fov) / 2.0)
        return cls(width_px, height_px, f, f, width_px / 2.0, height_px / 2.0)

    @property
    def K(self) -> FloatArray:
        """(3, 3) intrinsic matrix."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def has_distortion(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return any(c != 0.0 for c in self.distortion)

    @property
    def horizontal_fov_rad(self) -> float:
        """Full horizontal field of view, radians (ideal pinhole)."""
        return 2.0 * math.atan(self.width_px / (2.0 * self.fx_px))

    @property
    def vertical_fov_rad(self) -> float:
        """Full vertical field of view, radians (ideal pinhole)."""
        return 2.0 * math.atan(self.height_px / (2.0 * self.fy_px))

    def project(self, points_c_m: object) -> tuple[FloatArray, np.ndarray]:
        """Project 3-D points in the camera frame to pixels.

        Args:
            points_c_m: (N, 3) points in the optical frame, metres.

        Returns:
            ``(pixels, in_front)``: (N, 2) pixel coordinates and an (N,) bool mask of points
            with z > 0. Pixels of points with z <= 0 are NaN.
        """
        p = as_float_array(points_c_m, "points_c_m", (None, 3))
        in_front = p[:, 2] > 1e-9
        xy = np.full((p.shape[0], 2), np.nan)
        xy[in_front] = p[in_front, :2] / p[in_front, 2:3]
        px = np.full_like(xy, np.nan)
        if np.any(in_front):
            px[in_front] = self.normalized_to_pixel(xy[in_front])
        return px, in_front

    def normalized_to_pixel(self, xy: object) -> FloatArray:
        """Normalized image coordinates (N, 2) -> pixels (N, 2), applying distortion."""
        n = as_float_array(xy, "xy", (None, 2))
        if self.has_distortion and n.shape[0] > 0:
            pts = np.column_stack([n, np.ones(n.shape[0])])
            out, _ = cv2.projectPoints(
                pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K,
                np.asarray(self.distortion, dtype=np.float64),
            )
            return np.asarray(out, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(
            [self.fx_px * n[:, 0] + self.cx_px, self.fy_px * n[:, 1] + self.cy_px]
        )

    def pixel_to_normalized(self, px: object) -> FloatArray:
        """Pixels (N, 2) -> normalized image coordinates (N, 2), removing distortion."""
        p = as_float_array(px, "px", (None, 2))
        if self.has_distortion and p.shape[0] > 0:
            out = cv2.undistortPoints(
                p.reshape(-1, 1, 2), self.K, np.asarray(self.distortion, dtype=np.float64),
                None, None, None, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
            )
            return np.asarray(out, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(
            [(p[:, 0] - self.cx_px) / self.fx_px, (p[:, 1] - self.cy_px) / self.fy_px]
        )
