"""Command multiplexer: which control law drives the vehicle in which mission state.

The mux is generic in the state type (``control`` may not import ``mission``): the mission passes
its table ``state -> CommandSource`` once, then per tick the candidate commands it computed.
A missing candidate for the selected source falls back to hover (zero velocity), so the mux
never invents a command.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Generic, TypeVar

import numpy as np

from deckland._validate import FloatArray

__all__ = ["CommandCandidates", "CommandMux", "CommandSource"]

S = TypeVar("S", bound=Hashable)


class CommandSource(Enum):
    """Control laws that can drive the vehicle."""

    HOVER = "hover"
    TRACKER = "tracker"
    IBVS = "ibvs"
    BLIND = "blind"
    TOUCHDOWN = "touchdown"
    MOTORS_OFF = "motors_off"


@dataclass(frozen=True)
class CommandCandidates:
    """Raw (4,) heading-frame commands ``[vx, vy, vz, yaw_rate]`` computed this tick, or None."""

    tracker: FloatArray | None = None
    ibvs: FloatArray | None = None
    blind: FloatArray | None = None
    touchdown: FloatArray | None = None


class CommandMux(Generic[S]):
    """Selects the command of the source assigned to the current state.

    Args:
        table: Source for every state; a state missing from the table selects HOVER.
    """

    def __init__(self, table: Mapping[S, CommandSource]) -> None:
        self.table: dict[S, CommandSource] = dict(table)

    def source(self, state: S) -> CommandSource:
        """The source assigned to ``state``."""
        return self.table.get(state, CommandSource.HOVER)

    def select(self, state: S, candidates: CommandCandidates) -> tuple[CommandSource, FloatArray]:
        """``(source, raw command)`` for ``state``; hover (zeros) if that source has no command.

        The command is raw (not yet saturated): pass it through
        :class:`deckland.control.limits.CommandLimiter`.
        """
        src = self.source(state)
        chosen: FloatArray | None
        if src is CommandSource.TRACKER:
            chosen = candidates.tracker
        elif src is CommandSource.IBVS:
            chosen = candidates.ibvs
        elif src is CommandSource.BLIND:
            chosen = candidates.blind
        elif src is CommandSource.TOUCHDOWN:
            chosen = candidates.touchdown
        else:
            chosen = None
        if chosen is None:
            return src, np.zeros(4)
        return src, np.asarray(chosen, dtype=np.float64)
