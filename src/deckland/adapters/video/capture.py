"""Frames from any OpenCV ``VideoCapture`` source, grabbed in a thread that keeps the newest.

A slow consumer (the deck detector) never falls behind the stream: the thread reads as fast as
the source delivers and keeps only the newest frame; :meth:`VideoSource.newest` hands each frame
out at most once. Frames are converted to grayscale and stamped with the injected clock right
after ``grab()`` returns (the receive clock; the exposure was earlier by the source's latency).
When the source stops delivering, no frame reaches the mission (it behaves as when the deck is
lost); a live source is reopened after ``reopen_after_s`` without frames.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

_LOG = logging.getLogger(__name__)


class VideoSourceError(OSError):
    """The video source could not be opened."""


@dataclass(frozen=True)
class CapturedFrame:
    """One grayscale frame and its capture stamp.

    Attributes:
        image: (H, W) uint8 grayscale image.
        t_s: Receive-clock time stamp at capture, seconds.
        seq: Frame counter of this source (from 1).
    """

    image: np.ndarray
    t_s: float
    seq: int


def parse_source(source: str | int) -> str | int:
    """A device index as an int (``"0"`` -> 0); anything else unchanged (file, URL, pipeline).

    Raises:
        ValueError: If the source is empty or a negative index.
    """
    if isinstance(source, bool):
        raise ValueError(f"camera source: expected a device index or a string, got {source!r}")
    if isinstance(source, int):
        if source < 0:
            raise ValueError(f"camera source: device index must be >= 0, got {source}")
        return source
    s = str(source).strip()
    if not s:
        raise ValueError("camera source: empty string")
    if s.isdigit():
        return int(s)
    return s


def to_gray(image: np.ndarray) -> np.ndarray:
    """A uint8 grayscale copy of a BGR, BGRA or gray image.

    Raises:
        ValueError: On an unsupported shape or dtype.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        else:
            raise ValueError(f"frame: expected uint8 pixels, got {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    raise ValueError(f"frame: unsupported shape {img.shape}")


class VideoSource:
    """A camera stream read in a background thread.

    Args:
        source: Device index, file path, ``rtsp://`` / ``http://`` URL or GStreamer pipeline
            (``... ! appsink``).
        clock: Receive clock, seconds (the session's clock).
        open_timeout_s: How long opening may take, s.
        reopen_after_s: A live (non-file) source silent this long is reopened, s.
        pace_files: Deliver a video file at its own frame rate (as a camera would).

    Raises:
        VideoSourceError: If the source cannot be opened (naming it).
    """

    def __init__(
        self,
        source: str | int,
        clock: Callable[[], float] = time.monotonic,
        *,
        open_timeout_s: float = 10.0,
        reopen_after_s: float = 2.0,
        pace_files: bool = True,
    ) -> None:
        self.source = parse_source(source)
        self.clock = clock
        self.reopen_after_s = reopen_after_s
        self.is_file = isinstance(self.source, str) and Path(self.source).is_file()
        self.pace_files = pace_files
        self.frames_captured = 0
        self.read_failures = 0
        self._lock = threading.Lock()
        self._newest: CapturedFrame | None = None
        self._handed_seq = 0
        self._stop = threading.Event()
        self._release_lock = threading.Lock()
        self._release_by_thread = False
        self._grab_done = False
        self._cap = self._open(open_timeout_s)
        self._thread = threading.Thread(target=self._run, name="deckland-video", daemon=True)
        self._thread.start()

    def _open(self, timeout_s: float) -> cv2.VideoCapture:
        src = self.source
        if isinstance(src, str) and "!" in src and "appsink" in src:
            cap = cv2.VideoCapture(src, cv2.CAP_GSTREAMER)
        else:
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(timeout_s * 1000)]
            cap = cv2.VideoCapture(src, cv2.CAP_ANY, params)
        if not cap.isOpened():
            raise VideoSourceError(f"camera source {src!r}: cannot open it with OpenCV")
        return cap

    def _run(self) -> None:
        try:
            self._grab_loop()
        finally:
            with self._release_lock:
                self._grab_done = True
                if self._release_by_thread:  # close() gave up waiting for a blocked read
                    self._cap.release()

    def _grab_loop(self) -> None:
        period = 0.0
        if self.is_file and self.pace_files:
            fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
            period = 1.0 / fps if fps > 0 else 1.0 / 30.0
        last_ok = self.clock()
        next_t = self.clock()
        while not self._stop.is_set():
            ok = self._cap.grab()
            t = self.clock()
            img = None
            if ok:
                ok, img = self._cap.retrieve()
            if not ok or img is None:
                self.read_failures += 1
                if self.is_file:
                    _LOG.info("camera source %r: end of file", self.source)
                    break
                if t - last_ok > self.reopen_after_s:
                    _LOG.warning("camera source %r silent for %.1f s: reopening",
                                 self.source, t - last_ok)
                    try:
                        self._cap.release()
                        self._cap = self._open(2.0)
                    except VideoSourceError as exc:
                        _LOG.warning("%s", exc)
                    last_ok = t
                self._stop.wait(0.01)
                continue
            last_ok = t
            try:
                gray = to_gray(img)
            except ValueError as exc:
                self.read_failures += 1
                _LOG.debug("dropped frame: %s", exc)
                continue
            with self._lock:
                self.frames_captured += 1
                self._newest = CapturedFrame(gray, t, self.frames_captured)
            if period > 0.0:
                next_t += period
                self._stop.wait(max(0.0, next_t - self.clock()))

    def newest(self) -> CapturedFrame | None:
        """The newest frame not handed out before, or None (nothing new since the last call)."""
        with self._lock:
            f = self._newest
            if f is None or f.seq <= self._handed_seq:
                return None
            self._handed_seq = f.seq
            return f

    @property
    def alive(self) -> bool:
        """Whether the grabber thread still runs."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop the thread and release the source.

        A grabber still blocked in a read after 2 s (a network stream that went silent: FFmpeg
        waits for its own timeout) keeps the capture and releases it when the read returns:
        releasing it under the read crashes the process (SIGSEGV in FFmpeg, seen when a
        starved machine stalled the camera stream).
        """
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._release_lock:
            if not self._grab_done:
                _LOG.warning("camera source %r: a read is still blocked; the source is released "
                             "when it returns", self.source)
                self._release_by_thread = True
                return
        self._cap.release()

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
