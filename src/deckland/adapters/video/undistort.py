"""Undistorted deck detections for the mission.

The detector fits the deck's ellipse in the distorted image. A lens's distortion bends that
ellipse, and the mission's virtual-camera servo (:func:`deckland.control.deck_geometry.
rotate_ellipse`) takes the ellipse as fitted in an ideal pinhole image. So the adapter hands the
mission detections in the *undistorted* image of the same intrinsics: the ellipse's boundary is
sampled, each point undistorted (``cv2.undistortPoints`` via
:meth:`deckland.camera.PinholeCamera.pixel_to_normalized`), re-projected with the ideal pinhole
``K`` and re-fitted; the five IBVS features are rebuilt from the re-fitted ellipse. The mission
is then given the camera without distortion (:func:`ideal_camera`).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from deckland.camera import OPENCV_TO_CAMERA_PX, PinholeCamera
from deckland.messages import DeckDetection
from deckland.mission.controller import DeckTrackerLike
from deckland.vision.features import Ellipse, FeatureOrderer

#: Boundary points sampled per ellipse.
_SAMPLES = 72


def ideal_camera(camera: PinholeCamera) -> PinholeCamera:
    """The same intrinsics without distortion (the camera the undistorted image is in)."""
    return dataclasses.replace(camera, distortion=(0.0, 0.0, 0.0, 0.0, 0.0))


def ellipse_points_px(center_px: object, axes_px: object, angle_deg: float, n: int = _SAMPLES
                      ) -> np.ndarray:
    """(n, 2) points on a RotatedRect ellipse's boundary (OpenCV pixel convention)."""
    c = np.asarray(center_px, dtype=np.float64).reshape(2)
    a, b = 0.5 * np.asarray(axes_px, dtype=np.float64).reshape(2)
    th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ca, sa = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x, y = a * np.cos(th), b * np.sin(th)
    return np.column_stack([c[0] + ca * x - sa * y, c[1] + sa * x + ca * y])


def undistort_pixels(camera: PinholeCamera, px_opencv: object) -> np.ndarray:
    """Distorted pixels (OpenCV convention) -> the ideal pinhole image's pixels (same K)."""
    p = np.asarray(px_opencv, dtype=np.float64).reshape(-1, 2) + OPENCV_TO_CAMERA_PX
    n = camera.pixel_to_normalized(p)
    out = ideal_camera(camera).normalized_to_pixel(n)
    return np.asarray(out - OPENCV_TO_CAMERA_PX, dtype=np.float64)


def undistort_detection(
    camera: PinholeCamera, det: DeckDetection, orderer: FeatureOrderer | None = None
) -> DeckDetection | None:
    """The detection as the ideal pinhole camera would have seen it (None if not refittable)."""
    if not camera.has_distortion:
        return det
    pts = undistort_pixels(camera, ellipse_points_px(det.center_px, det.axes_px, det.angle_deg))
    if not np.all(np.isfinite(pts)):
        return None
    (cx, cy), (w, h), ang = cv2.fitEllipse(pts.astype(np.float32))
    if not (w > 0.0 and h > 0.0 and math.isfinite(cx) and math.isfinite(cy)):
        return None
    ell = Ellipse((float(cx), float(cy)), (float(w), float(h)), float(ang))
    from deckland.vision.features import ellipse_features_px

    feats = orderer.features_px(ell) if orderer is not None else ellipse_features_px(ell)
    return dataclasses.replace(
        det, center_px=np.array([cx, cy], dtype=np.float64),
        axes_px=np.array([w, h], dtype=np.float64), angle_deg=float(ang), features_px=feats,
    )


class UndistortingTracker:
    """Wraps a deck tracker: its detections come out in the undistorted image.

    Args:
        inner: The tracker that runs on the (distorted) camera images.
        camera: The real camera, with its distortion.
    """

    def __init__(self, inner: DeckTrackerLike, camera: PinholeCamera) -> None:
        self.inner = inner
        self.camera = camera
        self._orderer = FeatureOrderer()

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Detect in the distorted image; return the undistorted detection."""
        det = self.inner.update(image, t_s)
        if det is None:
            self._orderer.reset()
            return None
        return undistort_detection(self.camera, det, self._orderer)

    def reset(self) -> None:
        """Reset the wrapped tracker."""
        self.inner.reset()
        self._orderer.reset()
