"""Incoming MAVLink messages to the autopilot core, with a COMMAND_ACK for every command.

:class:`MessageHandler` takes decoded pymavlink messages addressed to the vehicle (system 1,
component 1 or broadcast) and returns the replies (COMMAND_ACK, PARAM_VALUE, requested
messages). Messages it does not handle, and malformed set-points, are ignored and counted.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from typing import Any

from deckland.adapters.sim_vehicle import dialect as d
from deckland.adapters.sim_vehicle.autopilot import (
    FORCE_DISARM_MAGIC,
    Autopilot,
    CommandResult,
    EstimatedState,
    Mount,
)
from deckland.adapters.sim_vehicle.link import StreamScheduler
from deckland.adapters.sim_vehicle.telemetry import (
    HOME_AMSL_M,
    MAV_PARAM_TYPE_REAL32,
    VehicleView,
    build_messages,
)

log = logging.getLogger(__name__)

# MAV_CMD numbers
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_MOUNT_CONTROL = 205
CMD_COMPONENT_ARM_DISARM = 400
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000
CMD_DO_GIMBAL_MANAGER_CONFIGURE = 1001
#: Gimbal commands (consumed by the world in --external-autopilot mode).
GIMBAL_COMMANDS = frozenset({CMD_DO_MOUNT_CONTROL, CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                             CMD_DO_GIMBAL_MANAGER_CONFIGURE})
MAV_COMP_ID_GIMBAL = 154

#: Messages whose receipt needs no answer (streams of the companion or a GCS).
_QUIET = frozenset({"HEARTBEAT", "SYSTEM_TIME", "TIMESYNC", "COMMAND_ACK", "PARAM_VALUE",
                    "STATUSTEXT", "PING", "RADIO_STATUS"})


def gimbal_command(mount: Mount, command: int, params: tuple[float, ...]) -> CommandResult:
    """Apply a gimbal command (degrees in, MAVLink pitch positive up) to the mount state."""
    if command == CMD_DO_GIMBAL_MANAGER_CONFIGURE:
        return CommandResult.ACCEPTED
    if command == CMD_DO_GIMBAL_MANAGER_PITCHYAW:
        pitch, yaw = params[0], params[1]
    else:  # DO_MOUNT_CONTROL: param1 pitch, param3 yaw, param7 mount mode
        pitch, yaw = params[0], params[2]
        mode = params[6]
        if math.isfinite(mode) and int(mode) not in (0, 2):
            return CommandResult.UNSUPPORTED
    return mount.point(math.radians(pitch) if math.isfinite(pitch) else pitch,
                       math.radians(yaw) if math.isfinite(yaw) else yaw)


class MessageHandler:
    """Dispatches received messages to the autopilot core.

    Args:
        autopilot: The autopilot core.
        streams: The stream scheduler (SET_MESSAGE_INTERVAL).
        mav: pymavlink ``MAVLink`` object (message encoders).
        view: Returns the vehicle's telemetry view now (for REQUEST_MESSAGE).
        system_id: Our system id.
        component_id: Our component id.
    """

    def __init__(self, autopilot: Autopilot, streams: StreamScheduler, mav: Any,
                 view: Callable[[], VehicleView], system_id: int = 1,
                 component_id: int = 1) -> None:
        self.autopilot = autopilot
        self.streams = streams
        self.mav = mav
        self.view = view
        self.system_id = system_id
        self.component_id = component_id
        self.counters: Counter[str] = Counter()

    def _for_us(self, msg: Any, gimbal: bool = False) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        ok_comp = (0, self.component_id) + ((MAV_COMP_ID_GIMBAL,) if gimbal else ())
        return ts in (0, self.system_id) and tc in ok_comp

    def handle(self, msg: Any, t_s: float, state: EstimatedState) -> list[Any]:
        """Handle one message at world time ``t_s``; returns the replies to send."""
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            is_gimbal = int(msg.command) in GIMBAL_COMMANDS
            if not self._for_us(msg, gimbal=is_gimbal):
                self.counters["not_for_us"] += 1
                return []
            if kind == "COMMAND_LONG":
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                          msg.param6, msg.param7)
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                          float(msg.y), msg.z)
            result, extra = self.command(int(msg.command), tuple(float(p) for p in params),
                                         t_s, state)
            ack = self.mav.command_ack_encode(int(msg.command), result.value, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent())
            if result is not CommandResult.ACCEPTED:
                log.info("command %d %s -> %s", msg.command, params, result.name)
            return [ack, *extra]
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._for_us(msg):
                self.counters["not_for_us"] += 1
                return []
            ok = self.autopilot.setpoint(
                t_s, int(msg.coordinate_frame), int(msg.type_mask),
                (float(msg.vx), float(msg.vy), float(msg.vz)), float(msg.yaw),
                float(msg.yaw_rate), state)
            if not ok:
                self.counters["setpoints_ignored"] += 1
                if self.counters["setpoints_ignored"] in (1, 10, 100, 1000):
                    log.warning("ignored set-point (frame %d, type_mask %d): %d so far",
                                msg.coordinate_frame, msg.type_mask,
                                self.counters["setpoints_ignored"])
            return []
        if kind == "SET_MODE":
            if getattr(msg, "target_system", 0) not in (0, self.system_id):
                self.counters["not_for_us"] += 1
                return []
            main, sub = self.autopilot.spec.split_custom_mode(int(msg.custom_mode))
            self.autopilot.set_mode(t_s, main, sub, state)
            return []
        if kind == "PARAM_REQUEST_READ":
            if not self._for_us(msg):
                return []
            return self._param_read(msg)
        if kind == "PARAM_REQUEST_LIST":
            if not self._for_us(msg):
                return []
            return [self._param_value(name) for name in sorted(self.autopilot.params)]
        if kind == "PARAM_SET":
            if not self._for_us(msg):
                return []
            return self._param_set(msg)
        if kind in _QUIET:
            return []
        self.counters[f"ignored_{kind}"] += 1
        return []

    # ------------------------------------------------------------------ commands
    def command(self, command: int, p: tuple[float, ...], t_s: float, state: EstimatedState
                ) -> tuple[CommandResult, list[Any]]:
        """Execute one command; returns its result and any messages it produces."""
        ap = self.autopilot
        if command == CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or p[0] not in (0.0, 1.0):
                return CommandResult.DENIED, []
            return ap.arm(t_s, p[0] == 1.0, state, force=p[1] == FORCE_DISARM_MAGIC), []
        if command == CMD_NAV_TAKEOFF:
            return ap.takeoff(t_s, p[6], state, home_amsl_m=HOME_AMSL_M), []
        if command == CMD_NAV_LAND:
            return ap.land(t_s, state), []
        if command == CMD_DO_SET_MODE:
            if not all(math.isfinite(x) for x in p[:3]) or not int(p[0]) & 1:
                return CommandResult.DENIED, []
            return ap.set_mode(t_s, int(p[1]), int(p[2]), state), []
        if command == CMD_SET_MESSAGE_INTERVAL:
            msg_id = int(p[0]) if math.isfinite(p[0]) else -1
            if msg_id == d.MSG_ODOMETRY and not ap.spec.supports_odometry:
                return CommandResult.DENIED, []
            ok = self.streams.set_interval(msg_id, p[1], t_s)
            return (CommandResult.ACCEPTED if ok else CommandResult.DENIED), []
        if command in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msg_id = 148 if command == CMD_REQUEST_AUTOPILOT_CAPABILITIES else (
                int(p[0]) if math.isfinite(p[0]) else -1)
            if msg_id == d.MSG_ODOMETRY and not ap.spec.supports_odometry:
                return CommandResult.DENIED, []
            msgs = build_messages(self.mav, msg_id, self.view())
            if not msgs:
                return CommandResult.DENIED, []
            return CommandResult.ACCEPTED, msgs
        if command in GIMBAL_COMMANDS:
            return gimbal_command(ap.mount, command, p), []
        self.counters[f"unsupported_command_{command}"] += 1
        return CommandResult.UNSUPPORTED, []

    # ------------------------------------------------------------------ parameters
    def _param_value(self, name: str) -> Any:
        names = sorted(self.autopilot.params)
        return self.mav.param_value_encode(name.encode("ascii"), self.autopilot.params[name],
                                           MAV_PARAM_TYPE_REAL32, len(names), names.index(name))

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return str(raw).rstrip("\x00")

    def _param_read(self, msg: Any) -> list[Any]:
        names = sorted(self.autopilot.params)
        name = self._param_name(msg.param_id)
        if int(msg.param_index) >= 0:
            if int(msg.param_index) >= len(names):
                return []
            name = names[int(msg.param_index)]
        if name not in self.autopilot.params:
            self.counters["unknown_param"] += 1
            return []
        return [self._param_value(name)]

    def _param_set(self, msg: Any) -> list[Any]:
        name = self._param_name(msg.param_id)
        value = float(msg.param_value)
        if name not in self.autopilot.params:
            self.counters["unknown_param"] += 1
            return []
        if math.isfinite(value) and value >= 0.0:
            self.autopilot.params[name] = value
        return [self._param_value(name)]
