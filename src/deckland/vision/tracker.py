"""Deck tracker: detection in a region of interest predicted from the recent detections.

Each :meth:`DeckTracker.update` predicts the deck's ellipse at the new time stamp with a
constant-velocity model of its centre and axes (from the last two detections) and searches for
candidates only in a window around the prediction (cheaper and less exposed to look-alikes
elsewhere in the frame), on an image shrunk for the predicted deck (full resolution for small
decks, see :func:`search_scale`; refinement and the pattern check always use full
resolution). The deck is *lost* when no detection has been made for ``lost_timeout_s``. Time
going backwards (a replayed log, a restarted clock) resets the tracker instead of failing.

Bounded cost per frame: the full-frame search (the detector's costliest case, an empty view)
is split into steps (:func:`acquisition_steps`), one per frame: while the deck is not tracked,
every other frame runs the first threshold pass on the whole frame (it finds most decks) and
the frames between run, in turn, one of the small-deck windows or a part of a later pass in one
horizontal band (from the first step again when the deck is lost). While the deck is still
tracked, a frame whose window search failed is followed by one running the first pass on the
whole frame instead of the window search (unless the window already covered a large part of
the frame), then by the window search again. Each frame thus runs one search of bounded cost
(a window, or one step), never a window and a step: a deck that only a later step finds is
found a few frames later instead of every frame costing the whole search, and one that the
first pass finds is found at most one frame later than by the whole search on every frame.

At close range the ring is continued from its visible arc: when the window search finds nothing
and the ellipse predicted from the track is large (minor axis at least
``continuation_min_minor_px``) and cut by the image border, :func:`fit_ring_arc` moves and
scales the predicted ellipse (the last detection's shape, grown as predicted) onto the ring's
outer edge, in that frame on one hypothesis and in the next frames, instead of their window
search, on several; the result is an unverified detection of confidence
``continuation_confidence`` (:attr:`SearchMode.ARC`). The continuation goes on while it fits;
the frame after one that fails runs the window search again. Below about a metre the contour
search loses a ring of which only arcs remain, while the arc still fixes the centre to a few
pixels. A cut ring the contour search does find there is refitted the same way in the same
frame, from its own fit and the track's prediction (the contour fit of a ring cut by the border
drifts by tens of pixels). Both have ``arc_fit`` True. A frame thus runs the window search (with
at most a refit of two hypotheses) or the continuation of every hypothesis, never both: the
frame whose window search first fails on the cut ring continues it from the track's prediction
alone (one fit), and the continuation of every hypothesis takes over in the next frames.
A refitted cut ring has at least ``continuation_confidence`` (its contour fit's, capped for an
unverified pattern, is often lower: such a ring is as well supported as a continued one). The
fitted ring's centre may lie outside the image by up to ``continuation_center_margin`` of its
semi-minor axis: a ring the UAV descends on 0.3-0.5 m off its centre leaves the frame centre
first, while an arc of 60-150 degrees of it still fixes the centre to a few pixels (the ring's
size held to the track's prediction); farther out the arc is too short to be the deck's.

A wrong lock does not last: in its window search the tracker also takes a candidate that shows
every part of the deck pattern but fails its verification (a shadow across the cross, or a
look-alike; such a detection has ``verified`` False), and drops the track when that happens in
``max_failed_frames`` consecutive frames (the full-frame search that follows accepts only
candidates that pass). A deck too small or too cut by the border to show every part is not
counted against the track.

The five IBVS features come from :class:`deckland.vision.features.FeatureOrderer`, so their
corner order stays continuous from frame to frame while the deck is tracked (it is reset when
the deck is lost).
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import (
    finite_float,
    float_in_range,
    non_negative_float,
    positive_float,
    positive_int,
)
from deckland.messages import DeckDetection
from deckland.vision.detector import (
    DeckDetector,
    Found,
    RotatedRect,
    as_gray_image,
    make_detection,
)
from deckland.vision.features import Ellipse, FeatureOrderer
from deckland.vision.pattern import visible_parts
from deckland.vision.ring_arc import (
    RingArcParams,
    band_support,
    boundary_gap_px,
    edge_points,
    extends_beyond_frame,
    fit_ring_arc,
    guess_box_px,
)


def search_scale(minor_px: float, downscale: int, coarse: bool = False) -> int:
    """Shrink factor of the window search for a deck of predicted minor axis ``minor_px``.

    Full resolution below 60 px (small decks), else the detector's ``downscale``; with
    ``coarse``, twice that from 160 px (the ring then still spans 40+ pixels, and the
    dark-preserving shrink keeps a thin ring).
    """
    if minor_px < 60.0:
        return 1
    if minor_px < 160.0 or not coarse:
        return downscale
    return 2 * downscale


#: Sizes of the continuation's hypotheses at the last ring's place, relative to it.
_CONTINUATION_GROWTH = (1.0, 1.08, 1.16, 1.25)
#: Hypotheses fitted per frame (the best supported by the edges' first count).
_ARC_FITS = 2


#: Horizontal bands (with overlap) in which a later threshold pass searches, one per frame.
ACQUISITION_BANDS = 4


@dataclass(frozen=True)
class AcquisitionStep:
    """One frame's share of the full-frame search while the deck is not tracked.

    Attributes:
        stages: The :meth:`DeckDetector.find_in_roi` stages run on this frame.
        band: (index, count) of the horizontal band of the frame searched (rows overlapping
            by a quarter of a band on each side), or None for the whole frame.
    """

    stages: tuple[int, ...]
    band: tuple[int, int] | None = None

    def roi(self, width: int, height: int) -> tuple[int, int, int, int] | None:
        """The band's window (x0, y0, x1, y1), pixels, or None for the whole frame."""
        if self.band is None:
            return None
        i, n = self.band
        rows = height / n
        margin = 0.25 * rows
        y0 = max(0, math.floor(i * rows - margin))
        y1 = min(height, math.ceil((i + 1) * rows + margin))
        return 0, y0, width, y1


