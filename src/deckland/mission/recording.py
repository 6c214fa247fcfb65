"""A deck-tracker wrapper that keeps every detection it returns (logs, overlays, metrics).

The simulated trials (:mod:`deckland.eval.trial`) and the companion flights
(:mod:`deckland.adapters.fly_connect`) both wrap the mission's tracker in it, so the first
detection time and the logged detections are computed one way for both.
"""

from __future__ import annotations

import numpy as np

from deckland.messages import DeckDetection
from deckland.mission.controller import DeckTrackerLike

__all__ = ["RecordingTracker"]


class RecordingTracker:
    """Wraps a deck tracker and records every detection it returns.

    Subclasses may override :meth:`before_update` and :meth:`after_update` (no-ops here), for
    example to charge the tracker's time to a profiling stage.

    Attributes:
        inner: The wrapped tracker.
        detections: Every detection returned so far, in order (kept across :meth:`reset`).
    """

    def __init__(self, inner: DeckTrackerLike) -> None:
        self.inner = inner
        self.detections: list[DeckDetection] = []

    def before_update(self) -> None:
        """Called just before the wrapped tracker runs."""

    def after_update(self) -> None:
        """Called just after the wrapped tracker returns."""

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Run the wrapped tracker and record its answer.

        Args:
            image: The camera frame, as the wrapped tracker takes it.
            t_s: The frame's exposure time, seconds.

        Returns:
            The wrapped tracker's detection, or None.
        """
        self.before_update()
        det = self.inner.update(image, t_s)
        self.after_update()
        if det is not None:
            self.detections.append(det)
        return det

    @property
    def pending(self) -> bool:
        """Whether the wrapped tracker's last None meant "no result yet" (a busy detector)."""
        return bool(getattr(self.inner, "pending", False))

    def reset(self) -> None:
        """Reset the wrapped tracker (recorded detections are kept)."""
        self.inner.reset()
