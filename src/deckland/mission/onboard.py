"""Onboard compute latency: detections delivered only after a modelled detector run time.

In simulation, simulated time waits for the detector, so its cost never shows. On a UAV the
detector runs on the onboard computer, one frame at a time: a detection becomes available a
compute time after its frame arrived, frames arriving meanwhile are not processed (the
detector is busy), and when it is free it takes the newest frame that is waiting.
:class:`ComputeLatencyTracker` wraps any deck tracker with that single-threaded pipeline:

- ``ComputeModel(latency_s=X)``: every frame costs ``X`` seconds (deterministic);
- ``ComputeModel(slowdown=K)``: every frame costs the tracker's measured CPU time
  (``time.thread_time``) as it would be on a computer ``K`` times slower than the *reference
  core* (issue 10: one where ``cv2.Canny(gray, 50, 150)`` of a 640x360 frame takes 1.0 ms,
  on the project's yardstick: the first frames of the real dev sequences; a Jetson-class
  computer is 3-5 times slower, ``K = 4``). The machine running the simulation is calibrated
  once by timing Canny on a deterministic synthetic frame that costs what those real frames
  cost (:func:`yardstick_frame`, :func:`canny_ms`; no data files are read), so the modelled
  latency does not depend on how fast it is; the measured times still vary from run to run
  (not deterministic).

The wrapper is driven by the frames it is offered (``update(image, t_s)``, ``t_s`` the frame's
exposure time); the frames' clock stands in for the computer's (frames reach the mission after
a constant transport latency, so the order and spacing of events are the same). A detection
keeps its frame's exposure time, so the mission can propagate it to the command's time
(:mod:`deckland.control.prediction`). The mission never sees simulator truth through it.
"""

from __future__ import annotations

import logging
import math
import statistics
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from deckland.messages import DeckDetection

__all__ = ["ComputeLatencyTracker", "ComputeModel", "canny_ms", "yardstick_frame"]

_LOG = logging.getLogger(__name__)

#: Events closer than this are simultaneous, s.
_TIE_S = 1e-9


@dataclass(frozen=True)
class ComputeModel:
    """How long the onboard computer takes per frame.

    Attributes:
        latency_s: Fixed compute time per frame, s (>= 0; 0 with no ``slowdown``: no model).
        slowdown: How many times slower than the reference core the onboard computer is
            (>= 1), or None (fixed model).
        canny_ms: Reference-core calibration of the simulating machine: its Canny time, ms;
            None measures it (:func:`canny_ms`) when the tracker is built.
    """

    latency_s: float = 0.0
    slowdown: float | None = None
    canny_ms: float | None = None

    def __post_init__(self) -> None:
        lat = self.latency_s
        if isinstance(lat, bool) or not isinstance(lat, int | float) or not math.isfinite(lat):
            raise ValueError(f"compute latency_s: must be a finite number, got {lat!r}")
        if lat < 0.0:
            raise ValueError(f"compute latency_s: must be >= 0, got {lat}")
        if lat > 5.0:
            raise ValueError(f"compute latency_s: must be at most 5 s, got {lat}")
        k = self.slowdown
        if k is not None:
            if isinstance(k, bool) or not isinstance(k, int | float) or not math.isfinite(k):
                raise ValueError(f"compute slowdown: must be a finite number, got {k!r}")
            if k < 1.0:
                raise ValueError(f"compute slowdown: must be >= 1, got {k}")
            if lat > 0.0:
                raise ValueError(
                    "compute model: give either a fixed latency_s or a slowdown, not both"
                )

        c = self.canny_ms
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | float)
                              or not math.isfinite(c) or c <= 0.0):
            raise ValueError(f"compute canny_ms: must be a finite number > 0, got {c!r}")

    @property
    def active(self) -> bool:
        """Whether detections are delayed at all."""
        return self.slowdown is not None or self.latency_s > 0.0


#: Yardstick frame: Gaussian-blurred white noise, blur sigma (px), grey-level std, mean, seed.
#: Chosen so that Canny costs what it costs on the benchmarks' yardstick
#: (``benchmarks/_reference.py``: the first frame of each real dev sequence): measured
#: interleaved on the development machine, 1.01x their median (sigma 2.5-3.5 and std 20-34
#: span 0.4x-1.6x); its edge density (11 % of pixels) lies between those frames' (4-30 %).
YARDSTICK_BLUR_PX = 3.0
YARDSTICK_STD = 28.0
YARDSTICK_MEAN = 128.0
YARDSTICK_SEED = 0


def yardstick_frame() -> np.ndarray:
    """The deterministic 640x360 uint8 frame :func:`canny_ms` times (no data files needed).

    Smooth random texture (blob edges at a few-pixel scale, like ground and road texture) whose
    ``cv2.Canny(gray, 50, 150)`` costs the same as on the real dev frames the benchmarks scale
    with, unlike uniform noise (about 3x costlier) or a flat frame (about 0.3x).
    """
    import cv2

    noise = np.random.default_rng(YARDSTICK_SEED).normal(0.0, 1.0, (360, 640)).astype(np.float32)
    smooth = np.asarray(cv2.GaussianBlur(noise, (0, 0), YARDSTICK_BLUR_PX), dtype=np.float32)
    smooth = smooth * np.float32(YARDSTICK_STD / float(smooth.std())) + np.float32(YARDSTICK_MEAN)
    out: np.ndarray = np.clip(np.rint(smooth), 0, 255).astype(np.uint8)
    return out


