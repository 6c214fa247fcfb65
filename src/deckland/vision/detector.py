"""Deck detector: the MBZIRC landing pattern's outer black circle as an image ellipse.

Method (after Keipour et al., "Real-Time Ellipse Detection for Robotics Applications", RA-L
2021: contour-based ellipse fitting with fit-quality rejection, then a pattern check):

1. **Candidates** on an image shrunk by :attr:`DetectorParams.downscale` (taking the minimum of
   each block, so that a ring 1-2 px wide survives): a local-mean threshold marks dark pixels
   and ``cv2.findContours`` (``RETR_CCOMP``) gives the dark blobs. Stage 1 fits the convex blobs
   inside the image (a fully visible ring, with or without the cross attached) with
   ``cv2.fitEllipse``, checks the blob area against the ellipse's, re-fits on the inliers of a
   residual test and keeps tight fits. Stage 2, only if stage 1 found no deck: blobs cut by the
   image border are split at the border and each visible arc fitted (an ellipse cut by the
   border is fitted on its visible arc only; the inliers must span :attr:`~DetectorParams.
   min_arc_deg`, which rejects short arcs fitting huge ellipses); C-shaped blobs (a ring broken
   by glare) are fitted on their points near the convex hull; and the white holes of each blob
   (the disk inside the ring, or its sectors) give the ring's inner edge when an occluder has
   joined the ring to its surroundings. Threshold offsets are tried from high (little texture)
   to low (grey rings in glare). Decks too small for the shrunk image (minor axis below ~20 px)
   are searched at full resolution in windows around small closed blobs.
2. **Edge refinement** at full resolution: along rays of the candidate's normalised frame the
   dark-to-bright outer edge of the ring is located with sub-pixel precision (maximum of the
   outward intensity derivative) and the ellipse re-fitted robustly on those edge points.
3. **Pattern check** on a polar resampling of the full-resolution image in the ellipse's
   normalised frame (the affine map taking the unit circle to the ellipse, which sends the deck's
   perpendicular cross arms to perpendicular directions): bright white square just outside, dark
   ring just inside, bright disk inside the ring, dark centre (the cross's crossing) and a
   four-fold angular pattern (the cross arms). Thresholds are ratios of the local white/black
   contrast, chosen wide so that thinner rings and arms (another version of the pattern) and
   glare pass; no threshold depends on a particular sequence. A shadow on the deck (the
   UAV's own when the sun is high behind it) multiplies the pattern's reflectance: the black
   ring and cross stay near black while the white turns grey, so when the plain checks fail
   the ring is also accepted where it is near black with a grey or white outside, and the disk
   where it is grey or white (:attr:`DetectorParams.shadow_level`). A glare spot does the
   opposite (light added, saturating): when the plain checks fail on a large, high-contrast
   candidate, the ring, the crossing and the arms are also tested against the local levels
   around them (``DetectorParams.glare_*``; :mod:`deckland.vision.pattern`).

The ellipse returned is the ring's *outer* edge in OpenCV RotatedRect convention
(``cv2.fitEllipse`` / ``cv2.ellipse``: pixel centres at integer coordinates, full axis lengths,
angle of the width axis in degrees).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from deckland._validate import float_in_range, non_negative_float, positive_float, positive_int
from deckland.messages import DeckDetection
from deckland.vision._ellipse_math import ellipse_frame as _frame
from deckland.vision._ellipse_math import median_1d as _median
from deckland.vision.features import Ellipse, ellipse_features_px
from deckland.vision.pattern import pattern_score

_LOG = logging.getLogger(__name__)

GrayImage = NDArray[np.uint8]
RotatedRect = tuple[tuple[float, float], tuple[float, float], float]


@dataclass(frozen=True)
class DetectorParams:
    """The detector's one parameter set (used unchanged on every sequence).

    Attributes:
        downscale: Candidate search runs on the image shrunk by this integer factor (1 = full
            resolution); refinement and the pattern check always use full resolution.
        threshold_block_px: Side of the local-mean window of the dark-pixel threshold, pixels
            at the search scale (odd).
        threshold_offsets: A pixel is dark when it is this many grey levels below its local mean;
            the offsets are tried in turn until a candidate passes the pattern check (a high
            offset keeps grass and asphalt texture out, a low one finds grey rings in glare).
        min_contour_points: Contours with fewer boundary pixels (search scale) are ignored.
        min_axis_px: Smallest accepted minor axis (full axis length), full-resolution pixels.
        max_axis_px: Largest accepted major axis, as a multiple of the image diagonal.
        min_axis_ratio: Smallest accepted minor/major axis ratio (a deck seen at ~78 deg tilt).
        fit_tolerance: Inlier distance of a contour point to the fitted ellipse, as a fraction
            of the semi-minor axis (at least one search-scale pixel).
        min_inlier_fraction: Share of a candidate's points that must be inliers.
        min_solidity: Smallest area / convex-hull area of a blob not touching the border (the
            blob of ring and cross is convex; a foot on the ring lowers it a little).
        min_broken_solidity: Blobs between this and ``min_solidity`` are fitted on their
            points near the convex hull (a ring broken by glare or by an occluder).
        min_arc_deg: The inliers must cover at least this much of the ellipse's normalised
            angle (rejects short arcs, which fit huge ellipses, and accepts border-cut decks).
        min_contrast: Smallest white-square minus black-ring grey-level difference.
        min_visible_fraction: Share of the ellipse's rays that must fall inside the image.
        min_ring_rays: Share of visible rays on which the ring must be darker than the square
            outside by half the contrast (tolerates a foot or a glare spot on the ring).
        occluded_min_ring_rays: The same share when the cross is clearly seen (four-fold
            harmonic >= ``occluded_min_cross`` and a dark centre): a leg across the ring.
        occluded_min_cross: See ``occluded_min_ring_rays``.
        max_white_mismatch: Largest |disk white - square white| as a fraction of the contrast.
        min_disk_fraction: Smallest white share of the disk inside the ring (the rest is the
            cross; a thinner cross only raises it).
        shadow_level: A shadow on the pattern multiplies its reflectance: the black ring and
            cross stay near black while the white becomes grey. Samples brighter than the
            black level by this share of the contrast count as (possibly shadowed) white, and
            a ring ray counts as seen under a shadow when its ring is within this share of the
            black level and the outside is brighter than the ring by as much.
        shadow_min_white_fraction: With the cross plainly seen (or not measurable because
            the deck is cut by the image border), the disk may be mostly under a shadow: at
            least this share of it must still be fully white, and ``min_disk_fraction`` of it
            white or shadowed white (the rest is the cross).
        glare_min_plain_ring_rays: A glare spot (the sun's reflection on the deck) adds light
            and saturates: the ring under it is lifted toward the white and fails the plain ray
            test. When at least this share of the rays (but fewer than ``min_ring_rays``)
            pass it, the rays are also tested against their own levels
            (:func:`deckland.vision.pattern._glare_ring_rays`), and ``min_ring_rays`` of them must
            pass one test or the other.
        glare_min_contrast: ... on a candidate of at least this global contrast (grey
            levels: a glare spot lies on a deck in the sun, whose white and black are far
            apart; the test is not for faint rings) whose semi-minor axis is at least
            ``glare_min_px`` pixels.
        glare_white_drop: On a glare ray the band outside the ring must be within this share
            of the contrast of the global white (not a shadow).
        glare_min_dip: ... and the ring this share of the contrast darker than both its sides.
        glare_lift: A run of rays where the glare saturates the ring too is not held against
            it when the rays on both sides of the run show the ring lifted by at least this
            share of the contrast (a glare spot's fall-off) ...
        glare_max_washed: ... and the runs cover at most this share of the visible rays.
        glare_crossing_arms: A crossing lifted by glare passes the cross's verification when
            its dip below the white near the centre is at least this share of the arms' dip
            next to it (:func:`deckland.vision.pattern._glare_crossing_ok`).
        min_confidence: Detections scoring below this are dropped.
        accept_confidence: A candidate scoring this much ends the search (candidates are
            checked largest first).
        max_candidates: At most this many fitted candidates (largest first) are checked.
        full_resolution_fallback: When the shrunk image gives no deck, search again at full
            resolution in windows around its small closed dark blobs, for small decks (a
            steep view's minor axis below ~20 px, where the shrunk image merges the ring with
            the square's dark edge).
        full_resolution_max_axis_px: Largest minor axis (pixels) accepted in that search.
        max_seeds: At most this many windows are searched.
        small_block_px: Threshold window there (small, so that the dark surroundings of a small
            deck do not pull the local mean below its ring), full-resolution pixels.
        closed_needs_hole: Stage 1 fits only closed blobs with a hole (the ring's inside).
        verify_min_visible: Share of rays whose band outside the ring must be in the image for
            the white square (and the ring's width) to be checked (see
            :mod:`deckland.vision.pattern`).
        verify_ring_min_px: Smallest semi-minor axis, pixels, at which the ring's width is
            checked (the thinner pattern's ring is then 10 % of it).
        verify_ring_width: (min, max) dark run inside the outer edge, fraction of the radius.
        verify_min_square_rays: Share of visible rays on which the band just outside the ring
            must be white.
        verify_square_white: The band's median must be this share of the way from the ring's
            black to the disk's white (the shadow path uses ``shadow_level``).
        verify_cross_min_px: Smallest semi-minor axis, pixels, at which the cross is required.
        verify_min_cross: Smallest four-fold harmonic of the disk (``PatternScore.cross``)
            when the cross is required.
        verify_min_crossing_dark: Smallest darkness of the crossing near the centre
            (``PatternScore.crossing_dark``) when the cross is required.
        unverified_max_confidence: Confidence cap of candidates that pass unverified (too small
            or cut by the border for the cross or the square to be seen).
    """

    downscale: int = 2
    threshold_block_px: int = 15
    threshold_offsets: tuple[float, ...] = (20.0, 10.0)
    min_contour_points: int = 16
    min_axis_px: float = 12.0
    max_axis_px: float = 2.0
    min_axis_ratio: float = 0.18
    fit_tolerance: float = 0.06
    min_inlier_fraction: float = 0.6
    min_solidity: float = 0.7
    min_broken_solidity: float = 0.25
    min_arc_deg: float = 120.0
    min_contrast: float = 25.0
    min_visible_fraction: float = 0.25
    min_ring_rays: float = 0.9
    occluded_min_ring_rays: float = 0.7
    occluded_min_cross: float = 0.15
    max_white_mismatch: float = 0.3
    min_disk_fraction: float = 0.45
    shadow_level: float = 0.25
    shadow_min_white_fraction: float = 0.15
    glare_min_plain_ring_rays: float = 0.6
    glare_min_contrast: float = 100.0
    glare_min_px: float = 30.0
    glare_white_drop: float = 0.25
    glare_min_dip: float = 0.12
    glare_lift: float = 0.25
    glare_max_washed: float = 0.15
    glare_crossing_arms: float = 0.75
    min_confidence: float = 0.2
    accept_confidence: float = 0.9
    max_candidates: int = 4
    full_resolution_fallback: bool = True
    full_resolution_max_axis_px: float = 40.0
    max_seeds: int = 4
    small_block_px: int = 11
    closed_needs_hole: bool = True
    verify_min_visible: float = 0.5
    verify_ring_min_px: float = 30.0
    verify_ring_width: tuple[float, float] = (0.08, 0.28)
    verify_min_square_rays: float = 0.75
    verify_square_white: float = 0.8
    verify_cross_min_px: float = 5.0
    verify_min_cross: float = 0.12
    verify_min_crossing_dark: float = 0.75
    unverified_max_confidence: float = 0.7

    def __post_init__(self) -> None:
        positive_int(self.downscale, "downscale")
        positive_int(self.threshold_block_px, "threshold_block_px")
        if self.threshold_block_px % 2 == 0 or self.threshold_block_px < 3:
            raise ValueError(
                f"threshold_block_px: must be odd and >= 3, got {self.threshold_block_px}"
            )
        if not self.threshold_offsets:
            raise ValueError("threshold_offsets: must not be empty")
        for off in self.threshold_offsets:
            positive_float(off, "threshold_offsets")
        positive_int(self.min_contour_points, "min_contour_points")
        positive_float(self.min_axis_px, "min_axis_px")
        positive_float(self.max_axis_px, "max_axis_px")
        float_in_range(self.min_axis_ratio, "min_axis_ratio", 0.0, 1.0)
        positive_float(self.fit_tolerance, "fit_tolerance")
        float_in_range(self.min_inlier_fraction, "min_inlier_fraction", 0.0, 1.0)
        float_in_range(self.min_solidity, "min_solidity", 0.0, 1.0)
        float_in_range(self.min_broken_solidity, "min_broken_solidity", 0.0, 1.0)
        float_in_range(self.min_arc_deg, "min_arc_deg", 0.0, 360.0)
        positive_float(self.min_contrast, "min_contrast")
        float_in_range(self.min_visible_fraction, "min_visible_fraction", 0.0, 1.0)
        float_in_range(self.min_ring_rays, "min_ring_rays", 0.0, 1.0)
        float_in_range(self.occluded_min_ring_rays, "occluded_min_ring_rays", 0.0, 1.0)
        positive_float(self.occluded_min_cross, "occluded_min_cross")
        positive_float(self.max_white_mismatch, "max_white_mismatch")
        float_in_range(self.min_disk_fraction, "min_disk_fraction", 0.0, 1.0)
        float_in_range(self.shadow_level, "shadow_level", 0.0, 0.5)
        float_in_range(self.shadow_min_white_fraction, "shadow_min_white_fraction", 0.0, 1.0)
        float_in_range(self.glare_min_plain_ring_rays, "glare_min_plain_ring_rays", 0.0, 1.0)
        positive_float(self.glare_min_contrast, "glare_min_contrast")
        positive_float(self.glare_min_px, "glare_min_px")
        float_in_range(self.glare_white_drop, "glare_white_drop", 0.0, 1.0)
        float_in_range(self.glare_min_dip, "glare_min_dip", 0.0, 1.0)
        float_in_range(self.glare_lift, "glare_lift", 0.0, 1.0)
        float_in_range(self.glare_max_washed, "glare_max_washed", 0.0, 1.0)
        float_in_range(self.glare_crossing_arms, "glare_crossing_arms", 0.0, 2.0)
        float_in_range(self.min_confidence, "min_confidence", 0.0, 1.0)
        float_in_range(self.accept_confidence, "accept_confidence", 0.0, 1.0)
        positive_int(self.max_candidates, "max_candidates")
        positive_float(self.full_resolution_max_axis_px, "full_resolution_max_axis_px")
        positive_int(self.max_seeds, "max_seeds")
        positive_int(self.small_block_px, "small_block_px")
        float_in_range(self.verify_min_visible, "verify_min_visible", 0.0, 1.0)
        positive_float(self.verify_ring_min_px, "verify_ring_min_px")
        lo, hi = self.verify_ring_width
        float_in_range(lo, "verify_ring_width", 0.0, 1.0)
        float_in_range(hi, "verify_ring_width", 0.0, 1.0)
        if lo >= hi:
            raise ValueError(f"verify_ring_width: min must be < max, got {self.verify_ring_width}")
        float_in_range(self.verify_min_square_rays, "verify_min_square_rays", 0.0, 1.0)
        float_in_range(self.verify_square_white, "verify_square_white", 0.0, 1.0)
        positive_float(self.verify_cross_min_px, "verify_cross_min_px")
        non_negative_float(self.verify_min_cross, "verify_min_cross")
        float_in_range(self.verify_min_crossing_dark, "verify_min_crossing_dark", -1.0, 2.0)
        float_in_range(self.unverified_max_confidence, "unverified_max_confidence", 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# input


#: Largest accepted frame, (short side, long side) pixels: 4K UHD (3840x2160), either orientation.
MAX_IMAGE_SIDES_PX = (2160, 3840)


def as_gray_image(image: object, name: str = "image") -> GrayImage:
    """Validate an image and return it as a contiguous grayscale uint8 (H, W) array.

    Accepted: (H, W) uint8 grayscale, (H, W, 1) uint8, and (H, W, 3) uint8 BGR (converted with
    ``cv2.COLOR_BGR2GRAY``, which is lossless for the gray content of 3-channel JPEGs). Any
    memory layout is accepted (a non-contiguous view is copied). Other dtypes are refused
    rather than converted with a guessed scale: scale a 16-bit frame to 8 bits first, e.g.
    ``(img >> 8).astype(np.uint8)`` for full-range data. Frames larger than 4K UHD
    (:data:`MAX_IMAGE_SIDES_PX`) are refused, so that a wrong frame cannot stall the loop.

    Args:
        image: The frame.
        name: Argument name for error messages.

    Raises:
        TypeError: If ``image`` is not a numpy array of dtype uint8 (the message names its
            dtype and shape).
        ValueError: If its shape is not (H, W), (H, W, 1) or (H, W, 3), it is empty, or it is
            larger than 4K (the message names the shape).
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name}: expected a numpy uint8 array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        hint = " (scale it to 8 bits first, e.g. (img >> 8).astype(np.uint8))"
        raise TypeError(
            f"{name}: expected dtype uint8, got {image.dtype} of shape {image.shape}"
            + (hint if image.dtype == np.uint16 else "")
        )
    if image.ndim == 3 and image.shape[2] in (1, 3):
        pass
    elif image.ndim != 2:
        raise ValueError(
            f"{name}: expected shape (H, W), (H, W, 1) or (H, W, 3) uint8, got {image.shape}"
        )
    hgt, wid = int(image.shape[0]), int(image.shape[1])
    if hgt == 0 or wid == 0:
        raise ValueError(f"{name}: empty image of shape {image.shape}")
    short, long = sorted((hgt, wid))
    if short > MAX_IMAGE_SIDES_PX[0] or long > MAX_IMAGE_SIDES_PX[1]:
        raise ValueError(
            f"{name}: frame of shape {image.shape} is larger than 4K "
            f"({MAX_IMAGE_SIDES_PX[1]}x{MAX_IMAGE_SIDES_PX[0]})"
        )
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        bgr = np.ascontiguousarray(image)
        gray: GrayImage = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        return gray
    return np.ascontiguousarray(image)


def to_gray_u8(image: object, name: str = "image") -> GrayImage:
    """A frame of any common format as 8-bit grayscale: for files and folders of images.

    8-bit frames go through :func:`as_gray_image` unchanged. A 16-bit frame (grayscale, or 3 or
    4 channels) is scaled to 8 bits by its sensor's bit depth, taken as the smallest of 8, 10,
    12, 14 and 16 bits that holds its largest value (a 12-bit sensor's frame in a 16-bit file
    is divided by 16, a full-range one by 256); a 4-channel frame drops its alpha channel. The
    detector and the tracker themselves refuse 16-bit frames (the scale is a guess).

    Raises:
        TypeError: If ``image`` is not a uint8 or uint16 numpy array (naming dtype and shape).
        ValueError: As :func:`as_gray_image`.
    """
    if isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    if isinstance(image, np.ndarray) and image.dtype == np.uint16 and image.size:
        top = int(image.max())
        bits = next((k for k in (8, 10, 12, 14) if top < (1 << k)), 16)
        scaled = (image.astype(np.float32) * (255.0 / ((1 << bits) - 1))).round()
        image = scaled.astype(np.uint8)
    return as_gray_image(image, name)


# --------------------------------------------------------------------------------------------
# ellipse geometry (pure functions)


def normalized_coords(rect: RotatedRect, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points (N, 2) in the ellipse's normalised frame (the ellipse is the unit circle there)."""
    cx, cy, a, b, c, s = _frame(rect)
    dx = pts[:, 0] - cx
    dy = pts[:, 1] - cy
    out: NDArray[np.float64] = np.stack(((dx * c + dy * s) / a, (-dx * s + dy * c) / b), axis=1)
    return out


def ellipse_distance_px(rect: RotatedRect, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Approximate distance (N,) of points to the ellipse: radial distance in pixels.

    Measured along the ray from the centre, which equals the normal distance on a circle and
    over-estimates it slightly elsewhere.
    """
    return _distance_xy(rect, pts[:, 0], pts[:, 1])


def _distance_xy(
    rect: RotatedRect, x: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`ellipse_distance_px` of the points ``(x, y)`` (N,) each."""
    cx, cy, a, b, c, s = _frame(rect)
    dx = x - cx
    dy = y - cy
    u = (dx * c + dy * s) / a
    v = (-dx * s + dy * c) / b
    rr = np.hypot(u, v)
    rr_safe = np.maximum(rr, 1e-9)
    local = np.hypot(a * u / rr_safe, b * v / rr_safe)
    out: NDArray[np.float64] = np.abs(rr - 1.0) * local
    return out


def _fit(pts: NDArray[np.float64]) -> RotatedRect | None:
    return _fit32(pts.astype(np.float32)) if pts.shape[0] >= 6 else None


def _fit32(pts: NDArray[np.float32]) -> RotatedRect | None:
    if pts.shape[0] < 6:
        return None
    try:
        (cx, cy), (w, h), a = cv2.fitEllipse(pts)
    except cv2.error:
        return None
    isfinite = math.isfinite
    if not (isfinite(cx) and isfinite(cy) and isfinite(w) and isfinite(h) and isfinite(a)):
        return None
    if w <= 0.0 or h <= 0.0:
        return None
    return (float(cx), float(cy)), (float(w), float(h)), float(a)


def arc_coverage_deg(rect: RotatedRect, pts: NDArray[np.float64], bins: int = 36) -> float:
    """Share of the ellipse's normalised angle covered by ``pts``, degrees (bins of 10 deg)."""
    cx, cy, a, b, c, s = _frame(rect)
    dx = pts[:, 0] - cx
    dy = pts[:, 1] - cy
    # normalized_coords(rect, pts), without stacking its two columns.
    ang = np.arctan2((-dx * s + dy * c) / b, (dx * c + dy * s) / a)
    idx = ((ang + math.pi) * (bins / (2.0 * math.pi))).astype(np.int64) % bins
    return float(np.count_nonzero(np.bincount(idx, minlength=bins))) * 360.0 / bins


def robust_fit(
    pts: NDArray[np.float64],
    tolerance: float,
    min_tol_px: float,
    iterations: int = 3,
    first: RotatedRect | None = None,
    min_first_inliers: float = 0.0,
) -> tuple[RotatedRect, NDArray[np.bool_]] | None:
    """Fit an ellipse, then re-fit on the inliers (distance < tolerance * semi-minor axis).

    Args:
        pts: (N, 2) points, pixels.
        tolerance: Inlier distance as a fraction of the semi-minor axis.
        min_tol_px: Smallest inlier distance, pixels.
        iterations: Largest number of re-fits.
        first: An initial fit of ``pts`` if already computed.
        min_first_inliers: Give up (None) when the first fit has fewer inliers than this share.

    Returns:
        The final ellipse and the inlier mask over ``pts``, or None if a fit failed.
    """
    pts32 = pts.astype(np.float32)
    rect = _fit32(pts32) if first is None else first
    if rect is None:
        return None
    n_pts = pts.shape[0]
    x, y = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    inl: NDArray[np.bool_] | None = None  # None: all points (the first fit's)
    for it in range(iterations + 1):
        tol = max(min_tol_px, tolerance * min(rect[1]) / 2.0)
        new_inl = _distance_xy(rect, x, y) < tol
        n_in = int(np.count_nonzero(new_inl))
        if it == 0 and n_in < min_first_inliers * n_pts:
            return None
        if n_in == n_pts or n_in < 6 or it == iterations:
            return rect, new_inl
        if inl is not None and bool((new_inl == inl).all()):
            return rect, new_inl
        refit = _fit32(pts32[new_inl])
        if refit is None:
            return rect, new_inl
        rect, inl = refit, new_inl
    return rect, np.ones(n_pts, dtype=bool) if inl is None else inl


def scale_rect(rect: RotatedRect, factor: float) -> RotatedRect:
    """Map a RotatedRect found on an image shrunk by ``factor`` back to full resolution.

    Pixel centres of the shrunk image (``cv2.resize`` with ``INTER_AREA``) sit at
    ``factor * (i + 0.5) - 0.5`` in full-resolution pixel coordinates.
    """
    (cx, cy), (w, h), a = rect
    off = 0.5 * (factor - 1.0)
    return (cx * factor + off, cy * factor + off), (w * factor, h * factor), a


# --------------------------------------------------------------------------------------------
# candidates


def shrink_dark_preserving(gray: GrayImage, factor: int) -> GrayImage:
    """Shrink by an integer factor taking the minimum of each ``factor x factor`` block.

    Thin dark lines (the ring of a small, tilted deck is ~2 px thick at its minor-axis ends)
    survive, where area averaging would blend them into the white around them. Output pixel
    ``i`` covers full-resolution pixels ``factor * i ... factor * i + factor - 1``.
    """
    if factor == 1:
        return gray
    hgt, wid = gray.shape
    hh, ww = hgt // factor, wid // factor
    if hh == 0 or ww == 0:
        return np.zeros((hh, ww), np.uint8)
    # The minimum over the block's rows (row-strided views), then over its columns: the same
    # values as an erosion sampled at the blocks' corners, without eroding the whole frame.
    rows: GrayImage = gray[0 : hh * factor : factor, : ww * factor]
    for i in range(1, factor):
        rows = np.asarray(cv2.min(rows, gray[i : hh * factor : factor, : ww * factor]))
    out: GrayImage = rows[:, 0::factor]
    for j in range(1, factor):
        out = np.minimum(out, rows[:, j::factor])
    return np.ascontiguousarray(out)


def drop_small_blobs(mask: GrayImage, min_side_px: int) -> GrayImage:
    """``mask`` without the 8-connected blobs whose bounding box is under ``min_side_px``.

    Such blobs (texture specks: a noisy frame has ~1500 of them) give no candidate: their outer
    contour and the holes inside it are all smaller than the smallest accepted ellipse (the
    bounding-box test of :class:`ContourCandidates`), and removing one leaves every other
    blob's contours unchanged. Dropping them first makes ``cv2.findContours`` cheaper.

    Args:
        mask: (H, W) uint8 binary mask (0 or 255).
        min_side_px: Blobs whose bounding box has both sides below this are removed.

    Returns:
        The filtered mask (a new array), or ``mask`` itself when nothing was removed.
    """
    hgt, wid = mask.shape
    # At most one 8-connected blob per 2x2 block: 16-bit labels suffice below that count.
    ltype = cv2.CV_16U if ((hgt + 1) // 2) * ((wid + 1) // 2) < 65535 else cv2.CV_32S
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
    keep = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) >= min_side_px
    keep[0] = False  # background
    if keep[1:].all():
        return mask
    lut = np.where(keep, 255, 0).astype(np.uint8)
    # Every label indexes ``lut`` (mode "clip" only skips the bounds check's cost).
    if ltype == cv2.CV_16U:
        out: GrayImage = np.take(lut, np.asarray(labels, dtype=np.uint16), mode="clip")
    else:
        out = np.take(lut, np.asarray(labels, dtype=np.int32), mode="clip")
    return out


def _border_runs(
    contour: NDArray[np.int32], width: int, height: int, min_points: int
) -> list[NDArray[np.int32]]:
    """The runs (K, 2) of consecutive points of a contour off the image border.

    Runs shorter than ``min_points`` are dropped; a contour that does not touch the border is
    one run (all its points). The contour is cyclic: a run may wrap past its first point.
    """
    pts = contour.reshape(-1, 2)
    on_border = (
        (pts[:, 0] <= 0) | (pts[:, 1] <= 0) | (pts[:, 0] >= width - 1) | (pts[:, 1] >= height - 1)
    )
    if not on_border.any():
        return [pts]
    if pts.shape[0] - np.count_nonzero(on_border) < min_points:
        return []
    # Runs of consecutive non-border points (the contour is cyclic).
    start = int(np.argmax(on_border))
    keep = np.concatenate((~on_border[start:], ~on_border[:start]))  # np.roll by -start
    rolled = np.concatenate((pts[start:], pts[:start]))
    edges = np.flatnonzero(np.diff(np.concatenate(([0], keep.astype(np.int8), [0]))))
    spans = zip(edges[::2], edges[1::2], strict=True)
    return [rolled[s:e] for s, e in spans if e - s >= min_points]


def _bulges(run: NDArray[np.int32], min_solidity: float) -> bool:
    """Whether the polygon of ``run`` closed by its chord fills ``min_solidity`` of its hull."""
    hull_area = cv2.contourArea(cv2.convexHull(run))
    return hull_area > 0.0 and cv2.contourArea(run) >= min_solidity * hull_area


def _contour_point_sets(
    contour: NDArray[np.int32], width: int, height: int, min_points: int, min_solidity: float
) -> list[NDArray[np.float64]]:
    """Point sets to fit from one contour.

    A contour that does not touch the image border gives all its points. One that does is cut
    into the runs between its border stretches (a ring cut by the border gives its outer and
    inner arcs as separate runs); a run is kept when it has ``min_points`` points and bulges
    like an elliptic arc: the polygon of the run closed by its chord fills at least
    ``min_solidity`` of its convex hull.
    """
    runs = _border_runs(contour, width, height, min_points)
    if len(runs) == 1 and runs[0].shape[0] == contour.reshape(-1, 2).shape[0]:
        return [runs[0].astype(np.float64)]
    return [run.astype(np.float64) for run in runs if _bulges(run, min_solidity)]


def _near_hull(pts: NDArray[np.float64], tol_px: float) -> NDArray[np.float64]:
    """The points (N, 2) within ``tol_px`` of the boundary of their convex hull."""
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    a = hull
    b = np.roll(hull, -1, axis=0)
    ab = b - a  # (M, 2) hull edges
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    ap = pts[:, None, :] - a[None, :, :]  # (N, M, 2)
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / len2, 0.0, 1.0)
    closest = a[None, :, :] + t[:, :, None] * ab[None, :, :]
    dist = np.sqrt(((pts[:, None, :] - closest) ** 2).sum(axis=2)).min(axis=1)
    out: NDArray[np.float64] = pts[dist <= tol_px]
    return out


def hull_arc_points(contour: NDArray[np.int32], tol_px: float) -> NDArray[np.float64] | None:
    """Points (N, 2) of a contour lying within ``tol_px`` of its convex hull.

    For a C-shaped blob (a ring broken by glare, or cut open by an occluder) these are the
    points of the outer arc; the points inside its concavities are dropped.
    """
    pts = contour.reshape(-1, 2)
    n = pts.shape[0]
    try:
        hull_idx = cv2.convexHull(contour, returnPoints=False)
        defects = cv2.convexityDefects(contour, hull_idx)
    except cv2.error:
        return None
    keep = np.ones(n, dtype=bool)
    if defects is not None:
        dd = np.asarray(defects).reshape(-1, 4)
        fp = pts.astype(np.float64)
        deep = dd[dd[:, 3] >= tol_px * 256.0]
        deep = deep[np.argsort(-deep[:, 3])[:8]]  # the deepest concavities (the ring's gaps)
        for s_i, e_i, _, _ in deep:
            idx = np.arange(s_i, e_i if e_i >= s_i else e_i + n) % n
            a, b = fp[s_i], fp[e_i]
            ab = b - a
            norm = math.hypot(ab[0], ab[1])
            if norm < 1e-9:
                continue
            rel = fp[idx] - a
            dist = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / norm
            keep[idx[dist > tol_px]] = False
    out: NDArray[np.float64] = pts[keep].astype(np.float64)
    return out


#: Runs of border-cut blobs (largest first) that :meth:`ContourCandidates.broken_border_arcs`
#: fits.
_MAX_BROKEN_BORDER_RUNS = 6


class ContourCandidates:
    """Dark-blob contours of one search image, turned into ellipse candidates in two stages.

    Stage 1 (:meth:`closed`) fits the blobs that do not touch the border and are convex: a
    fully visible ring. Stage 2 (:meth:`open`) fits the arcs of blobs cut by the border and,
    optionally, the hull arcs of broken rings; it costs more and is only run when stage 1 gave
    no deck.

    Args:
        small: (h, w) uint8 image at the search scale.
        params: Detector parameters.
        offset: Threshold offset below the local mean, grey levels.
        scale: Shrink factor of ``small`` relative to full resolution.
        max_minor_px: If given, only candidates with a smaller minor axis (full-resolution
            pixels) are kept.
        block_px: Threshold window side at this scale (default: ``threshold_block_px`` at the
            search scale, i.e. the same full-resolution area).
    """

    def __init__(
        self,
        small: GrayImage,
        params: DetectorParams,
        offset: float,
        scale: int,
        max_minor_px: float | None = None,
        block_px: int | None = None,
    ) -> None:
        self.params = params
        self.scale = scale
        self.max_minor_px = max_minor_px
        self.height, self.width = small.shape
        # The window covers the same full-resolution area at every scale.
        if block_px is None:
            block = max(3, (params.threshold_block_px * params.downscale) // scale) | 1
        else:
            block = max(3, block_px) | 1
        dark: GrayImage = np.asarray(
            cv2.adaptiveThreshold(
                small, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, offset
            ),
            dtype=np.uint8,
        )
        self.min_axis = params.min_axis_px / scale
        dark = drop_small_blobs(dark, math.ceil(self.min_axis))
        contours, hierarchy = cv2.findContours(dark, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        self.max_axis = params.max_axis_px * math.hypot(self.width, self.height)
        max_bbox = math.inf if max_minor_px is None else 1.5 * max_minor_px / scale + 2.0
        self._closed: list[tuple[NDArray[np.int32], float]] = []
        self._solid: list[NDArray[np.int32]] = []
        self._broken: list[NDArray[np.int32]] = []
        self._border: list[NDArray[np.int32]] = []
        self._border_sides: list[tuple[int, int]] = []  # (short, long) bounding-box sides
        self._small: list[tuple[bool, int, tuple[int, int, int, int]]] = []
        self._contours: Sequence[np.ndarray] = ()
        self._holes = np.zeros(0, dtype=np.int64)
        self._parents = np.zeros(0, dtype=np.int64)
        if len(contours) == 0:
            return
        hier = np.asarray(hierarchy).reshape(-1, 4)
        n_pts = np.fromiter(map(len, contours), dtype=np.int64, count=len(contours))
        self._contours = contours
        self._parents = np.asarray(hier[:, 3], dtype=np.int64)
        self._holes = np.flatnonzero((hier[:, 3] != -1) & (n_pts >= 8))
        top = np.flatnonzero((hier[:, 3] == -1) & (n_pts >= params.min_contour_points))
        has_hole = (hier[top, 2] != -1).tolist()
        min_broken_pts = 3 * params.min_contour_points
        for i, holed in zip(top.tolist(), has_hole, strict=True):
            cnt = np.asarray(contours[i], dtype=np.int32)
            bx, by, bw, bh = cv2.boundingRect(cnt)
            if max(bw, bh) < self.min_axis or min(bw, bh) > max_bbox:
                continue
            if bx > 0 and by > 0 and bx + bw < self.width and by + bh < self.height:
                self._small.append((holed, bw * bh, (bx, by, bw, bh)))
                closable = holed or not params.closed_needs_hole
                if not closable and cnt.shape[0] < min_broken_pts:
                    continue  # neither a closed nor a broken-ring candidate, whatever its shape
                area = cv2.contourArea(cnt)
                solidity = area / max(1.0, cv2.contourArea(cv2.convexHull(cnt)))
                if solidity >= params.min_solidity:
                    if closable:
                        self._closed.append((cnt, area))
                elif solidity >= params.min_broken_solidity and cnt.shape[0] >= min_broken_pts:
                    self._broken.append(cnt)
            else:
                self._border.append(cnt)
                self._border_sides.append((min(bw, bh), max(bw, bh)))

    def small_blob_windows(
        self, max_minor_px: float, max_windows: int
    ) -> list[tuple[int, int, int, int]]:
        """Full-resolution windows ``(x0, y0, x1, y1)`` around small closed blobs.

        The windows (in the coordinates of this image's crop) surround blobs with holes (the
        square's dark edge around the ring, or the ring around its white sectors) that could
        hold a deck with minor axis below ``max_minor_px``, largest first.
        """
        s = self.scale
        min_side = self.params.min_axis_px / s
        max_short = 1.8 * max_minor_px / s
        max_long = 5.0 * max_minor_px / s
        picks = sorted(
            (
                b
                for b in self._small
                if b[0]
                and min(b[2][2:]) >= min_side
                and min(b[2][2:]) <= max_short
                and max(b[2][2:]) <= max_long
            ),
            key=lambda b: (not b[0], -b[1]),
        )[:max_windows]
        out = []
        for _, _, (bx, by, bw, bh) in picks:
            m = 0.25 * max(bw, bh) + 2
            out.append(
                (
                    max(0, int(s * (bx - m))),
                    max(0, int(s * (by - m))),
                    min(s * self.width, math.ceil(s * (bx + bw + m))),
                    min(s * self.height, math.ceil(s * (by + bh + m))),
                )
            )
        return out

    def closed(self) -> list[RotatedRect]:
        """Stage 1: candidates from convex blobs inside the image, largest first."""
        out = []
        for cnt, area in self._closed:
            pts = cnt.reshape(-1, 2).astype(np.float64)
            first = _fit(pts)
            if first is None:
                continue
            ellipse_area = math.pi * first[1][0] * first[1][1] / 4.0
            if not 0.7 * ellipse_area <= area <= 1.4 * ellipse_area:
                continue
            cand = self._fit_candidate(pts, first)
            if cand is not None:
                out.append(cand)
        return _largest_first(out)

    def open(self, border: bool = True, broken_rings: bool = False) -> list[RotatedRect]:
        """Stage 2: arcs of border-cut blobs and/or of broken rings, largest first."""
        p = self.params
        sets: list[NDArray[np.float64]] = []
        for cnt in self._border if border else []:
            sets.extend(
                _contour_point_sets(
                    cnt, self.width, self.height, p.min_contour_points, p.min_solidity
                )
            )
        if broken_rings:
            for cnt in self._broken:
                # A ring broken by glare or an occluder: its outer arc is on the hull.
                arc = hull_arc_points(cnt, 1.5)
                if arc is not None and arc.shape[0] >= p.min_contour_points:
                    sets.append(arc)
        out = []
        for pts in sets:
            first = _fit(pts)
            if first is None:
                continue
            cand = self._fit_candidate(pts, first)
            if cand is not None:
                out.append(cand)
        return _largest_first(out)

    def broken_border_arcs(self) -> list[RotatedRect]:
        """Outer arcs of rings both cut by the image border and broken open, largest first.

        A glare spot can lift part of a border-cut ring above the dark threshold: the ring's
        blob (joined to the cross) is then C-shaped and cut by the border, and its runs off
        the border trace the ring's outside, the gap and the inside, so they do not bulge like
        an arc (:func:`_contour_point_sets` drops them). Of each such run with at least three
        times ``min_contour_points`` points and the size of a deck the glare-aware tests apply
        to (``glare_min_px``), its points on its convex hull (the ring's outer arc,
        :func:`hull_arc_points`) are fitted. Run only when the other candidates found no deck.
        """
        p = self.params
        # The deck the glare-aware tests are for (semi-minor axis >= glare_min_px): its run
        # spans at least that across and twice that along, at the search scale.
        short_px, long_px = p.glare_min_px / self.scale, 2.0 * p.glare_min_px / self.scale
        runs: list[tuple[int, NDArray[np.int32]]] = []
        for cnt, (short, long) in zip(self._border, self._border_sides, strict=True):
            if short < short_px or long < long_px:
                continue
            for run in _border_runs(cnt, self.width, self.height, 3 * p.min_contour_points):
                _, _, rw, rh = cv2.boundingRect(run)
                if min(rw, rh) >= short_px and max(rw, rh) >= long_px:
                    runs.append((rw * rh, run))
        # The largest runs only (a deck close enough to be cut and broken is the largest dark
        # blob), so that a textured frame's many long runs cost a bounded search.
        runs.sort(key=lambda r: -r[0])
        out = []
        for _, run in runs[:_MAX_BROKEN_BORDER_RUNS]:
            if _bulges(run, p.min_solidity):
                continue  # an arc: already a candidate of open()
            arc = hull_arc_points(np.ascontiguousarray(run.reshape(-1, 1, 2)), 1.5)
            if arc is None or arc.shape[0] < p.min_contour_points:
                continue
            first = _fit(arc)
            if first is None:
                continue
            cand = self._fit_candidate(arc, first)
            if cand is not None:
                out.append(cand)
        return _largest_first(out)

    def inner_edges(self) -> list[RotatedRect]:
        """Ellipses through the white holes of each dark blob, largest first.

        The holes of one blob (the white disk inside the ring, or its four sectors when the
        cross touches the ring) are bounded by the ring's *inner* edge; their points on the
        convex hull of all of them are fitted. This finds rings whose outer contour is lost
        (an occluder bridging the ring and its surroundings).
        """
        p = self.params
        groups: dict[int, list[NDArray[np.int32]]] = {}
        for i in self._holes:
            cnt = np.asarray(self._contours[int(i)], dtype=np.int32)
            # Disk sectors are convex; the white square around a ring merged with its dark
            # surroundings is not.
            if cv2.contourArea(cnt) < p.min_solidity * cv2.contourArea(cv2.convexHull(cnt)):
                continue
            groups.setdefault(int(self._parents[int(i)]), []).append(cnt)
        out = []
        for holes in groups.values():
            pts_i = np.concatenate([h.reshape(-1, 2) for h in holes])
            bx, by, bw, bh = cv2.boundingRect(pts_i)
            if max(bw, bh) < self.min_axis or bx <= 0 or by <= 0:
                continue
            if bx + bw >= self.width or by + bh >= self.height:
                continue
            pts = _near_hull(pts_i.astype(np.float64), 1.5)
            if pts.shape[0] < p.min_contour_points:
                continue
            first = _fit(pts)
            if first is None:
                continue
            cand = self._fit_candidate(pts, first)
            if cand is not None:
                out.append(cand)
        return _largest_first(out)

    def _fit_candidate(self, pts: NDArray[np.float64], first: RotatedRect) -> RotatedRect | None:
        p = self.params
        f_min, f_max = sorted(first[1])
        if (
            f_max > 1.5 * self.max_axis
            or f_min < 0.5 * self.min_axis
            or f_min < 0.5 * p.min_axis_ratio * f_max
        ):
            return None  # far outside the accepted shapes: re-fits will not bring it back
        res = robust_fit(pts, p.fit_tolerance, 0.75, first=first, min_first_inliers=0.35)
        if res is None:
            return None
        rect, inl = res
        ax_min, ax_max = sorted(rect[1])
        if (
            ax_min < self.min_axis
            or ax_max > self.max_axis
            or ax_min < p.min_axis_ratio * ax_max
            or (self.max_minor_px is not None and ax_min * self.scale > self.max_minor_px)
        ):
            return None
        n_in = int(np.count_nonzero(inl))
        if n_in < p.min_contour_points or n_in < p.min_inlier_fraction * pts.shape[0]:
            return None
        if arc_coverage_deg(rect, pts[inl]) < p.min_arc_deg:
            return None
        return rect


def _largest_first(rects: list[RotatedRect]) -> list[RotatedRect]:
    return sorted(rects, key=lambda r: -r[1][0] * r[1][1])


def find_candidates(
    small: GrayImage,
    params: DetectorParams,
    offset: float,
    scale: int,
    max_minor_px: float | None = None,
    broken_rings: bool = False,
) -> list[RotatedRect]:
    """All ellipse candidates of both stages (search-scale coordinates), largest first.

    See :class:`ContourCandidates` for the arguments.
    """
    cc = ContourCandidates(small, params, offset, scale, max_minor_px)
    return _largest_first(cc.closed() + cc.open(True, broken_rings))


# --------------------------------------------------------------------------------------------
# full-resolution refinement


_REFINE_SAMPLES = 21
_REFINE_STEPS = np.linspace(-1.0, 1.0, _REFINE_SAMPLES)


@functools.lru_cache(maxsize=8)
def _ray_directions(
    n_rays: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """cos, sin of ``n_rays`` evenly spaced normalised angles, and the row indices (cached)."""
    theta = np.linspace(0.0, 2.0 * math.pi, n_rays, endpoint=False)
    out = (np.cos(theta), np.sin(theta), np.arange(n_rays))
    for arr in out:
        arr.setflags(write=False)
    return out


def refine_outer_edge(
    gray: GrayImage,
    rect: RotatedRect,
    n_rays: int = 96,
    iterations: int = 2,
    window: float = 0.12,
) -> RotatedRect | None:
    """Sub-pixel re-fit of the ring's outer (dark inside, bright outside) edge.

    Along ``n_rays`` rays of the ellipse's normalised frame, the intensity is sampled across the
    current ellipse (window of +-max(3 px, 12 % of the ray's radius)); the edge is the maximum of
    the outward derivative, refined by a parabola; rays with a weak edge or leaving the image
    are dropped and the ellipse is re-fitted robustly.

    Args:
        gray: (H, W) uint8 full-resolution image.
        rect: Current estimate (full-resolution RotatedRect).
        n_rays: Number of rays.
        window: Half-width of the first pass's search window as a fraction of the ray's
            radius (later passes use 0.12).
        iterations: Refinement passes.

    Returns:
        The refined ellipse, or None when too few rays found an edge.
    """
    hgt, wid = gray.shape
    ct, st, rows = _ray_directions(n_rays)
    n_s = _REFINE_SAMPLES
    steps = _REFINE_STEPS
    for _ in range(iterations):
        cx, cy, a, b, c, s = _frame(rect)
        # Ray directions in pixels per unit normalised radius.
        dx = a * ct * c - b * st * s
        dy = a * ct * s + b * st * c
        length = np.hypot(dx, dy)
        half_win_px = np.maximum(3.0, window * length)
        r = 1.0 + steps[None, :] * (half_win_px / length)[:, None]
        mx = (cx + r * dx[:, None]).astype(np.float32)
        my = (cy + r * dy[:, None]).astype(np.float32)
        # The samples of a ray are monotonic along it (r grows, the rounding is monotonic),
        # so a ray is inside the image when its two ends are.
        ends_x, ends_y = mx[:, ::n_s - 1], my[:, ::n_s - 1]
        ok_rows = (
            ((ends_x >= 0) & (ends_x <= wid - 1)) & ((ends_y >= 0) & (ends_y <= hgt - 1))
        ).all(axis=1)
        if not ok_rows.any():
            return None
        window = 0.12
        prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        prof = prof.astype(np.float32)
        deriv = prof[:, 2:] - prof[:, :-2]
        k = deriv.argmax(axis=1)
        peak = deriv[rows, k]
        strong = ok_rows & (peak > max(6.0, 0.35 * _median(peak[ok_rows])))
        if np.count_nonzero(strong) < 12:
            return None
        # Parabolic sub-sample peak (on the strong rays only: the others are dropped).
        d_s = deriv[strong]
        r_s = rows[: d_s.shape[0]]
        km = np.minimum(np.maximum(k[strong], 1), n_s - 4)
        y0 = d_s[r_s, km - 1]
        y1 = d_s[r_s, km]
        y2 = d_s[r_s, km + 1]
        den = y0 - 2.0 * y1 + y2
        frac = np.where(np.abs(den) > 1e-6, 0.5 * (y0 - y2) / np.where(den == 0, 1, den), 0.0)
        frac = np.minimum(np.maximum(frac, -1.0), 1.0)
        pos = km + 1 + frac  # derivative index i is centred on sample i + 1
        t = -1.0 + 2.0 * pos / (n_s - 1)
        rr = 1.0 + t * half_win_px[strong] / length[strong]
        pts = np.empty((rr.shape[0], 2))
        pts[:, 0] = cx + rr * dx[strong]
        pts[:, 1] = cy + rr * dy[strong]
        res = robust_fit(pts, 0.04, 0.75)
        if res is None:
            return None
        new_rect, inl = res
        if np.count_nonzero(inl) < max(12, 0.5 * pts.shape[0]):
            return None
        rect = new_rect
    return rect


# --------------------------------------------------------------------------------------------
# the detector

#: A search's result: (confidence in [0, 1], the ring's outer ellipse as a full-resolution
#: RotatedRect, whether the whole pattern was verified).
Found = tuple[float, RotatedRect, bool]


def make_detection(
    found: Found, t_s: float, features_px: np.ndarray | None = None, arc_fit: bool = False
) -> DeckDetection:
    """The :class:`~deckland.messages.DeckDetection` of a search result.

    Args:
        found: (confidence, RotatedRect, verified) from :meth:`DeckDetector.find_in_roi`.
        t_s: Exposure time stamp, seconds.
        features_px: (5, 2) features, pixels; default the memoryless
            :func:`~deckland.vision.features.ellipse_features_px`.
        arc_fit: Whether the ring was fitted to its visible arc (the tracker's close range).
    """
    conf, rect, verified = found
    ell = Ellipse.from_rotated_rect(rect)
    return DeckDetection(
        t_s=float(t_s),
        center_px=np.array(ell.center_px),
        axes_px=np.array(ell.axes_px),
        angle_deg=ell.angle_deg,
        confidence=min(max(float(conf), 0.0), 1.0),
        features_px=ellipse_features_px(ell) if features_px is None else features_px,
        verified=verified,
        arc_fit=arc_fit,
    )


#: Search stages per threshold pass: convex blobs, border arcs and broken rings, inner edges.
_PARTS = 3


class DeckDetector:
    """Finds the deck's outer circle in one grayscale frame (module docstring).

    Args:
        params: Parameters; defaults are the documented single set.
    """

    def __init__(self, params: DetectorParams | None = None) -> None:
        self.params = params if params is not None else DetectorParams()

    def detect(self, image: np.ndarray, t_s: float = 0.0) -> DeckDetection | None:
        """Detect the deck in a full frame.

        Args:
            image: (H, W) uint8 grayscale or (H, W, 3) uint8 BGR image.
            t_s: Exposure time stamp copied into the detection, seconds.

        Returns:
            The best detection, or None when no candidate passes the pattern check.

        Raises:
            TypeError: If ``image`` is not a uint8 numpy array.
            ValueError: If ``image`` has a bad shape or is empty.
        """
        gray = as_gray_image(image)
        return self.detect_in_roi(gray, None, t_s)

    def find_in_roi(
        self,
        gray: GrayImage,
        roi: tuple[int, int, int, int] | None,
        downscale: int | None = None,
        block_px: int | None = None,
        stages: Collection[int] | None = None,
        keep_failed: bool = False,
    ) -> Found | None:
        """The best candidate with the candidate search limited to ``roi`` (see :class:`Found`).

        The search runs in stages, in order, until one finds the deck: stages ``3 k``, ``3 k +
        1`` and ``3 k + 2`` are the convex blobs, the border arcs and broken rings, and the
        inner edges of the pass at threshold offset ``k`` on the shrunk image; the last
        :attr:`DetectorParams.max_seeds` times ``len(threshold_offsets)`` stages (only when
        the search scale is above 1 and :attr:`DetectorParams.full_resolution_fallback` is set)
        search the full-resolution windows around the first pass's small closed blobs, one
        window at one threshold offset each (window by window, each at every offset in turn).
        See :meth:`n_stages`.

        Args:
            gray: (H, W) uint8 full frame (validated by the caller).
            roi: (x0, y0, x1, y1) search window in pixels (clipped), or None for the full frame.
                Refinement and the pattern check still see the full frame.
            downscale: Search-scale factor overriding ``params.downscale``.
            block_px: Threshold window at the search scale overriding the default (the tracker
                sizes it from the predicted deck).
            stages: Run only these stages (the others are skipped), or None for all of them.
            keep_failed: Also return a candidate that passes the base checks but fails the
                verification of a part it shows (``verified`` False, confidence capped at
                ``unverified_max_confidence``) when no candidate passes; the tracker uses it
                to drop a lock only after a few such frames.
        """
        p = self.params
        hgt, wid = gray.shape
        x0, y0, x1, y1 = (0, 0, wid, hgt) if roi is None else roi
        x0, y0 = max(0, int(x0)), max(0, int(y0))
        x1, y1 = min(wid, int(x1)), min(hgt, int(y1))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return None
        f = p.downscale if downscale is None else downscale
        crop = gray[y0:y1, x0:x1]
        small = shrink_dark_preserving(crop, f)
        best: Found | None = None
        first_pass: ContourCandidates | None = None
        n_off = len(p.threshold_offsets)
        n_pass_stages = _PARTS * n_off
        wanted = set(range(self.n_stages(f))) if stages is None else set(stages)
        small_stage = (
            f > 1 and p.full_resolution_fallback and max(wanted, default=-1) >= n_pass_stages
        )
        for k, offset in enumerate(p.threshold_offsets):
            parts = [j for j in range(_PARTS) if _PARTS * k + j in wanted]
            if not parts and not (k == 0 and small_stage):
                continue
            cc = ContourCandidates(small, p, offset, f, block_px=block_px)
            if k == 0:
                first_pass = cc
            if 0 in parts:
                best = self._best(gray, cc.closed(), f, x0, y0, keep_failed=keep_failed)
            if best is None and 1 in parts:
                # Broken rings only in the low-offset passes.
                best = self._best(
                    gray,
                    cc.open(border=True, broken_rings=k > 0),
                    f,
                    x0,
                    y0,
                    keep_failed=keep_failed,
                )
                if best is None and k == 0:
                    # Rings both cut by the border and broken open by glare (dark: the first
                    # pass's threshold holds them).
                    best = self._best(
                        gray, cc.broken_border_arcs(), f, x0, y0, keep_failed=keep_failed
                    )
            if best is None and 2 in parts:
                best = self._best(
                    gray, cc.inner_edges(), f, x0, y0, inner=True, keep_failed=keep_failed
                )
            if best is not None:
                break
        # Small decks (minor axis below ~20 px): the shrunk image merges their ring with the
        # square's dark edge, so look again at full resolution around the small dark blobs.
        seeds: list[tuple[int, int, int, int]] = []
        if best is None and small_stage and first_pass is not None:
            seeds = first_pass.small_blob_windows(p.full_resolution_max_axis_px, p.max_seeds)
        for j, (sx0, sy0, sx1, sy1) in enumerate(seeds):
            sub = crop[sy0:sy1, sx0:sx1]
            for k, offset in enumerate(p.threshold_offsets):
                if n_pass_stages + j * n_off + k not in wanted:
                    continue
                cc = ContourCandidates(
                    sub, p, offset, 1, p.full_resolution_max_axis_px, p.small_block_px
                )
                best = self._best(gray, cc.closed(), 1, x0 + sx0, y0 + sy0)
                if best is None:
                    cands = cc.open(border=False, broken_rings=True)
                    best = self._best(gray, cands, 1, x0 + sx0, y0 + sy0)
                if best is not None:
                    break
            if best is not None:
                break
        return best

    def detect_in_roi(
        self,
        gray: GrayImage,
        roi: tuple[int, int, int, int] | None,
        t_s: float = 0.0,
        downscale: int | None = None,
        block_px: int | None = None,
        stages: Collection[int] | None = None,
        keep_failed: bool = False,
    ) -> DeckDetection | None:
        """Detect with the candidate search limited to ``roi``: :meth:`find_in_roi` as a detection.

        The arguments are those of :meth:`find_in_roi`; ``t_s`` (seconds) is copied into the
        detection, whose features are :func:`~deckland.vision.features.ellipse_features_px`.
        """
        best = self.find_in_roi(gray, roi, downscale, block_px, stages, keep_failed)
        return None if best is None else make_detection(best, t_s)

    def n_stages(self, downscale: int | None = None) -> int:
        """Number of search stages of :meth:`detect_in_roi` at this search scale."""
        p = self.params
        f = p.downscale if downscale is None else downscale
        n_off = len(p.threshold_offsets)
        small = p.max_seeds * n_off if f > 1 and p.full_resolution_fallback else 0
        return _PARTS * n_off + small

    def _best(
        self,
        gray: GrayImage,
        cands: list[RotatedRect],
        scale: int,
        ox: int,
        oy: int,
        inner: bool = False,
        keep_failed: bool = False,
    ) -> Found | None:
        """Refine and check candidates (search-scale, offset by ``(ox, oy)``); the best one.

        With ``inner`` the candidates are the ring's inner edge: the outer edge is searched
        between 1.0 and ~1.33 times their size (rings of 10 % to 20 % of the radius). With
        ``keep_failed``, the best candidate that failed only the verification is returned when
        none passes (see :meth:`detect_in_roi`).
        """
        p = self.params
        best: Found | None = None
        failed: Found | None = None
        grow, window = (1.16, 0.15) if inner else (1.0, 0.12)
        for rect in cands[: p.max_candidates]:
            full = scale_rect(rect, float(scale)) if scale > 1 else rect
            full = (
                (full[0][0] + ox, full[0][1] + oy),
                (full[1][0] * grow, full[1][1] * grow),
                full[2],
            )
            refined = refine_outer_edge(gray, full, window=window)
            if refined is None:
                continue
            score = pattern_score(gray, refined, p)
            if keep_failed and score.check.failed_verification:
                conf_f = min(score.base_confidence, p.unverified_max_confidence)
                if conf_f >= p.min_confidence and (failed is None or conf_f > failed[0]):
                    failed = (conf_f, refined, False)
            if score.confidence < p.min_confidence:
                continue
            if best is None or score.confidence > best[0]:
                best = (score.confidence, refined, score.verified)
            if score.confidence >= p.accept_confidence:
                break  # there is one deck: stop at an unambiguous one
        return best if best is not None else failed
