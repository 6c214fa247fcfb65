"""The simulated vehicle's loop: MAVLink in, world stepped on the wall clock, telemetry out.

:class:`SimVehicleServer` runs one flight: it drains the link, hands each message to the
:class:`~.handler.MessageHandler`, advances the :class:`~.world.VehicleWorld` to the wall clock
times the speed-up, sends the streams that are due, and sleeps until the next thing is due
(or a message arrives). It ends when the world's flight ends (landed, crashed), when the
duration elapses, or when :meth:`request_stop` is called (SIGTERM/SIGINT in the command).
"""

from __future__ import annotations

import logging
import math
import select
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from deckland.adapters.sim_vehicle import dialect as d
from deckland.adapters.sim_vehicle.autopilot import Autopilot
from deckland.adapters.sim_vehicle.handler import MessageHandler
from deckland.adapters.sim_vehicle.link import MavlinkLink, StreamScheduler
from deckland.adapters.sim_vehicle.telemetry import (
    BUILDABLE,
    TruthState,
    VehicleView,
    build_messages,
)
from deckland.adapters.sim_vehicle.world import EndReason, VehicleWorld
from deckland.frames import enu_flu_to_ned_frd, rotation_from_rpy, rpy_from_rotation

log = logging.getLogger(__name__)

#: After the flight ends the vehicle keeps talking this long (wall seconds) before exiting,
#: so that its peers see the final state (disarmed, landed).
LINGER_S = 1.5
#: Longest sleep between loop iterations, seconds (bounds the reaction to a message).
MAX_SLEEP_S = 0.01
#: The world is stepped (catching up) at least this often, world seconds; messages wake the
#: loop at once.
WAKE_PERIOD_S = 0.02


@dataclass(frozen=True)
class ClockOptions:
    """How the loop maps wall time to world time.

    Attributes:
        speedup: World seconds per wall second (> 0).
        duration_s: End the flight after this much world time (None: no limit).
    """

    speedup: float = 1.0
    duration_s: float | None = None


def truth_state(world: VehicleWorld) -> TruthState:
    """The simulator's true state of the world's vehicle in local NED (SIM_STATE's content)."""
    uav = world.sim.uav
    rpy = rpy_from_rotation(enu_flu_to_ned_frd(uav.w_R_b()))
    return TruthState((float(uav.p[1]), float(uav.p[0]), float(-uav.p[2])),
                      (float(uav.v[1]), float(uav.v[0]), float(-uav.v[2])),
                      (float(rpy[0]), float(rpy[1]), float(rpy[2])), float(-uav.yaw_rate))


def vehicle_view(world: VehicleWorld, autopilot: Autopilot | None) -> VehicleView:
    """The telemetry view of the world's vehicle (its odometry estimate, lasers, gimbal).

    The simulator's truth rides along for SIM_STATE / HIL_STATE_QUATERNION (the SITL messages
    an ``--external-autopilot`` world is placed by); the estimate is what every other message
    reports.
    """
    st = world.estimated_state()
    o = world.odometry
    assert o is not None
    R_ned = enu_flu_to_ned_frd(rotation_from_rpy(o.roll_rad, o.pitch_rad, o.yaw_rad))
    rpy = rpy_from_rotation(R_ned)
    lc = world.config.lasers
    if autopilot is not None:
        armed, custom, landed = (autopilot.armed, autopilot.custom_mode,
                                 autopilot.landed_state(st).value)
        ap_id = autopilot.spec.autopilot_id
    else:
        armed, custom, landed, ap_id = False, 0, 0, 0
    return VehicleView(
        world.t_s, ap_id, armed, custom, landed, st.position_ned_m, st.velocity_ned_mps,
        rpy, -world.sim.uav.yaw_rate, world.lasers_m.copy(), lc.min_range_m, lc.max_range_m,
        lc.tilt_rad, world.gimbal_pitch_up_rad(), world.mount.yaw_rad, truth_state(world))


def wait_readable(link: MavlinkLink, timeout_s: float) -> None:
    """Sleep up to ``timeout_s``, waking early when the link has data."""
    if timeout_s <= 0.0:
        return
    fd = getattr(link.conn, "fd", None)
    if isinstance(fd, int) and fd >= 0:
        try:
            select.select([fd], [], [], timeout_s)
            return
        except (OSError, ValueError):
            pass
    time.sleep(timeout_s)