def canny_ms(repeats: int = 50) -> float:
    """Median CPU time of ``cv2.Canny(gray, 50, 150)`` on :func:`yardstick_frame` here, ms.

    This machine's speed relative to the reference core (1.0 ms there), the same scale as the
    benchmarks' ``reference_canny_ms`` (within about 10 %), without reading the real data.
    """
    import cv2

    gray = yardstick_frame()
    cv2.Canny(gray, 50, 150)
    ts = []
    for _ in range(repeats):
        t0 = time.thread_time()
        cv2.Canny(gray, 50, 150)
        ts.append(time.thread_time() - t0)
    return max(1e3 * statistics.median(ts), 1e-3)


class _TrackerLike(Protocol):
    """What is wrapped: a deck tracker (the mission's ``DeckTrackerLike``)."""

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Detect the deck in one image exposed at ``t_s``."""
        ...

    def reset(self) -> None:
        """Forget the track."""
        ...


class ComputeLatencyTracker:
    """A deck tracker behind a single-threaded onboard detector with a compute time.

    Args:
        inner: The tracker doing the work (``update(image, t_s)``, ``reset()``).
        model: Compute time per frame.
    """

    def __init__(self, inner: _TrackerLike, model: ComputeModel) -> None:
        self.inner = inner
        self.model = model
        self.to_reference = 1.0  # reference-core seconds per second of CPU time here
        if model.slowdown is not None:
            self.to_reference = 1.0 / (model.canny_ms if model.canny_ms is not None
                                       else canny_ms())
        self.reset_pipeline()

    def reset_pipeline(self) -> None:
        """Empty the pipeline (no frame in work, none waiting, nothing to deliver)."""
        self._busy_until_s = -math.inf
        self._in_work: DeckDetection | None = None
        self._in_work_ready_s = math.inf
        self._waiting: tuple[np.ndarray, float] | None = None
        self._last_t_s = -math.inf
        self.frames_processed = 0
        self.frames_skipped = 0
        self.last_compute_s = 0.0
        self.pending = False

    def reset(self) -> None:
        """Reset the wrapped tracker and the pipeline."""
        self.inner.reset()
        self.reset_pipeline()

    def _start(self, image: np.ndarray, start_s: float, t_s: float) -> None:
        """Run the inner tracker on a frame whose processing starts at ``start_s``."""
        c0 = time.thread_time()
        det = self.inner.update(image, t_s)
        cpu = time.thread_time() - c0
        k = self.model.slowdown
        cost = self.model.latency_s if k is None else cpu * self.to_reference * k
        self.last_compute_s = cost
        self._in_work = det
        self._in_work_ready_s = start_s + cost
        self._busy_until_s = start_s + cost
        self.frames_processed += 1

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Offer the frame exposed at ``t_s``; returns a detection finished by now, if any.

        Args:
            image: The frame.
            t_s: Its exposure time, seconds (the pipeline's clock).

        Returns:
            The newest detection whose compute finished by ``t_s`` (its ``t_s`` is its own
            frame's exposure time), or None. After the call, :attr:`pending` tells a None that
            means "no result finished yet" (True) from "the detector found no deck" (False).
        """
        t = float(t_s)
        if not self.model.active:
            self.pending = False
            return self.inner.update(image, t)
        if not math.isfinite(t) or t < self._last_t_s:
            _LOG.warning("compute model: frame time %r not after %r; frame dropped", t_s,
                         self._last_t_s)
            return None
        self._last_t_s = t
        delivered: DeckDetection | None = None
        have_result = False
        # Let the detector work through what it could have done before this frame arrived.
        while True:
            if self._in_work_ready_s <= t + _TIE_S:
                delivered, have_result = self._in_work, True
                self._in_work, self._in_work_ready_s = None, math.inf
            if self._busy_until_s <= t + _TIE_S and self._waiting is not None:
                if self._busy_until_s >= t - _TIE_S:  # this frame arrives as the detector frees
                    self._waiting = None  # up: the newest frame is taken
                    self.frames_skipped += 1
                    break
                w_image, w_t = self._waiting
                self._waiting = None
                self._start(w_image, max(self._busy_until_s, w_t), w_t)
                continue
            break
        if self._busy_until_s <= t + _TIE_S:
            self._start(image, t, t)
            if self._in_work_ready_s <= t + _TIE_S:  # zero cost
                delivered, have_result = self._in_work, True
                self._in_work, self._in_work_ready_s = None, math.inf
        else:
            if self._waiting is not None:
                self.frames_skipped += 1  # replaced by a newer frame before it was taken
            self._waiting = (image, t)
        self.pending = not have_result
        return delivered if have_result else None