def acquisition_steps(detector: DeckDetector) -> list[AcquisitionStep]:
    """The full-frame search split into steps of bounded cost, one per frame, in this order.

    Every other step is the first threshold pass on the whole frame (stages 0-2, the one that
    finds most decks); the steps between are the small-deck windows, one window at one
    threshold offset each (they reuse the first pass's blobs), then each later threshold pass
    in :data:`ACQUISITION_BANDS` bands, its closed blobs and inner edges in one step and its
    border arcs and broken rings (the costliest part on a textured view) in the next. Together
    they make the whole search of :meth:`DeckDetector.detect`, in a different order.
    """
    return list(_acquisition_steps(len(detector.params.threshold_offsets), detector.n_stages()))


@functools.lru_cache(maxsize=8)
def _acquisition_steps(n_pass: int, n_stages: int) -> tuple[AcquisitionStep, ...]:
    first = AcquisitionStep((0, 1, 2))
    others = [AcquisitionStep((k,)) for k in range(3 * n_pass, n_stages)]
    for k in range(1, n_pass):
        for b in range(ACQUISITION_BANDS):
            band = (b, ACQUISITION_BANDS)
            others.append(AcquisitionStep((3 * k, 3 * k + 2), band))
            others.append(AcquisitionStep((3 * k + 1,), band))
    steps = [first]
    for step in others:
        steps += [step, first]
    return tuple(steps[:-1] if others else steps)


class SearchMode(enum.Enum):
    """Where the last update searched for the deck."""

    NONE = "none"
    ROI = "roi"
    FULL = "full"
    ARC = "arc"  # the ring continued from its visible arc


@dataclass(frozen=True)
class _Track:
    t_s: float
    center_px: tuple[float, float]
    axes_px: tuple[float, float]  # (minor, major) full axes


