"""Commands to the autopilot: set-points, gimbal, COMMAND_LONG with their acknowledgements.

Set-points are SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with type mask 1479
(velocity and yaw rate only). Every COMMAND_LONG is tracked until its COMMAND_ACK (from the
locked autopilot only: the link drops everyone else's): accepted, rejected (any other result)
or timed out after one retry. Gimbal pitch: MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, or, once an
ArduPilot mount rejects it, MAV_CMD_DO_MOUNT_CONTROL; re-sent when the pitch changes by more
than 0.2 deg (at most 10 Hz) and once a second.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.conversions import NedSetpoint, gimbal_pitch_to_mavlink_deg
from deckland.adapters.mavlink.link import AutopilotLock, MavlinkLink

_LOG = logging.getLogger(__name__)

_CMD_NAMES = {
    ids.MAV_CMD_NAV_LAND: "NAV_LAND", ids.MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    ids.MAV_CMD_DO_SET_MODE: "DO_SET_MODE", ids.MAV_CMD_DO_MOUNT_CONTROL: "DO_MOUNT_CONTROL",
    ids.MAV_CMD_COMPONENT_ARM_DISARM: "COMPONENT_ARM_DISARM",
    ids.MAV_CMD_SET_MESSAGE_INTERVAL: "SET_MESSAGE_INTERVAL",
    ids.MAV_CMD_REQUEST_MESSAGE: "REQUEST_MESSAGE",
    ids.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: "DO_GIMBAL_MANAGER_PITCHYAW",
}


def command_name(command: int) -> str:
    """MAV_CMD name for logs."""
    return _CMD_NAMES.get(int(command), f"MAV_CMD_{int(command)}")


class AckStatus(Enum):
    """Fate of a command."""

    PENDING = "pending"
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    TIMED_OUT = "timed_out"


@dataclass
class PendingCommand:
    """A COMMAND_LONG waiting for its ACK."""

    command: int
    params: tuple[float, ...]
    sent_t_s: float
    critical: bool
    label: str
    attempts: int = 1
    status: AckStatus = AckStatus.PENDING
    result: int = -1


#: Called with a command that was rejected or timed out.
FailureCallback = Callable[[PendingCommand], None]


class Commander:
    """Encodes deckland's commands for the locked autopilot.

    Args:
        link: The open link.
        lock: The autopilot.
        on_failure: Called when a command is not accepted (rejected, or no ACK after a retry).
        ack_timeout_s: Time to wait for an ACK before the retry, s.
        clock: Monotonic clock, s.
    """

    def __init__(
        self,
        link: MavlinkLink,
        lock: AutopilotLock,
        on_failure: FailureCallback,
        *,
        ack_timeout_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.lock = lock
        self.on_failure = on_failure
        self.ack_timeout_s = ack_timeout_s
        self.clock = clock
        self.pending: dict[int, PendingCommand] = {}
        self.history: list[PendingCommand] = []
        self.setpoints_sent = 0
        self.last_setpoint_t_s = -math.inf
        self.use_mount_control = False
        self._gimbal_sent_deg: float | None = None
        self._gimbal_t_s = -math.inf
        self._t0 = clock()

    @property
    def _mav(self) -> Any:
        return self.link.mav

    def _boot_ms(self) -> int:
        return int((self.clock() - self._t0) * 1000.0) & 0xFFFFFFFF

    # --- set-points -------------------------------------------------------------------------

    def send_setpoint(self, sp: NedSetpoint) -> float:
        """Send one velocity + yaw-rate set-point; returns the send time (s).

        Raises:
            ValueError: If a component is not finite (never sent).
        """
        if not sp.is_finite():
            raise ValueError(f"setpoint: non-finite component in {sp}")
        self._mav.set_position_target_local_ned_send(
            self._boot_ms(), self.lock.system, self.lock.component, ids.MAV_FRAME_LOCAL_NED,
            ids.TYPE_MASK_VELOCITY_YAW_RATE, 0.0, 0.0, 0.0,
            sp.vn_mps, sp.ve_mps, sp.vd_mps, 0.0, 0.0, 0.0, 0.0, sp.yaw_rate_radps,
        )
        t = self.clock()
        self.setpoints_sent += 1
        self.last_setpoint_t_s = t
        return t

    # --- COMMAND_LONG -----------------------------------------------------------------------

    def command(self, command: int, params: tuple[float, ...], *, critical: bool = True,
                label: str = "") -> PendingCommand:
        """Send a COMMAND_LONG and track its ACK (a newer one of the same id replaces it)."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        pc = PendingCommand(int(command), p[:7], self.clock(), critical, label or command_name(
            command))
        self._send_long(pc, confirmation=0)
        old = self.pending.get(pc.command)
        if old is not None and old.status is AckStatus.PENDING:
            old.status = AckStatus.TIMED_OUT  # superseded; not a failure
        self.pending[pc.command] = pc
        self.history.append(pc)
        return pc

    def _send_long(self, pc: PendingCommand, confirmation: int) -> None:
        self._mav.command_long_send(
            self.lock.system, self.lock.component, pc.command, confirmation, *pc.params
        )

    def handle_ack(self, msg: Any) -> PendingCommand | None:
        """Match a COMMAND_ACK from the autopilot to its command."""
        pc = self.pending.get(int(msg.command))
        if pc is None or pc.status is not AckStatus.PENDING:
            return None
        result = int(msg.result)
        if result == ids.MAV_RESULT_IN_PROGRESS:
            pc.sent_t_s = self.clock()
            return pc
        pc.result = result
        if result == ids.MAV_RESULT_ACCEPTED:
            pc.status = AckStatus.ACCEPTED
            _LOG.debug("%s accepted", pc.label)
        else:
            pc.status = AckStatus.REJECTED
            _LOG.warning("%s rejected by the autopilot (MAV_RESULT %d)", pc.label, result)
            self._failed(pc)
        return pc

    def check_timeouts(self) -> None:
        """Retry once, then fail, commands whose ACK did not come."""
        now = self.clock()
        for pc in list(self.pending.values()):
            if pc.status is not AckStatus.PENDING or now - pc.sent_t_s < self.ack_timeout_s:
                continue
            if pc.attempts < 2:
                pc.attempts += 1
                pc.sent_t_s = now
                self._send_long(pc, confirmation=1)
            else:
                pc.status = AckStatus.TIMED_OUT
                _LOG.warning("%s: no COMMAND_ACK after %d tries", pc.label, pc.attempts)
                self._failed(pc)

    def _failed(self, pc: PendingCommand) -> None:
        if pc.command == ids.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW and not self.use_mount_control:
            _LOG.info("gimbal manager unavailable: using MAV_CMD_DO_MOUNT_CONTROL")
            self.use_mount_control = True
            self._gimbal_sent_deg = None
            return
        self.on_failure(pc)

    # --- gimbal -----------------------------------------------------------------------------

    def send_gimbal_if_due(self, pitch_rad: float, now_s: float) -> bool:
        """Gimbal pitch (deckland: positive down) when it changed or once a second."""
        if not math.isfinite(pitch_rad):
            return False
        deg = gimbal_pitch_to_mavlink_deg(pitch_rad)
        dt = now_s - self._gimbal_t_s
        changed = self._gimbal_sent_deg is None or abs(deg - self._gimbal_sent_deg) > 0.2
        if not ((changed and dt >= 0.1) or dt >= 1.0):
            return False
        self._gimbal_sent_deg = deg
        self._gimbal_t_s = now_s
        if self.use_mount_control:
            mode = float(ids.MAV_MOUNT_MODE_MAVLINK_TARGETING)
            self.command(ids.MAV_CMD_DO_MOUNT_CONTROL, (deg, 0.0, 0.0, 0.0, 0.0, 0.0, mode),
                         label="gimbal (DO_MOUNT_CONTROL)")
        else:
            flags = float(ids.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | ids.GIMBAL_MANAGER_FLAGS_PITCH_LOCK)
            self.command(ids.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                         (deg, 0.0, math.nan, math.nan, flags, 0.0, 0.0),
                         label="gimbal (DO_GIMBAL_MANAGER_PITCHYAW)")
        return True

    # --- requests ---------------------------------------------------------------------------

    def request_interval(self, message_id: int, rate_hz: float, *, critical: bool = False) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one message at ``rate_hz``."""
        self.command(ids.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), 1e6 / rate_hz),
                     critical=critical, label=f"SET_MESSAGE_INTERVAL({message_id})")

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ of one parameter by name."""
        self._mav.param_request_read_send(
            self.lock.system, self.lock.component, name.encode("ascii"), -1
        )
