"""Moving objects seen by a hovering camera: background difference, blobs (real pixels).

The deck's pattern is too small and too foreshortened to be detected beyond ~10-14 m (the outer
circle of 1 m: its minor axis ``f h / R^2`` falls below the detector's 12 px), but a vehicle
approaching on the road (a box of several metres) stands out from the road much farther away.
While the camera hovers and looks along the road, a running-average background of the
(shrunk, smoothed) image is kept; pixels differing from it by more than a threshold are
foreground, and their connected blobs are reported with their lowest point (where an
approaching vehicle meets the road: its front, nearest to the camera). What the blobs are is
for the caller to judge (the mission projects them onto the road and tracks them over time).

The background learns only where no foreground was found (so an approaching vehicle does not
fade into it), and everywhere at a tenth of that rate (so a blob that stops, or a lighting
change, is absorbed). Frames: OpenCV pixel convention (pixel centres at integers), full
resolution in the results.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from deckland._validate import float_in_range, positive_float, positive_int
from deckland.vision.detector import as_gray_image

__all__ = ["MotionBlob", "MotionParams", "MovingObjectDetector"]


@dataclass(frozen=True)
class MotionParams:
    """Parameters of the background difference.

    Attributes:
        downscale: The image is shrunk by this integer factor before anything (area average).
        blur_px: Gaussian smoothing kernel at the shrunk scale (odd; 1 = none): suppresses the
            differences of fine texture under small camera motions.
        learn_rate: Background learning rate per frame where nothing moves, in (0, 1].
        threshold: Grey-level difference from the background that counts as foreground.
        min_area_px: Smallest blob, full-resolution pixels.
        warmup_frames: Frames learnt before any blob is reported; during them the background
            learns everywhere at ``warmup_learn_rate`` (the view's last motions fade out).
        warmup_learn_rate: Learning rate of the warm-up, in (0, 1].
        top_margin_px: Rows at the top of the image ignored (the horizon, full resolution).
    """

    downscale: int = 2
    blur_px: int = 5
    learn_rate: float = 0.1
    threshold: float = 30.0
    min_area_px: float = 60.0
    warmup_frames: int = 45
    warmup_learn_rate: float = 0.2
    top_margin_px: int = 0

    def __post_init__(self) -> None:
        positive_int(self.downscale, "downscale")
        positive_int(self.blur_px, "blur_px")
        if self.blur_px % 2 == 0:
            raise ValueError(f"blur_px: must be odd, got {self.blur_px}")
        float_in_range(self.learn_rate, "learn_rate", 0.0, 1.0)
        if self.learn_rate <= 0.0:
            raise ValueError(f"learn_rate: must be in (0, 1], got {self.learn_rate}")
        positive_float(self.threshold, "threshold")
        positive_float(self.min_area_px, "min_area_px")
        positive_int(self.warmup_frames, "warmup_frames")
        float_in_range(self.warmup_learn_rate, "warmup_learn_rate", 1e-6, 1.0)
        if isinstance(self.top_margin_px, bool) or self.top_margin_px < 0:
            raise ValueError(f"top_margin_px: must be an integer >= 0, got {self.top_margin_px}")


@dataclass(frozen=True)
class MotionBlob:
    """A connected region that differs from the background.

    Attributes:
        bottom_px: (x, y) full-resolution pixel of the blob's lowest row (the mean column of
            its foreground pixels there), OpenCV convention.
        bbox_px: (x0, y0, x1, y1) bounding box, full-resolution pixels (x1, y1 exclusive).
        area_px: Foreground area, full-resolution pixels.
        t_s: Time stamp of the frame, seconds.
    """

    bottom_px: tuple[float, float]
    bbox_px: tuple[int, int, int, int]
    area_px: float
    t_s: float


class MovingObjectDetector:
    """Running-average background difference of a hovering camera's frames.

    Args:
        params: Parameters (defaults if None).
    """

    def __init__(self, params: MotionParams | None = None) -> None:
        self.params = params if params is not None else MotionParams()
        self._bg: np.ndarray | None = None
        self._frames = 0

    def reset(self) -> None:
        """Forget the background."""
        self._bg = None
        self._frames = 0

    @property
    def ready(self) -> bool:
        """Whether the background has learnt ``warmup_frames`` frames."""
        return self._frames >= self.params.warmup_frames

    def _prepare(self, image: np.ndarray) -> np.ndarray:
        p = self.params
        gray = as_gray_image(image)
        h, w = gray.shape
        k = p.downscale
        small = gray if k == 1 else cv2.resize(
            gray, (w // k, h // k), interpolation=cv2.INTER_AREA
        )
        f: np.ndarray = small.astype(np.float32)
        if p.blur_px > 1:
            f = np.asarray(cv2.GaussianBlur(f, (p.blur_px, p.blur_px), 0), dtype=np.float32)
        return f

    def update(self, image: np.ndarray, t_s: float) -> list[MotionBlob]:
        """Learn one frame and return its moving blobs, largest first.

        Args:
            image: (H, W) uint8 grayscale (or (H, W, 3) BGR) frame.
            t_s: Its time stamp, seconds.

        Returns:
            The blobs of at least ``min_area_px`` (none during the warm-up, or when the frame's
            size changed: the background restarts).
        """
        p = self.params
        f = self._prepare(image)
        if self._bg is None or self._bg.shape != f.shape:
            self._bg = f.copy()
            self._frames = 1
            return []
        diff = cv2.absdiff(f, self._bg)
        fg = (diff > p.threshold).astype(np.uint8)
        k = p.downscale
        if p.top_margin_px > 0:
            fg[: p.top_margin_px // k] = 0
        self._frames += 1
        if not self.ready:  # warming up: learn everything
            cv2.accumulateWeighted(f, self._bg, p.warmup_learn_rate)
            return []
        # learn where still, at a tenth of the rate where something moves
        cv2.accumulateWeighted(f, self._bg, p.learn_rate, mask=1 - fg)
        cv2.accumulateWeighted(f, self._bg, 0.1 * p.learn_rate, mask=fg)
        fg = np.asarray(cv2.morphologyEx(fg, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)),
                        dtype=np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
        out: list[MotionBlob] = []
        min_area = p.min_area_px / float(k * k)
        for i in range(1, n):
            area = float(stats[i, cv2.CC_STAT_AREA])
            if area < min_area:
                continue
            x0 = int(stats[i, cv2.CC_STAT_LEFT])
            y0 = int(stats[i, cv2.CC_STAT_TOP])
            bw = int(stats[i, cv2.CC_STAT_WIDTH])
            bh = int(stats[i, cv2.CC_STAT_HEIGHT])
            y_low = y0 + bh - 1
            cols = np.flatnonzero(labels[y_low, x0: x0 + bw] == i)
            x_low = x0 + float(cols.mean()) if cols.size else x0 + 0.5 * (bw - 1)
            out.append(MotionBlob(
                bottom_px=((x_low + 0.5) * k - 0.5, (y_low + 1.0) * k - 0.5),
                bbox_px=(x0 * k, y0 * k, (x0 + bw) * k, (y0 + bh) * k),
                area_px=area * k * k,
                t_s=float(t_s),
            ))
        out.sort(key=lambda b: -b.area_px)
        return out
