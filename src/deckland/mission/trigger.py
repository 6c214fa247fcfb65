"""The passing-vehicle trigger: Algorithm 1 of Keipour et al. (Sensors 2022), hardened.

Algorithm 1 fires when the range of any of the three downward lasers (down, left, right, the
order of :data:`deckland.messages.LASER_NAMES`) drops by more than ``thr`` between consecutive
readings: the vehicle's top (the deck at 1.5 m) is ``thr`` or more closer than the road. A
real laser also returns single spurious short ranges (dust, a bird, multipath) and dropouts
(no return: NaN), so here, per laser:

* the *baseline* is the median of the last ``baseline_readings`` accepted (not-low) readings,
  so one spike can neither fire the trigger nor corrupt the reference;
* a reading is *low* when it is more than ``drop_m`` below the baseline; the trigger fires when
  ``confirm_readings`` consecutive valid readings are low (``confirm_readings = 1`` with a
  one-reading baseline is exactly Algorithm 1);
* NaN/inf/non-positive ranges are dropouts: they neither count nor reset the low streak, but a
  dropout gap longer than ``max_gap_s`` resets the streak;
* readings are taken once per new laser time stamp; a stamp going backwards is ignored (by more
  than ``max_gap_s``: the laser's state restarts).

The camera trigger fires after ``confirm_detections`` consecutive frames with a confident deck
detection, the last of them *verified* (``DeckDetection.verified``: the deck pattern seen, not
only a ring that a small or border-cut look-alike could also give); the earlier ones may be
unverified (the deck entering the view across the image border).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from deckland._validate import positive_float, positive_int
from deckland.messages import LASER_NAMES, DeckDetection

__all__ = ["CameraTrigger", "LaserDropTrigger", "LaserTriggerConfig", "LaserTriggerEvent"]

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class LaserTriggerConfig:
    """Parameters of the hardened Algorithm 1.

    Attributes:
        drop_m: Range drop that means "vehicle below", metres (below the deck's height).
        confirm_readings: Consecutive low readings needed to fire.
        baseline_readings: Accepted readings whose median is the baseline.
        min_baseline_readings: Readings needed before the trigger can fire.
        max_gap_s: A dropout longer than this resets the low streak, seconds.
    """

    drop_m: float = 1.0
    confirm_readings: int = 3
    baseline_readings: int = 5
    min_baseline_readings: int = 3
    max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        positive_float(self.drop_m, "drop_m")
        positive_int(self.confirm_readings, "confirm_readings")
        positive_int(self.baseline_readings, "baseline_readings")
        positive_int(self.min_baseline_readings, "min_baseline_readings")
        if self.min_baseline_readings > self.baseline_readings:
            raise ValueError(
                f"min_baseline_readings: must be <= baseline_readings ({self.baseline_readings}),"
                f" got {self.min_baseline_readings}"
            )
        positive_float(self.max_gap_s, "max_gap_s")


@dataclass(frozen=True)
class LaserTriggerEvent:
    """The trigger fired.

    Attributes:
        laser_index: Which laser (index into :data:`deckland.messages.LASER_NAMES`).
        t_s: Time stamp of the confirming reading, seconds.
        baseline_m: Baseline range before the drop, metres.
        range_m: The confirming reading, metres.
    """

    laser_index: int
    t_s: float
    baseline_m: float
    range_m: float

    @property
    def laser_name(self) -> str:
        """Name of the laser that fired."""
        return LASER_NAMES[self.laser_index]


class _LaserChannel:
    def __init__(self, config: LaserTriggerConfig) -> None:
        self.config = config
        self.baseline: deque[float] = deque(maxlen=config.baseline_readings)
        self.streak = 0
        self.last_valid_t_s = -math.inf

    def reset(self) -> None:
        self.baseline.clear()
        self.streak = 0
        self.last_valid_t_s = -math.inf

    def feed(self, r: float, t_s: float) -> float | None:
        """Returns the baseline when this reading confirms a drop, else None."""
        if not (math.isfinite(r) and r > 0.0):
            if t_s - self.last_valid_t_s > self.config.max_gap_s:
                self.streak = 0
            return None
        if t_s - self.last_valid_t_s > self.config.max_gap_s:
            self.streak = 0
        self.last_valid_t_s = t_s
        if len(self.baseline) < self.config.min_baseline_readings:
            self.baseline.append(r)
            return None
        base = float(np.median(np.asarray(self.baseline)))
        if base - r > self.config.drop_m:
            self.streak += 1
            if self.streak >= self.config.confirm_readings:
                return base
            return None
        self.streak = 0
        self.baseline.append(r)
        return None


class LaserDropTrigger:
    """Hardened Algorithm 1 over the three lasers (see the module docstring).

    Args:
        config: Trigger parameters.
    """

    def __init__(self, config: LaserTriggerConfig) -> None:
        self.config = config
        self._channels = [_LaserChannel(config) for _ in LASER_NAMES]
        self._last_t_s = -math.inf

    def reset(self) -> None:
        """Forget every reading (call when starting to wait for the vehicle)."""
        for ch in self._channels:
            ch.reset()
        self._last_t_s = -math.inf

    def update(self, ranges_m: object, t_s: float) -> LaserTriggerEvent | None:
        """Feed one set of readings; returns an event when the trigger fires.

        Args:
            ranges_m: (3,) ranges of the down, left and right lasers, metres (NaN = no return).
            t_s: Time stamp of the readings, seconds; a repeated or older stamp is ignored.

        Returns:
            The event of the first laser (in :data:`LASER_NAMES` order) that confirmed a drop,
            or None.
        """
        try:
            t = float(t_s)
        except (TypeError, ValueError):
            return None
        if not math.isfinite(t):
            return None
        if t <= self._last_t_s:
            if t < self._last_t_s - self.config.max_gap_s:
                _LOG.warning("laser time went back %.3f s: trigger restarted", self._last_t_s - t)
                self.reset()
            else:
                return None
        try:
            r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            return None
        if r.shape != (len(LASER_NAMES),):
            return None
        self._last_t_s = t
        event: LaserTriggerEvent | None = None
        for i, ch in enumerate(self._channels):
            base = ch.feed(float(r[i]), t)
            if base is not None and event is None:
                event = LaserTriggerEvent(i, t, base, float(r[i]))
        return event


class CameraTrigger:
    """Fires after ``confirm_detections`` consecutive confident detections, the last verified.

    Args:
        confirm_detections: Consecutive detections needed.
        min_confidence: Detections below this confidence count as misses.
        require_verified: The confirming (last) detection must be verified
            (``DeckDetection.verified``); unverified ones (too small or cut by the border for
            the pattern to be checked, or failing it) extend the streak but never fire it.
    """

    def __init__(
        self,
        confirm_detections: int = 2,
        min_confidence: float = 0.5,
        require_verified: bool = True,
    ) -> None:
        self.confirm_detections = positive_int(confirm_detections, "confirm_detections")
        self.min_confidence = float(min_confidence)
        self.require_verified = bool(require_verified)
        self._streak = 0

    def reset(self) -> None:
        """Forget the streak."""
        self._streak = 0

    def update(self, detection: DeckDetection | None) -> bool:
        """Feed the result of one *frame* (call only when a frame arrived); True when firing."""
        if detection is None or not detection.confidence >= self.min_confidence:
            self._streak = 0
            return False
        self._streak += 1
        if self.require_verified and not detection.verified:
            return False
        return self._streak >= self.confirm_detections