class DeckTracker:
    """Tracks the deck across frames (module docstring).

    Args:
        detector: The single-frame detector; a default :class:`DeckDetector` if None.
        lost_timeout_s: The deck is reported lost when not detected for this long, seconds.
        roi_margin: Half-size of the search window around the predicted ellipse, as a multiple
            of its semi-major axis (plus the predicted motion's uncertainty).
        max_prediction_s: Constant-velocity prediction is used over at most this gap; older
            velocities are not trusted (the window is centred on the last detection).
        large_roi_fraction: A window covering at least this share of the frame is searched
            again in the next update when it finds nothing (a smaller one is followed by one
            full-frame step in the next update).
        coarse_large_decks: Search windows of decks with a minor axis above 160 px at twice the
            detector's shrink factor (cheaper at close range, but the ellipse found there may
            differ from the finer search's; on by default).
        frame_shape_px: (height, width) of the camera's frames, pixels: frames of another
            size are refused (ValueError naming both shapes). None accepts any size; a frame
            whose size differs from the previous one's then restarts the track (the
            prediction is in the old frame's pixels).
        max_failed_frames: The track is dropped after this many consecutive frames whose
            window search found only a candidate failing the pattern's verification (1 drops
            it at the first such frame).
        continuation_min_minor_px: The ring is fitted to its arc (continued or refitted,
            module docstring) only when the predicted ellipse's minor axis is at least this,
            pixels; 0 = never.
        continuation_confidence: Confidence of a continued ring (unverified), and the least
            confidence of a refitted one.
        continuation_center_margin: The fitted ring's centre may lie outside the image by up
            to this share of its semi-minor axis (0 = it must be in view).
        ring_arc: Parameters of the arc fit (default :class:`RingArcParams`).
        refine_cut_rings: A ring the window search found cut by the border (at the same
            close range) is refitted to its arc too (the contour fit of a cut ring drifts).
        refit_agree_px: That refit starts from the contour fit alone when the track's
            prediction agrees with it within this many pixels (no boundary point of the
            contour fit farther from the predicted ellipse,
            :func:`~deckland.vision.ring_arc.boundary_gap_px`; the default, 4 px, is the
            default :attr:`RingArcParams.final_band_px`): both starts then converge onto the
            same arc, and the second fit would only cost another millisecond. 0 always fits
            both.
    """

    def __init__(
        self,
        detector: DeckDetector | None = None,
        lost_timeout_s: float = 0.5,
        roi_margin: float = 0.6,
        max_prediction_s: float = 0.5,
        large_roi_fraction: float = 0.4,
        coarse_large_decks: bool = True,
        frame_shape_px: tuple[int, int] | None = None,
        max_failed_frames: int = 3,
        continuation_min_minor_px: float = 200.0,
        continuation_confidence: float = 0.6,
        continuation_center_margin: float = 1.0,
        ring_arc: RingArcParams | None = None,
        refine_cut_rings: bool = True,
        refit_agree_px: float = 4.0,
    ) -> None:
        self.max_failed_frames = positive_int(max_failed_frames, "max_failed_frames")
        self.continuation_min_minor_px = non_negative_float(
            continuation_min_minor_px, "continuation_min_minor_px")
        self.continuation_confidence = float_in_range(
            continuation_confidence, "continuation_confidence", 0.0, 1.0)
        self.continuation_center_margin = float_in_range(
            continuation_center_margin, "continuation_center_margin", 0.0, 2.0)
        self.ring_arc = ring_arc if ring_arc is not None else RingArcParams()
        self.refine_cut_rings = bool(refine_cut_rings)
        self.refit_agree_px = non_negative_float(refit_agree_px, "refit_agree_px")
        self._last_ellipse: Ellipse | None = None
        self._arc_fitted = False
        self._failed_frames = 0
        self.detector = detector if detector is not None else DeckDetector()
        self.lost_timeout_s = non_negative_float(lost_timeout_s, "lost_timeout_s")
        self.roi_margin = positive_float(roi_margin, "roi_margin")
        self.max_prediction_s = positive_float(max_prediction_s, "max_prediction_s")
        self.large_roi_fraction = float_in_range(large_roi_fraction, "large_roi_fraction", 0.0, 1.0)
        self._stage = 0
        self._full_next = False
        self._arc_next = False
        self.coarse_large_decks = bool(coarse_large_decks)
        self.frame_shape_px: tuple[int, int] | None = None
        if frame_shape_px is not None:
            h_px, w_px = (positive_int(v, "frame_shape_px") for v in frame_shape_px)
            self.frame_shape_px = (h_px, w_px)
        self._last_shape: tuple[int, int] | None = None
        self._history: list[_Track] = []
        self._last_t_s: float | None = None
        self._orderer = FeatureOrderer()
        self.last_mode = SearchMode.NONE
        self.last_roi: tuple[int, int, int, int] | None = None

    def reset(self) -> None:
        """Forget every previous detection (the next update searches the full frame)."""
        self._history.clear()
        self._last_ellipse = None
        self._last_t_s = None
        self._orderer.reset()
        self._stage = 0
        self._failed_frames = 0
        self._full_next = False
        self._arc_next = False
        self.last_mode = SearchMode.NONE
        self.last_roi = None

    @property
    def is_lost(self) -> bool:
        """True when the deck was not detected within ``lost_timeout_s`` of the last update."""
        if not self._history or self._last_t_s is None:
            return True
        return self._last_t_s - self._history[-1].t_s > self.lost_timeout_s

    def predict(self, t_s: float) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """Predicted (centre, (minor, major) axes) at ``t_s``, pixels, or None if not tracking."""
        if not self._history:
            return None
        last = self._history[-1]
        if len(self._history) < 2:
            return last.center_px, last.axes_px
        prev = self._history[-2]
        dt_hist = last.t_s - prev.t_s
        dt = min(t_s - last.t_s, self.max_prediction_s)
        if dt_hist <= 0.0 or last.t_s - prev.t_s > self.max_prediction_s:
            return last.center_px, last.axes_px
        k = dt / dt_hist
        cx = last.center_px[0] + k * (last.center_px[0] - prev.center_px[0])
        cy = last.center_px[1] + k * (last.center_px[1] - prev.center_px[1])
        a0 = max(1.0, last.axes_px[0] + k * (last.axes_px[0] - prev.axes_px[0]))
        a1 = max(a0, last.axes_px[1] + k * (last.axes_px[1] - prev.axes_px[1]))
        return (cx, cy), (a0, a1)

    def _roi(
        self, t_s: float, width: int, height: int
    ) -> tuple[tuple[int, int, int, int], float] | None:
        pred = self.predict(t_s)
        if pred is None:
            return None
        (cx, cy), (_, major) = pred
        last = self._history[-1]
        motion = math.hypot(cx - last.center_px[0], cy - last.center_px[1])
        half = 0.5 * major * (1.0 + self.roi_margin) + 0.5 * motion + 8.0
        x0, y0 = max(0, math.floor(cx - half)), max(0, math.floor(cy - half))
        x1, y1 = min(width, math.ceil(cx + half)), min(height, math.ceil(cy + half))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        return (x0, y0, x1, y1), pred[1][0]

    def _shows_every_part(self, rect: RotatedRect, shape_px: tuple[int, int]) -> bool:
        parts = visible_parts(rect, shape_px, self.detector.params)
        return parts.square and parts.cross

    def _arc_guesses(self, t_s: float, found: Ellipse | None, shape_px: tuple[int, int],
                     prediction_only: bool = False) -> list[Ellipse]:
        """Hypotheses of :meth:`_arc_fit` cut by the border; [] when it does not apply."""
        last = self._last_ellipse
        pred = self.predict(t_s)
        if last is None or pred is None or self.continuation_min_minor_px <= 0.0:
            return []
        (cx, cy), (minor, major) = pred
        if minor < self.continuation_min_minor_px:
            return []
        grow = major / max(last.axes_px)
        guesses = [] if found is None else [found]
        predicted = Ellipse((float(cx), float(cy)), (float(last.axes_px[0] * grow),
                                                     float(last.axes_px[1] * grow)),
                            last.angle_deg)
        if found is None or not self._agrees(found, predicted):
            guesses.append(predicted)
        if found is None and not prediction_only:
            guesses += [Ellipse(last.center_px, (last.axes_px[0] * k, last.axes_px[1] * k),
                                last.angle_deg) for k in _CONTINUATION_GROWTH]
        return [g for g in guesses if extends_beyond_frame(g, shape_px)]

    def _agrees(self, found: Ellipse, predicted: Ellipse) -> bool:
        """Whether the prediction is within ``refit_agree_px`` of the contour fit."""
        tol = self.refit_agree_px
        return tol > 0.0 and boundary_gap_px(found, predicted) <= tol

    def _arc_fit(self, gray: np.ndarray, t_s: float, found: Ellipse | None,
                 prediction_only: bool = False) -> Ellipse | None:
        """The ring fitted to its visible arc (module docstring), or None.

        Hypotheses: ``found`` (a cut ring the contour search fitted) and the track's
        prediction; or, continuing the ring without a contour fit, the prediction and the
        last ring where it was, as large and larger (descending, the ring grows; the
        prediction extrapolates the noisy fits of a cut ring, its size often too small). The
        accepted fit of best support, if its centre is in view or within
        ``continuation_center_margin`` semi-minor axes of it (farther, an arc alone is no deck).
        """
        shape = (int(gray.shape[0]), int(gray.shape[1]))
        guesses = self._arc_guesses(t_s, found, shape, prediction_only)
        if not guesses:
            return None
        boxes = np.array([guess_box_px(g, self.ring_arc) for g in guesses])
        box = (int(boxes[:, 0].min()), int(boxes[:, 1].min()), int(boxes[:, 2].max()),
               int(boxes[:, 3].max()))
        points = edge_points(gray, box, self.ring_arc)
        if len(guesses) > _ARC_FITS:
            # only the hypotheses best supported by the edges are fitted (each fit costs
            # about a millisecond)
            score = [band_support(points, g, self.ring_arc) for g in guesses]
            keep = sorted(range(len(guesses)), key=lambda i: -score[i])[:_ARC_FITS]
            guesses = [guesses[i] for i in sorted(keep)]
        best = None
        for g in guesses:
            fit = fit_ring_arc(gray, g, self.ring_arc, points)
            if fit is not None and (best is None or (fit.support, -fit.rms_px) > (
                    best.support, -best.rms_px)):
                best = fit
        if best is None:
            return None
        bx, by = best.ellipse.center_px
        m = self.continuation_center_margin * 0.5 * min(best.ellipse.axes_px)
        if not (-m <= bx <= shape[1] - 1 + m and -m <= by <= shape[0] - 1 + m):
            return None
        return best.ellipse

    def _continue(self, gray: np.ndarray, t_s: float, prediction_only: bool = False
                  ) -> Found | None:
        """The ring continued from its arc alone (no contour fit), or None.

        Sets :attr:`last_mode` (:attr:`SearchMode.ARC`) and :attr:`_arc_fitted` when it fits.
        """
        e = self._arc_fit(gray, t_s, None, prediction_only)
        if e is None:
            return None
        self.last_mode = SearchMode.ARC
        self._arc_fitted = True
        return self.continuation_confidence, (e.center_px, e.axes_px, e.angle_deg), False

    def _continuation_applies(self, t_s: float, shape_px: tuple[int, int]) -> bool:
        """Whether the ring predicted at ``t_s`` is large enough and cut by the border."""
        return bool(self._arc_guesses(t_s, None, shape_px))

    def _fit_arc_or_continue(self, gray: np.ndarray, t_s: float, det: Found | None
                             ) -> Found | None:
        """A cut ring the window search found, refitted to its arc; none found, continued.

        Sets :attr:`_arc_fitted` when the returned ring comes from its arc.
        """
        if det is None:
            # the window search cost this frame most of its budget: the ring is continued from
            # the track's prediction alone (one fit) here, from every hypothesis in the next
            # frames, without their window search
            self._arc_next = self._continuation_applies(t_s, (int(gray.shape[0]),
                                                              int(gray.shape[1])))
            return self._continue(gray, t_s, prediction_only=True) if self._arc_next else None
        found = Ellipse.from_rotated_rect(det[1])
        shape = (int(gray.shape[0]), int(gray.shape[1]))
        if not (self.refine_cut_rings and extends_beyond_frame(found, shape)):
            return det
        e = self._arc_fit(gray, t_s, found)
        if e is None:
            return det
        self._arc_fitted = True
        conf = max(det[0], self.continuation_confidence)
        return conf, (e.center_px, e.axes_px, e.angle_deg), det[2]

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Detect the deck in a new frame.

        Args:
            image: (H, W) uint8 grayscale or (H, W, 3) uint8 BGR frame.
            t_s: Exposure time stamp, seconds (non-decreasing; going backwards resets).

        Returns:
            The detection or None.

        Raises:
            TypeError: If ``image`` is not a uint8 numpy array or ``t_s`` not a number.
            ValueError: If ``image`` has a bad shape, is empty or larger than 4K, or does not
                match ``frame_shape_px``, or ``t_s`` is not finite.
        """
        gray = as_gray_image(image)
        t = finite_float(t_s, "t_s")
        shape = (int(gray.shape[0]), int(gray.shape[1]))
        if self.frame_shape_px is not None and shape != self.frame_shape_px:
            raise ValueError(
                f"image: frame of shape {np.shape(image)} does not match the camera's "
                f"(height, width) = {self.frame_shape_px}"
            )
        if self._last_shape is not None and shape != self._last_shape:
            self.reset()
        self._last_shape = shape
        if self._last_t_s is not None and t < self._last_t_s:
            self.reset()
        if self._history and t - self._history[-1].t_s > self.lost_timeout_s:
            # Lost: forget the track, search the full frame from its first step.
            self._history.clear()
            self._orderer.reset()
            self._stage = 0
            self._failed_frames = 0
        self._last_t_s = t
        self._arc_fitted = False
        hgt, wid = gray.shape
        det = None
        if self._arc_next and self._history:
            # The ring was continued from its arc (or the window search failed on a large cut
            # ring) in the last frame: continue it again, without a window search.
            self._full_next = False
            self.last_roi = None
            self.last_mode = SearchMode.ARC
            det = self._continue(gray, t)
            self._arc_next = det is not None
            return None if det is None else self._accept(det, t)
        self._arc_next = False
        # After a failed window search, this frame searches the whole frame instead (one
        # search per frame); the next one tries the window again.
        roi = None if self._full_next else self._roi(t, wid, hgt)
        self._full_next = False
        self.last_roi = None
        searched_window = roi is not None
        if roi is not None:
            window, minor = roi
            self.last_roi = window
            scale = search_scale(minor, self.detector.params.downscale, self.coarse_large_decks)
            # Threshold window about half the deck's minor axis (at the search scale).
            block = int(np.clip(0.5 * minor / scale, 11, 31))
            det = self.detector.find_in_roi(
                gray, window, downscale=scale, block_px=block, keep_failed=True
            )
            self.last_mode = SearchMode.ROI
            if det is not None and not det[2] and self._shows_every_part(det[1], (hgt, wid)):
                self._failed_frames += 1
                if self._failed_frames >= self.max_failed_frames:
                    # A wrong lock (or a deck that keeps failing): drop the track; the
                    # full-frame search of the next frames accepts only candidates that pass.
                    self._history.clear()
                    self._orderer.reset()
                    self._stage = 0
                    self._failed_frames = 0
                    det = None
                    roi = None
            elif det is not None:
                self._failed_frames = 0
            if self._history:
                det = self._fit_arc_or_continue(gray, t, det)
            area = (window[2] - window[0]) * (window[3] - window[1])
            # A window covering much of the frame is searched again rather than the frame.
            self._full_next = det is None and area < self.large_roi_fraction * wid * hgt
        if det is None and not searched_window:
            steps = acquisition_steps(self.detector)
            if self._history:
                # Still tracked (the window failed or was too small): the first pass, which
                # finds most decks; the other steps wait until the deck is lost.
                step = steps[0]
                det = self.detector.find_in_roi(gray, step.roi(wid, hgt), stages=step.stages)
            else:
                step = steps[self._stage % len(steps)]
                det = self.detector.find_in_roi(gray, step.roi(wid, hgt), stages=step.stages)
                self._stage = 0 if det is not None else self._stage % len(steps) + 1
            self.last_mode = SearchMode.FULL
        if det is None:
            return None
        return self._accept(det, t)

    def _accept(self, det: Found, t: float) -> DeckDetection:
        """Record ``det`` (found at ``t``) in the track; the detection."""
        ell = Ellipse.from_rotated_rect(det[1])
        self._last_ellipse = ell
        (cx, cy), (w, h) = ell.center_px, ell.axes_px
        self._history.append(_Track(t, (cx, cy), (min(w, h), max(w, h))))
        del self._history[:-2]
        return make_detection(det, t, self._orderer.features_px(ell), arc_fit=self._arc_fitted)
