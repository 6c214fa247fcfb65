"""The real-time loop: the mission flown through the autopilot on the wall clock.

Each control tick (at the mission's control rate, phase-locked to the autopilot's position
stream so that the newest telemetry goes out as a command without waiting: the tick runs at
the first position/attitude message after its deadline, or ``trigger_grace_s`` later if none
comes; set-points therefore never fall below ``1 / (period + grace)``, 17 Hz at 30 Hz):

1. read every waiting message (stamped at receipt), route ACKs and parameters;
2. the :class:`.safety.SafetySupervisor` decides: nothing, zero velocity, or the mission;
3. if the mission flies: build the :class:`~deckland.messages.Observation` (newest camera frame
   paired with the gimbal angles at its capture time), run the mission, convert its heading-
   frame command to a LOCAL_NED set-point with the current yaw, send it and the gimbal pitch;
   the mission's ``motors_off`` forces the disarm (the dialect's LAND as the fallback);
4. record one log row.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol

import numpy as np

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.commander import Commander, PendingCommand
from deckland.adapters.mavlink.conversions import ZERO_SETPOINT, heading_command_to_ned
from deckland.adapters.mavlink.link import AutopilotLock, MavlinkLink, Received
from deckland.adapters.mavlink.safety import (
    Output,
    ReleaseReason,
    SafetyConfig,
    SafetySupervisor,
    SupervisorState,
    VehicleStatus,
)
from deckland.adapters.mavlink.takeoff import TakeoffSequence
from deckland.adapters.mavlink.telemetry import (
    POSITION_TYPES,
    TelemetryConfig,
    TelemetryState,
)
from deckland.messages import LASER_NAMES, CameraFrame, Command, Observation

_LOG = logging.getLogger(__name__)


class PilotLike(Protocol):
    """The mission behind :class:`deckland.mission.controller.MissionPilot`'s protocol."""

    def update(self, observation: Observation) -> Command:
        """One control tick."""
        ...


class FrameSourceLike(Protocol):
    """A camera: the newest frame not handed out before, or None."""

    def newest(self) -> Any:
        """``CapturedFrame``-like (``image``, ``t_s``, ``seq``) or None."""
        ...


class SessionOutcome(Enum):
    """How a companion flight ended (the ``outcome`` JSON key)."""

    LANDED = "landed"
    ABORTED = "aborted"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class SessionConfig:
    """Loop parameters.

    Attributes:
        control_hz: Mission control rate (set-points at this rate), Hz.
        duration_s: Stop after this long (None: until landed or released), s.
        arm_and_takeoff: Arm and take off (only then does deckland ever arm).
        takeoff_height_m: Take-off height for ArduPilot (PX4 uses MIS_TAKEOFF_ALT), m.
        trigger_grace_s: Longest wait past a tick's deadline for a position message, s.
        position_rate_hz: Requested rate of position/attitude/odometry, Hz.
        sensor_rate_hz: Requested rate of distance sensors and gimbal status, Hz.
        status_rate_hz: Requested rate of EXTENDED_SYS_STATE, Hz.
    """

    control_hz: float = 30.0
    duration_s: float | None = None
    arm_and_takeoff: bool = False
    takeoff_height_m: float = 5.0
    trigger_grace_s: float = 0.025
    position_rate_hz: float = 50.0
    sensor_rate_hz: float = 30.0
    status_rate_hz: float = 4.0

    def __post_init__(self) -> None:
        if not (isinstance(self.control_hz, int | float) and 10.0 <= self.control_hz <= 200.0):
            raise ValueError(f"control_hz: must be in [10, 200] Hz, got {self.control_hz!r}")
        if self.duration_s is not None and not (
            isinstance(self.duration_s, int | float) and math.isfinite(self.duration_s)
            and self.duration_s > 0
        ):
            raise ValueError(f"duration_s: must be a positive number, got {self.duration_s!r}")
        if 1.0 / self.control_hz + self.trigger_grace_s > 0.1:
            raise ValueError("trigger_grace_s: period + grace must stay below 0.1 s (>= 10 Hz)")


