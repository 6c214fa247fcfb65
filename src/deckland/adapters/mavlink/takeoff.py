"""``--arm-and-takeoff``: arm, climb and hand over in the companion mode (only when asked).

PX4: ARM -> NAV_TAKEOFF (NaN: its MIS_TAKEOFF_ALT) -> wait airborne at that height -> stream
zero set-points for ``stream_before_switch_s`` -> DO_SET_MODE OFFBOARD.
ArduPilot: DO_SET_MODE GUIDED -> ARM -> NAV_TAKEOFF to the hover height -> wait at that height.
A vehicle already armed and airborne skips straight to the mode switch.
"""

from __future__ import annotations

import logging
from enum import Enum

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.commander import AckStatus, Commander, PendingCommand
from deckland.adapters.mavlink.dialect import Dialect, FlightMode
from deckland.adapters.mavlink.safety import VehicleStatus

_LOG = logging.getLogger(__name__)


class TakeoffStep(Enum):
    """Where the sequence is."""

    START = "start"
    SET_GUIDED = "set_guided"
    ARM = "arm"
    TAKEOFF = "takeoff"
    CLIMB = "climb"
    STREAM = "stream"
    SET_OFFBOARD = "set_offboard"
    DONE = "done"


class TakeoffSequence:
    """Issues the take-off commands one after the other, each after the previous ACK.

    Args:
        dialect: Autopilot dialect.
        commander: Sends the commands.
        height_m: Take-off height (ArduPilot; PX4 uses its own default), m.
        stream_before_switch_s: Set-points streamed before OFFBOARD is requested (PX4), s.
    """

    def __init__(self, dialect: Dialect, commander: Commander, height_m: float,
                 stream_before_switch_s: float = 1.0) -> None:
        self.dialect = dialect
        self.commander = commander
        self.height_m = height_m
        self.stream_s = stream_before_switch_s
        self.step_ = TakeoffStep.START
        self._pending: PendingCommand | None = None
        self._since_s = 0.0

    def _send(self, command: int, params: tuple[float, ...], step: TakeoffStep, t: float,
              label: str) -> None:
        self._pending = self.commander.command(command, params, label=label)
        self.step_ = step
        self._since_s = t

    def _acked(self) -> bool:
        return self._pending is not None and self._pending.status is AckStatus.ACCEPTED

    def step(self, v: VehicleStatus, height_m: float) -> bool:
        """Advance; returns True once the vehicle hovers in the companion mode."""
        t = v.t_s
        s = self.step_
        mode_p = self.dialect.companion_mode_params()
        target = self.dialect.takeoff_height_m(self.height_m)
        if s is TakeoffStep.START:
            if v.armed and v.airborne:
                _LOG.info("already airborne: switching to the companion mode")
                self.step_, self._since_s = TakeoffStep.STREAM, t
            elif self.dialect.is_px4:
                self._send(ids.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), TakeoffStep.ARM, t, "ARM")
            else:
                self._send(ids.MAV_CMD_DO_SET_MODE, mode_p, TakeoffStep.SET_GUIDED, t,
                           "DO_SET_MODE GUIDED")
        elif s is TakeoffStep.SET_GUIDED and self._acked():
            self._send(ids.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), TakeoffStep.ARM, t, "ARM")
        elif s is TakeoffStep.ARM and self._acked():
            self._send(ids.MAV_CMD_NAV_TAKEOFF, self.dialect.takeoff_params(self.height_m),
                       TakeoffStep.TAKEOFF, t, "NAV_TAKEOFF")
        elif s is TakeoffStep.TAKEOFF and self._acked():
            self.step_, self._since_s = TakeoffStep.CLIMB, t
        elif s is TakeoffStep.CLIMB:
            if v.airborne and height_m >= 0.9 * target and v.speed_mps < 0.5:
                self.step_, self._since_s = TakeoffStep.STREAM, t
        elif s is TakeoffStep.STREAM:
            if not self.dialect.is_px4 and v.mode is FlightMode.COMPANION:
                self.step_ = TakeoffStep.DONE
            elif t - self._since_s >= self.stream_s:
                self._send(ids.MAV_CMD_DO_SET_MODE, mode_p, TakeoffStep.SET_OFFBOARD, t,
                           "DO_SET_MODE companion")
        elif s is TakeoffStep.SET_OFFBOARD and self._acked() and (
            v.mode is FlightMode.COMPANION
        ):
            self.step_ = TakeoffStep.DONE
        return self.step_ is TakeoffStep.DONE