class SimVehicleServer:
    """One flight of the simulated vehicle over one MAVLink link.

    Args:
        world: The world (with its autopilot core).
        autopilot: The autopilot core (the same object as ``world.autopilot``).
        link: The MAVLink link to the companion.
        clock: Wall-clock mapping and duration.
    """

    def __init__(self, world: VehicleWorld, autopilot: Autopilot, link: MavlinkLink,
                 clock: ClockOptions) -> None:
        if not (math.isfinite(clock.speedup) and clock.speedup > 0):
            raise ValueError(f"--speedup: must be a positive number, got {clock.speedup}")
        self.world = world
        self.autopilot = autopilot
        self.link = link
        self.clock = clock
        avail = set(BUILDABLE) - {148}
        if not autopilot.spec.supports_odometry:
            avail.discard(d.MSG_ODOMETRY)
        # each SITL streams its own truth message (ArduPilot SIM_STATE, PX4
        # HIL_STATE_QUATERNION), and only when asked
        avail -= {d.MSG_SIM_STATE, d.MSG_HIL_STATE_QUATERNION} - {autopilot.spec.truth_message}
        self.streams = StreamScheduler(autopilot.spec.default_streams_hz, avail)
        self.handler = MessageHandler(autopilot, self.streams, link.mav, self.view)
        self._stop = False
        self.wall_time_s = 0.0
        self.loop_overruns = 0

    def view(self) -> VehicleView:
        """The vehicle's telemetry view now."""
        return vehicle_view(self.world, self.autopilot)

    def request_stop(self) -> None:
        """End the flight at the next loop iteration (safe from a signal handler)."""
        self._stop = True

    def counters(self) -> dict[str, int]:
        """Everything ignored, dropped or rejected, by kind."""
        c: Counter[str] = Counter(self.link.counters)
        c.update(self.handler.counters)
        c.update(self.link.signing_counts())
        c["setpoints_accepted"] = self.autopilot.setpoints_accepted
        c["loop_overruns"] = self.loop_overruns
        return dict(c)

    def _send_due(self, t_s: float) -> None:
        due = self.streams.due(t_s)
        if not due:
            return
        view = self.view()
        for msg_id in due:
            for m in build_messages(self.link.mav, msg_id, view):
                self.link.send(m)

    def run(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Fly until the flight ends (then linger briefly), the duration elapses, or stop.

        Args:
            should_stop: Polled every iteration; True ends the flight (e.g. after SIGTERM).
        """
        wall0 = time.monotonic()
        k = self.clock.speedup
        end_wall: float | None = None
        world = self.world
        while not self._stop:
            if should_stop is not None and should_stop():
                break
            now = time.monotonic()
            now_w = (now - wall0) * k
            target = now_w
            if self.clock.duration_s is not None:
                target = min(target, self.clock.duration_s)
            msgs = self.link.receive()
            if msgs:
                state = world.estimated_state()
                for m in msgs:
                    for reply in self.handler.handle(m, world.t_s, state):
                        self.link.send(reply)
            if world.end is None:
                behind = target - world.t_s
                if behind > 0.5:
                    self.loop_overruns += 1
                world.advance_to(target)
                if (self.clock.duration_s is not None
                        and world.t_s >= self.clock.duration_s - 1e-9):
                    world.stop(EndReason.DURATION)
            self._send_due(now_w)
            if world.end is not None:
                if end_wall is None:
                    end_wall = now
                    log.info("flight ended (%s) at t=%.2f s", world.end.value, world.t_s)
                if now - end_wall >= LINGER_S:
                    break
            nxt_world = min(self.streams.next_due_s(), world.t_s + WAKE_PERIOD_S
                            if world.end is None else math.inf)
            sleep = (nxt_world - (time.monotonic() - wall0) * k) / k
            wait_readable(self.link, min(MAX_SLEEP_S, max(0.0, sleep)))
        if world.end is None:
            world.stop(EndReason.DURATION)
        self.wall_time_s = time.monotonic() - wall0

    def extra_report(self) -> dict[str, Any]:
        """Counters and autopilot events for the log."""
        return {"counters": self.counters(), "events": self.autopilot.events}
