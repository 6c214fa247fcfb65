"""``--external-autopilot``: the world around a SITL autopilot's vehicle, as a MAVLink proxy.

A PX4 or ArduPilot software-in-the-loop autopilot flies its own physics; this proxy sits between
it and the companion. It

* locks onto the autopilot's first HEARTBEAT (system, component, PX4 or ArduPilot), asks it for
  LOCAL_POSITION_NED, ATTITUDE and its SITL's true state (ArduPilot SIM_STATE, PX4
  HIL_STATE_QUATERNION) at 50 Hz and writes the true pose into the world (truck, deck, camera,
  lasers, gimbal; no UAV physics of its own), tied to the autopilot's local frame by
  :class:`~.truth.TruthAnchor`; the estimate (LOCAL_POSITION_NED + ATTITUDE) places the UAV only
  until then, or if the autopilot sends no truth (the picture then carries the estimator's
  noise);
* forwards every message both ways, except what the world itself provides: gimbal
  commands (DO_GIMBAL_MANAGER_PITCHYAW, DO_MOUNT_CONTROL, ...) and SET_MESSAGE_INTERVAL /
  REQUEST_MESSAGE for DISTANCE_SENSOR, GIMBAL_DEVICE_ATTITUDE_STATUS and MOUNT_STATUS are
  consumed and acknowledged here, under the autopilot's ids;
* injects the world's DISTANCE_SENSOR and gimbal status under the autopilot's (system,
  component) ids and on its boot clock, as an autopilot does with its own rangefinders and
  mount;
* re-packs the autopilot's own messages (same ids and fields) so that they and the injected
  ones form one sequence-number stream, signed when ``--signing-key`` is given; the
  companion's messages reach the autopilot as they came;
* from the touchdown on the deck on, reports the vehicle riding on the deck in its pose
  messages (the SITL's physics knows no deck; see :meth:`ExternalAutopilotProxy._riding_deck`);
* starts the truck when the autopilot first reports OFFBOARD (PX4) / GUIDED (ArduPilot), armed
  and airborne, not climbing (the take-off's climb does not count).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from deckland.adapters.sim_vehicle import dialect as d
from deckland.adapters.sim_vehicle.autopilot import CommandResult
from deckland.adapters.sim_vehicle.handler import (
    CMD_REQUEST_MESSAGE,
    CMD_SET_MESSAGE_INTERVAL,
    GIMBAL_COMMANDS,
    gimbal_command,
)
from deckland.adapters.sim_vehicle.link import MavlinkLink, StreamScheduler
from deckland.adapters.sim_vehicle.server import (
    LINGER_S,
    ClockOptions,
    truth_state,
    vehicle_view,
)
from deckland.adapters.sim_vehicle.telemetry import (
    TruthState,
    VehicleView,
    build_messages,
    quaternion_from_matrix,
)
from deckland.adapters.sim_vehicle.truth import TruthAnchor, decode_truth
from deckland.adapters.sim_vehicle.world import EndReason, VehicleWorld
from deckland.frames import rot_x, rot_y, rot_z

log = logging.getLogger(__name__)

#: Our own ids toward the external autopilot (a second onboard computer).
PROXY_COMPONENT_ID = 192
#: Pose streams requested from the external autopilot, Hz.
POSE_RATE_HZ = 50.0
#: Messages the world provides (consumed, never forwarded to the autopilot).
WORLD_STREAMS = frozenset({d.MSG_DISTANCE_SENSOR, d.MSG_GIMBAL_DEVICE_ATTITUDE_STATUS,
                           d.MSG_MOUNT_STATUS})
#: The SITLs' true-state messages (consumed here: the truth stays in the world).
TRUTH_MESSAGES = frozenset({d.MSG_SIM_STATE, d.MSG_HIL_STATE_QUATERNION})
#: How many times the truth stream is asked for before flying on the estimate alone.
TRUTH_REQUESTS = 5
_MAV_TYPE_GCS = 6
_MAV_TYPE_ONBOARD = 18
_MAV_AUTOPILOT_INVALID = 8


def write_pose(msg: Any, state: TruthState) -> bool:
    """Overwrite the pose fields of a LOCAL_POSITION_NED, ATTITUDE or ODOMETRY message.

    Args:
        msg: A pymavlink message (changed in place; its time stamp is kept).
        state: The pose to report (local NED, FRD body; ODOMETRY's velocity in body FRD).

    Returns:
        Whether ``msg`` is one of those three types.
    """
    kind = msg.get_type()
    n, e, dn = state.position_ned_m
    vn, ve, vd = state.velocity_ned_mps
    r, p, y = state.rpy_ned_rad
    if kind == "LOCAL_POSITION_NED":
        msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz = n, e, dn, vn, ve, vd
    elif kind == "ATTITUDE":
        msg.roll, msg.pitch, msg.yaw = r, p, y
        msg.rollspeed = msg.pitchspeed = 0.0
        msg.yawspeed = state.yaw_rate_ned_radps
    elif kind == "ODOMETRY":
        R = rot_z(y) @ rot_y(p) @ rot_x(r)
        v_b = R.T @ np.array([vn, ve, vd])
        msg.x, msg.y, msg.z = n, e, dn
        msg.q = list(quaternion_from_matrix(R))
        msg.vx, msg.vy, msg.vz = (float(v) for v in v_b)
    else:
        return False
    return True


class ExternalAutopilotProxy:
    """Proxy between the companion link and an external autopilot, providing the world.

    Args:
        world: A world without an autopilot core (``VehicleWorld(..., None)``).
        companion: Link to the companion (``--mavlink``).
        autopilot_url: pymavlink connection string of the external autopilot.
        clock: Wall-clock mapping and duration.
        connect_timeout_s: Keep trying to reach the autopilot this long (it may start later), s.
    """

    def __init__(self, world: VehicleWorld, companion: MavlinkLink, autopilot_url: str,
                 clock: ClockOptions, connect_timeout_s: float = 30.0) -> None:
        self.world = world
        self.companion = companion
        self.autopilot = self._open(autopilot_url, connect_timeout_s)
        self.clock = clock
        self.ap_ids: tuple[int, int] | None = None
        self.spec: d.DialectSpec | None = None
        self.streams = StreamScheduler({}, set(WORLD_STREAMS))
        self.counters: Counter[str] = Counter()
        self._pos: Any = None
        self._att: Any = None
        self._requested_t = -math.inf
        self._truth_requests = 0
        self.anchor = TruthAnchor()
        self._ap_boot: tuple[float, float] | None = None  # (boot s, wall s) last seen
        self.wall_time_s = 0.0

    def _view(self) -> VehicleView:
        """The world's sensors, stamped with the autopilot's boot clock (as its own are)."""
        view = vehicle_view(self.world, None)
        if self._ap_boot is None:
            return view
        boot_s, wall_s = self._ap_boot
        now_boot = boot_s + (time.monotonic() - wall_s) * self.clock.speedup
        return dataclasses.replace(view, t_boot_s=max(0.0, now_boot))

    @staticmethod
    def _open(url: str, timeout_s: float) -> MavlinkLink:
        t_end = time.monotonic() + timeout_s
        while True:
            try:
                return MavlinkLink(url, source_system=1, source_component=PROXY_COMPONENT_ID)
            except ValueError as exc:
                if time.monotonic() >= t_end:
                    raise ValueError(
                        str(exc).replace("--mavlink", "--external-autopilot")) from None
                time.sleep(0.5)

    # ------------------------------------------------------------------ autopilot side
    def _lock(self, msg: Any) -> None:
        if (msg.get_type() != "HEARTBEAT" or msg.type in (_MAV_TYPE_GCS, _MAV_TYPE_ONBOARD)
                or msg.autopilot == _MAV_AUTOPILOT_INVALID):
            return
        self.ap_ids = (msg.get_srcSystem(), msg.get_srcComponent())
        self.spec = d.PX4 if msg.autopilot == d.MAV_AUTOPILOT_PX4 else d.ARDUPILOT
        self.streams = StreamScheduler(
            {k: v for k, v in self.spec.default_streams_hz.items() if k in WORLD_STREAMS},
            set(WORLD_STREAMS) - ({d.MSG_MOUNT_STATUS} if self.spec is d.PX4 else set()))
        self.companion.mav.srcSystem, self.companion.mav.srcComponent = self.ap_ids
        log.info("external autopilot: system %d component %d (%s)", *self.ap_ids,
                 self.spec.dialect.value)

    def _request_pose(self, t_wall: float) -> None:
        if self.ap_ids is None or self.spec is None or t_wall - self._requested_t < 2.0:
            return
        want = [m for m, seen in ((d.MSG_LOCAL_POSITION_NED, self._pos),
                                  (d.MSG_ATTITUDE, self._att)) if seen is None]
        truth_seen = self.counters["truth_messages"] > 0
        if not truth_seen and self._truth_requests < TRUTH_REQUESTS:
            want.append(self.spec.truth_message)
            self._truth_requests += 1
            if self._truth_requests == TRUTH_REQUESTS:
                log.warning("the external autopilot sends no SIM_STATE/HIL_STATE_QUATERNION: "
                            "the world follows its estimate (LOCAL_POSITION_NED, ATTITUDE)")
        if not want:
            return
        self._requested_t = t_wall
        for msg_id in want:
            self.autopilot.send(self.autopilot.mav.command_long_encode(
                self.ap_ids[0], self.ap_ids[1], CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                1e6 / POSE_RATE_HZ, 0, 0, 0, 0, 0))

    def _from_autopilot(self, msg: Any) -> None:
        if self.ap_ids is None:
            self._lock(msg)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src != self.ap_ids:
            self.companion.forward_raw(msg)
            return
        kind = msg.get_type()
        if hasattr(msg, "time_boot_ms"):
            self._ap_boot = (float(msg.time_boot_ms) / 1000.0, time.monotonic())
        if msg.get_msgId() in TRUTH_MESSAGES:
            self._truth(msg)
            return  # the truth stays in the world
        if kind == "LOCAL_POSITION_NED":
            self._pos = msg
        elif kind == "ATTITUDE":
            self._att = msg
            if self._pos is not None and not self.anchor.ready:
                p, a = self._pos, self._att
                self.world.set_external_pose((p.x, p.y, p.z), (p.vx, p.vy, p.vz), a.roll,
                                             a.pitch, a.yaw)
        elif kind == "HEARTBEAT":
            self._maybe_start_truck(msg)
        elif kind == "COMMAND_ACK" and (
                getattr(msg, "target_component", 0) == PROXY_COMPONENT_ID):
            return  # the answer to our own stream request
        if self.world.sim.attached is not None:
            self._riding_deck(msg)
        # re-packed under the autopilot's ids: one sequence-number stream (and signature) with
        # the injected sensor messages, as if the autopilot had sent them all
        self.companion.send(msg)

    def _riding_deck(self, msg: Any) -> None:
        """After touchdown on the world's deck, report the vehicle riding on the deck.

        The SITL's physics knows no truck: its vehicle would sink through the deck towards its
        ground (1.5 m lower, reached at about 4 m/s, which it takes for a crash and disarms), so
        the companion would never see the descent stop on the deck (its contact cue) and the
        flight would end in a race between that crash and the companion's motors-off. From the
        contact on, the pose messages carry the world's state of the vehicle (on the deck, moving
        with it), as the autopilot's estimator would report it had its physics known the deck.
        """
        if write_pose(msg, truth_state(self.world)):
            self.counters["deck_pose_messages"] += 1

    def _truth(self, msg: Any) -> None:
        """Place the world's UAV at the SITL's true state (once anchored to the local frame)."""
        fix = decode_truth(msg)
        if fix is None or not fix.is_finite():
            self.counters["truth_bad_values"] += 1
            return
        self.counters["truth_messages"] += 1
        if not self.anchor.ready:
            p = self._pos
            if p is None:
                return
            if not self.anchor.add(fix, (float(p.x), float(p.y), float(p.z)),
                                   math.hypot(float(p.vx), float(p.vy), float(p.vz))):
                return
            log.info("world placed at the autopilot's true state (%s), local offset %s m",
                     msg.get_type(), tuple(round(x, 3) for x in self.anchor.offset_ned_m or ()))
        self.world.set_external_pose(self.anchor.local_ned_m(fix), fix.velocity_ned_mps,
                                     *fix.rpy_ned_rad)

    def _maybe_start_truck(self, hb: Any) -> None:
        if self.spec is None or self._pos is None:
            return
        armed = bool(hb.base_mode & 128)
        main, _ = self.spec.split_custom_mode(int(hb.custom_mode))
        flown = main == (6 if self.spec is d.PX4 else 4)
        airborne = -float(self._pos.z) > self.world.rest_z_m + 0.5
        climbing = abs(float(self._pos.vz)) > 0.3  # ArduPilot takes off inside GUIDED
        if armed and flown and airborne and not climbing:
            self.world.start_truck()

    # ------------------------------------------------------------------ companion side
    def _from_companion(self, msg: Any, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG" and self.ap_ids is not None:
            cmd = int(msg.command)
            consumed, result = self._world_command(cmd, msg, t_s)
            if consumed:
                self.companion.send(self.companion.mav.command_ack_encode(
                    cmd, result.value, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
                return
        self.autopilot.forward_raw(msg)

    def _world_command(self, cmd: int, msg: Any, t_s: float) -> tuple[bool, CommandResult]:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
             msg.param7)
        if cmd in GIMBAL_COMMANDS:
            return True, gimbal_command(self.world.mount, cmd, tuple(float(x) for x in p))
        if cmd == CMD_SET_MESSAGE_INTERVAL and math.isfinite(p[0]) and int(p[0]) in (
                WORLD_STREAMS):
            ok = self.streams.set_interval(int(p[0]), float(p[1]), t_s)
            return True, CommandResult.ACCEPTED if ok else CommandResult.DENIED
        if cmd == CMD_REQUEST_MESSAGE and math.isfinite(p[0]) and int(p[0]) in WORLD_STREAMS:
            for m in build_messages(self.companion.mav, int(p[0]),
                                    self._view()):
                self.companion.send(m)
            return True, CommandResult.ACCEPTED
        return False, CommandResult.ACCEPTED

    # ------------------------------------------------------------------ loop
    def run(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Proxy until the flight ends (touchdown or crash), the duration, or stop."""
        wall0 = time.monotonic()
        k = self.clock.speedup
        end_wall: float | None = None
        world = self.world
        while should_stop is None or not should_stop():
            now = time.monotonic()
            now_w = (now - wall0) * k
            target = now_w if self.clock.duration_s is None else min(now_w,
                                                                     self.clock.duration_s)
            for m in self.autopilot.receive():
                self._from_autopilot(m)
            self._request_pose(now)
            for m in self.companion.receive():
                self._from_companion(m, world.t_s)
            if world.end is None:
                world.advance_to(target)
                if self.clock.duration_s is not None and world.t_s >= self.clock.duration_s:
                    world.stop(EndReason.DURATION)
            if self.ap_ids is not None:
                due = self.streams.due(now_w)
                if due:
                    view = self._view()
                    for msg_id in due:
                        for m in build_messages(self.companion.mav, msg_id, view):
                            self.companion.send(m)
            if world.end is not None:
                end_wall = now if end_wall is None else end_wall
                if now - end_wall >= LINGER_S:
                    break
            time.sleep(0.004)
        if world.end is None:
            world.stop(EndReason.DURATION)
        self.wall_time_s = time.monotonic() - wall0

    def close(self) -> None:
        """Close the link to the external autopilot."""
        self.autopilot.close()

    def extra_report(self) -> dict[str, Any]:
        """Counters for the log."""
        c: Counter[str] = Counter(self.companion.counters)
        c.update({f"autopilot_{k}": v for k, v in self.autopilot.counters.items()})
        c.update(self.counters)
        return {"counters": dict(c), "events": [],
                "autopilot_ids": list(self.ap_ids) if self.ap_ids else None}
