"""Per-tick CPU time of each stage of the closed loop (render, detect, mission, physics, ...).

A :class:`StageTimer` is injected into :func:`deckland.sim.runner.run_simulation` (and, for the
split between the deck tracker and the rest of the mission, into the composition root that
wraps the tracker): at each boundary the code calls :meth:`StageTimer.lap` with the stage that
just ran, which charges the time since the previous lap to it. At every control tick the runner
calls :meth:`StageTimer.end_tick`, which closes one row: the time each stage took since the
previous tick (the physics steps before the tick, the frame rendered for it, the controller's
update, the tick's record). Without a timer the loop does no timing at all.

The clock is ``time.thread_time`` by default (CPU time of the calling thread, seconds).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from enum import Enum


class Stage(Enum):
    """Parts of one control tick, as :class:`StageTimer` charges them."""

    RENDER = "render"  # the camera frame (renderer, motion blur, noise)
    SENSORS = "sensors"  # odometry, lasers, gimbal readings, delay lines, the Observation
    DETECT = "detect"  # the deck tracker (detector and tracking), inside the controller
    MISSION = "mission"  # the rest of the controller's update
    PHYSICS = "physics"  # truck, wind, multirotor, gimbal, contact, between two ticks
    LOGGING = "logging"  # the tick's TickRecord and the mission's telemetry record


#: Stages in table order.
STAGES: tuple[Stage, ...] = tuple(Stage)


class StageTimer:
    """Charges elapsed CPU time to stages and keeps one row per control tick.

    Args:
        clock: Seconds from any origin (default ``time.thread_time``).

    Attributes:
        ticks: One row per closed tick: seconds per stage (every stage present).
    """

    def __init__(self, clock: Callable[[], float] = time.thread_time) -> None:
        self._clock = clock
        self._last = clock()
        self._acc = dict.fromkeys(STAGES, 0.0)
        self.ticks: list[dict[Stage, float]] = []

    def restart(self) -> None:
        """Start charging from now (the time before is charged to nothing)."""
        self._last = self._clock()

    def lap(self, stage: Stage) -> None:
        """Charge the time since the previous lap (or restart) to ``stage``."""
        now = self._clock()
        self._acc[stage] += now - self._last
        self._last = now

    def end_tick(self) -> None:
        """Close the current tick's row and start the next one."""
        self.ticks.append(self._acc)
        self._acc = dict.fromkeys(STAGES, 0.0)

    def totals_s(self) -> dict[Stage, float]:
        """Seconds per stage over all closed ticks."""
        return {s: sum(row[s] for row in self.ticks) for s in STAGES}