@dataclass
class SessionResult:
    """What a companion flight produced."""

    outcome: SessionOutcome
    reason: ReleaseReason
    detail: str
    records: list[dict[str, Any]]
    touchdown_t_s: float | None
    disarm_observed: bool
    wall_time_s: float
    params: dict[str, float] = field(default_factory=dict)
    link_counters: dict[str, int] = field(default_factory=dict)
    telemetry_counters: dict[str, int] = field(default_factory=dict)
    rejected_commands: list[str] = field(default_factory=list)


#: How long an airborne check accepts odometry height when no landed state is reported, m.
_AIRBORNE_HEIGHT_M = 1.0


class FlightSession:
    """The mission flying a MAVLink vehicle.

    Args:
        link: Open link, locked onto the autopilot.
        lock: The autopilot.
        pilot: The mission (``update(observation) -> Command``).
        camera: Frame source, or None (no camera: the mission never sees the deck).
        config: Loop parameters.
        safety: Supervisor limits.
        telemetry: Telemetry decoder parameters.
        initial: Messages received while waiting for the heartbeat.
        clock: The session clock (the link's and the camera's), seconds.
    """

    def __init__(
        self,
        link: MavlinkLink,
        lock: AutopilotLock,
        pilot: PilotLike,
        *,
        camera: FrameSourceLike | None = None,
        config: SessionConfig | None = None,
        safety: SafetyConfig | None = None,
        telemetry: TelemetryConfig | None = None,
        initial: list[Received] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.lock = lock
        self.dialect = lock.dialect
        self.pilot = pilot
        self.camera = camera
        self.config = config if config is not None else SessionConfig()
        self.clock = clock
        self.telemetry = TelemetryState(self.dialect, telemetry)
        self.supervisor = SafetySupervisor(
            self.dialect, safety, taking_off=self.config.arm_and_takeoff
        )
        self.commander = Commander(link, lock, self._on_command_failure, clock=clock)
        self.takeoff = (
            TakeoffSequence(self.dialect, self.commander, self.config.takeoff_height_m)
            if self.config.arm_and_takeoff else None
        )
        self.records: list[dict[str, Any]] = []
        self.params: dict[str, float] = {}
        self.rejected: list[str] = []
        self.touchdown_t_s: float | None = None
        self.disarm_observed = False
        self._land_fallback_used = False
        self._last_rx_s = -math.inf
        self._last_yaw: float | None = None
        self._frame_seq = 0
        self._t_start = clock()
        for r in initial or []:
            self._route(r)

    # --- set-up -----------------------------------------------------------------------------

    def request_streams(self) -> None:
        """Ask for the telemetry (ArduPilot streams nothing until asked) and the timeout."""
        c = self.config
        cmd = self.commander
        cmd.request_interval(ids.MSG_LOCAL_POSITION_NED, c.position_rate_hz)
        cmd.request_interval(ids.MSG_ATTITUDE, c.position_rate_hz)
        if self.dialect.streams_odometry:
            cmd.request_interval(ids.MSG_ODOMETRY, c.position_rate_hz)
        cmd.request_interval(ids.MSG_DISTANCE_SENSOR, c.sensor_rate_hz)
        cmd.request_interval(ids.MSG_GIMBAL_DEVICE_ATTITUDE_STATUS, c.sensor_rate_hz)
        if not self.dialect.is_px4:
            cmd.request_interval(ids.MSG_MOUNT_STATUS, c.sensor_rate_hz)
        cmd.request_interval(ids.MSG_EXTENDED_SYS_STATE, c.status_rate_hz)
        cmd.request_param(self.dialect.setpoint_timeout_param)

    # --- routing ----------------------------------------------------------------------------

    def _route(self, r: Received) -> bool:
        """Hand one message on; True if it completes a tick's odometry."""
        self._last_rx_s = r.t_s
        mtype = r.msg.get_type()
        if mtype == "COMMAND_ACK":
            self.commander.handle_ack(r.msg)
            return False
        if mtype == "PARAM_VALUE":
            self._param(r.msg)
            return False
        return self.telemetry.ingest(r) and mtype in POSITION_TYPES

    def _param(self, msg: Any) -> None:
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = str(name).rstrip("\x00")
        value = float(msg.param_value)
        if name in self.params and self.params[name] == value:
            return
        self.params[name] = value
        if name == "GUID_TIMEOUT":
            if value > 0.5:
                _LOG.warning(
                    "GUID_TIMEOUT = %.1f s: if deckland stops, ArduPilot flies the last velocity "
                    "that long (e.g. %.0f m at 4 m/s); set it to 0.5 s or less", value, 4 * value,
                )
            else:
                _LOG.info("GUID_TIMEOUT = %.2f s", value)
        elif name == "COM_OF_LOSS_T":
            _LOG.info("COM_OF_LOSS_T = %.2f s (PX4 leaves OFFBOARD after that)", value)

    def _on_command_failure(self, pc: PendingCommand) -> None:
        self.rejected.append(f"{pc.label}: {pc.status.value} (MAV_RESULT {pc.result})")
        if pc.label == "force disarm" and not self._land_fallback_used:
            self._land_fallback_used = True
            if self.dialect.is_px4:
                self.commander.command(ids.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan, math.nan,
                                                              math.nan, math.nan),
                                       label="NAV_LAND")
            else:
                self.commander.command(ids.MAV_CMD_DO_SET_MODE, self.dialect.land_mode_params(),
                                       label="DO_SET_MODE LAND")
            return
        if not pc.critical:
            _LOG.info("%s not accepted (MAV_RESULT %d): continuing", pc.label, pc.result)
            return
        was_commanding = self.supervisor.state in (
            SupervisorState.ENGAGED, SupervisorState.HOLDING, SupervisorState.TAKING_OFF
        )
        self.supervisor.release(
            ReleaseReason.COMMAND_REJECTED,
            f"{pc.label} {pc.status.value} (MAV_RESULT {pc.result}): mission aborted",
        )
        if was_commanding:
            self._request_hold()

    def _request_hold(self) -> None:
        self.commander.command(ids.MAV_CMD_DO_SET_MODE, self.dialect.hold_mode_params(),
                               critical=False, label="DO_SET_MODE hold")

    # --- the tick ---------------------------------------------------------------------------

    def _status(self, now: float) -> VehicleStatus:
        tel = self.telemetry
        odom = tel.odometry(now)
        speed = float(np.linalg.norm(odom.velocity_w_mps)) if odom is not None else math.nan
        if tel.landed_state != ids.MAV_LANDED_STATE_UNDEFINED:
            airborne = tel.landed_state in (ids.MAV_LANDED_STATE_IN_AIR,
                                            ids.MAV_LANDED_STATE_LANDING)
        else:
            airborne = odom is not None and float(odom.position_w_m[2]) > _AIRBORNE_HEIGHT_M
        mode = tel.mode
        return VehicleStatus(
            t_s=now, mode=mode.kind if mode else None, mode_name=mode.name if mode else "unknown",
            armed=tel.armed, airborne=airborne, speed_mps=speed,
            position_age_s=tel.position_age_s(now), heartbeat_age_s=now - tel.heartbeat_t_s,
        )

    def _frame(self, now: float) -> CameraFrame | None:
        if self.camera is None:
            return None
        f = self.camera.newest()
        if f is None:
            return None
        self._frame_seq += 1
        return CameraFrame(f.image, float(f.t_s), self.telemetry.gimbal_at(float(f.t_s), now),
                           int(f.seq))

    def tick(self) -> bool:
        """One control tick (messages already read); False once the flight is over."""
        now = self.clock()
        self.commander.check_timeouts()
        status = self._status(now)
        if self.takeoff is not None and self.supervisor.state is SupervisorState.TAKING_OFF:
            odom = self.telemetry.odometry(now)
            h = float(odom.position_w_m[2]) if odom is not None else math.nan
            if self.takeoff.step(status, h):
                self.supervisor.takeoff_done()
        was_armed = status.armed
        decision = self.supervisor.step(status)
        if self.supervisor.state is SupervisorState.DONE and not was_armed:
            self.disarm_observed = True
        frame = self._frame(now)
        obs = self.telemetry.observation(now, frame)
        if obs.odometry is not None:
            self._last_yaw = float(obs.odometry.yaw_rad)
        row: dict[str, Any] = {
            "t_s": now - self._t_start,
            "supervisor_state": decision.state.value,
            "supervisor_output": decision.output.value,
            "autopilot_mode": status.mode_name,
            "autopilot_armed": status.armed,
            "autopilot_landed_state": self.telemetry.landed_state,
        }
        cmd: Command | None = None
        sp = None
        if decision.output is Output.MISSION:
            try:
                cmd = self.pilot.update(obs)
            except Exception:  # the mission must never take the link down with it
                _LOG.exception("mission update failed: zero velocity")
                cmd = None
            if cmd is not None and cmd.velocity.motors_off:
                self.supervisor.start_landing(now)
                self.touchdown_t_s = now
                self._land()
            elif cmd is not None and self._last_yaw is not None:
                sp = heading_command_to_ned(cmd.velocity, self._last_yaw)
            else:
                sp = ZERO_SETPOINT
        elif decision.output is Output.ZERO_VELOCITY:
            sp = ZERO_SETPOINT
        latency_ms = math.nan
        if sp is not None and sp.is_finite():
            sent = self.commander.send_setpoint(sp)
            latency_ms = (sent - self._last_rx_s) * 1000.0
        if cmd is not None and not cmd.velocity.motors_off:
            self.commander.send_gimbal_if_due(cmd.gimbal.pitch_rad, now)
        self._record(row, obs, cmd, sp, latency_ms)
        return not self.supervisor.state.terminal

    def _land(self) -> None:
        """Motors off on the deck: a forced disarm (the mission's ``motors_off``).

        Both dialects: the autopilot's own LAND (PX4 AUTO.LAND, ArduPilot LAND) holds the
        vehicle over the *ground* while it descends, so on a moving deck it drags the vehicle off
        (measured: a crash in 1 of 5 PX4 flights on sim-vehicle with NAV_LAND). LAND is the
        fallback when the disarm is refused.
        """
        self.commander.command(ids.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ids.FORCE_DISARM_MAGIC),
                               label="force disarm")

    def _record(self, row: dict[str, Any], obs: Observation, cmd: Command | None, sp: Any,
                latency_ms: float) -> None:
        od = obs.odometry
        row["odom_valid"] = od is not None
        for i, axis in enumerate("xyz"):
            row[f"odom_{axis}_m"] = float(od.position_w_m[i]) if od is not None else math.nan
            row[f"odom_v{axis}_mps"] = float(od.velocity_w_mps[i]) if od is not None else math.nan
        row["odom_yaw_rad"] = float(od.yaw_rad) if od is not None else math.nan
        for i, name in enumerate(LASER_NAMES):
            row[f"laser_{name}_m"] = float(obs.laser_ranges_m[i])
        row["laser_t_s"] = obs.laser_t_s - self._t_start
        row["frame_arrived"] = obs.frame is not None
        row["frame_seq"] = obs.frame.seq if obs.frame is not None else -1
        row["frame_t_s"] = obs.frame.t_s - self._t_start if obs.frame is not None else math.nan
        row["obs_gimbal_pitch_rad"] = float(obs.gimbal.pitch_rad)
        v = cmd.velocity if cmd is not None else None
        row["cmd_vx_mps"] = v.vx_mps if v else math.nan
        row["cmd_vy_mps"] = v.vy_mps if v else math.nan
        row["cmd_vz_mps"] = v.vz_mps if v else math.nan
        row["cmd_yaw_rate_radps"] = v.yaw_rate_radps if v else math.nan
        row["cmd_motors_off"] = bool(v.motors_off) if v else False
        row["cmd_gimbal_pitch_rad"] = cmd.gimbal.pitch_rad if cmd is not None else math.nan
        row["sp_sent"] = sp is not None
        row["sp_vn_mps"] = sp.vn_mps if sp is not None else math.nan
        row["sp_ve_mps"] = sp.ve_mps if sp is not None else math.nan
        row["sp_vd_mps"] = sp.vd_mps if sp is not None else math.nan
        row["sp_yaw_rate_radps"] = sp.yaw_rate_radps if sp is not None else math.nan
        row["latency_ms"] = latency_ms
        mission = getattr(self.pilot, "mission", None)
        tel = getattr(mission, "telemetry", None) if cmd is not None else None
        if tel is not None:
            row.update(tel.as_record())
        row.update(self.link.counters.as_dict())
        row.update(self.telemetry.counters.as_dict())
        self.records.append(row)

    # --- the loop ---------------------------------------------------------------------------

    def _pump(self) -> bool:
        """Read what is waiting; True if a position/attitude message came."""
        trig = False
        for r in self.link.poll():
            trig = self._route(r) or trig
        return trig

    def run(self, stop: Callable[[], bool] | None = None) -> SessionResult:
        """Fly until landed, released, ``duration_s`` or ``stop()``."""
        c = self.config
        period = 1.0 / c.control_hz
        wall0 = time.perf_counter()
        self.request_streams()
        deadline = self.clock() + period
        end = None if c.duration_s is None else self.clock() + c.duration_s
        while True:
            fired = False
            while True:
                now = self.clock()
                self.link.send_heartbeat_if_due(now)
                if now >= deadline and (fired or now >= deadline + c.trigger_grace_s):
                    break
                wait = deadline - now if now < deadline else deadline + c.trigger_grace_s - now
                self.link.wait_readable(max(0.0, min(wait, 0.05)))
                trig = self._pump()
                if trig and self.clock() >= deadline:
                    fired = True
            self._pump()  # the rest of the burst that fired the tick
            if not self.tick():
                break
            now = self.clock()
            deadline += period
            if deadline < now - period:
                deadline = now + period
            if (end is not None and now >= end) or (stop is not None and stop()):
                if self.supervisor.state in (SupervisorState.ENGAGED, SupervisorState.HOLDING):
                    _LOG.info("time is up: handing the vehicle to position hold")
                    self._request_hold()
                    self.supervisor.release(ReleaseReason.STOPPED, "duration elapsed")
                break
        return self._result(time.perf_counter() - wall0)

    def _result(self, wall_s: float) -> SessionResult:
        sup = self.supervisor
        if self.touchdown_t_s is not None and sup.state is SupervisorState.DONE and (
            self.disarm_observed
        ):
            outcome = SessionOutcome.LANDED
        elif sup.state is SupervisorState.RELEASED and sup.reason is not ReleaseReason.STOPPED:
            outcome = SessionOutcome.ABORTED
        else:
            mission = getattr(self.pilot, "mission", None)
            state = getattr(getattr(mission, "state", None), "value", "")
            outcome = SessionOutcome.ABORTED if state == "failed" else SessionOutcome.TIMEOUT
        return SessionResult(
            outcome=outcome, reason=sup.reason, detail=sup.detail, records=self.records,
            touchdown_t_s=None if self.touchdown_t_s is None else (
                self.touchdown_t_s - self._t_start),
            disarm_observed=self.disarm_observed, wall_time_s=wall_s, params=dict(self.params),
            link_counters=self.link.counters.as_dict(),
            telemetry_counters=self.telemetry.counters.as_dict(),
            rejected_commands=list(self.rejected),
        )
