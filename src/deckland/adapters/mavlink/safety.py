"""The safety supervisor: whether deckland may command the vehicle at all, tick by tick.

Rules (issue 9, DESIGN.md "a real flight never arms, takes off or takes control unless told
to; the pilot's mode change always wins"):

* deckland never arms or takes off by itself; it waits (``WAITING``) until the vehicle is armed,
  airborne, hovering and in the companion mode (PX4 OFFBOARD, ArduPilot GUIDED) -- put there by
  the pilot, or by the take-off sequence when ``--arm-and-takeoff`` was given. With PX4 it
  streams zero-velocity set-points while waiting so that the pilot's switch to OFFBOARD is
  accepted.
* ``ENGAGED``: the mission's set-points are sent.
* A mode change away from the companion mode while engaged releases the vehicle at once
  (``RELEASED``, reason logged): not one more set-point is sent. deckland does not re-engage.
* Telemetry loss (no position or heartbeat for ``loss_s``) gives ``HOLDING``: zero velocity;
  after ``release_after_s`` (2 s) of loss, ``RELEASED``: set-points stop and the autopilot's
  own failsafe acts (PX4 leaves OFFBOARD after COM_OF_LOSS_T, ArduPilot hovers after
  GUID_TIMEOUT). Telemetry back within that time resumes the mission.
* Disarming while engaged releases; a rejected command releases (the session then requests
  position hold).
* ``LANDING`` after the mission's touchdown: no set-points, the motors are stopped (forced
  disarm; the dialect's LAND if that is refused); ``DONE`` once disarmed.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

from deckland.adapters.mavlink.dialect import Dialect, FlightMode

_LOG = logging.getLogger(__name__)


class SupervisorState(Enum):
    """What the supervisor allows."""

    WAITING = "waiting"
    TAKING_OFF = "taking_off"
    ENGAGED = "engaged"
    HOLDING = "holding"
    LANDING = "landing"
    RELEASED = "released"
    DONE = "done"

    @property
    def terminal(self) -> bool:
        """Whether deckland will not command again."""
        return self in (SupervisorState.RELEASED, SupervisorState.DONE)


class ReleaseReason(Enum):
    """Why deckland stopped commanding."""

    NONE = "none"
    PILOT_MODE_CHANGE = "pilot_mode_change"
    TELEMETRY_LOST = "telemetry_lost"
    DISARMED = "disarmed"
    COMMAND_REJECTED = "command_rejected"
    STOPPED = "stopped"


class Output(Enum):
    """What the session sends this tick."""

    NOTHING = "nothing"
    ZERO_VELOCITY = "zero_velocity"
    MISSION = "mission"


@dataclass(frozen=True)
class VehicleStatus:
    """The autopilot's state as the telemetry shows it at one tick.

    Attributes:
        t_s: Receive clock, seconds.
        mode: Meaning of the current mode (None before the first heartbeat).
        mode_name: Its name.
        armed: Whether the heartbeat says armed.
        airborne: Whether the vehicle is flying (landed state IN_AIR, or height above 1 m
            when the autopilot does not report a landed state).
        speed_mps: Horizontal + vertical speed from odometry, m/s (NaN if unknown).
        position_age_s: Seconds since the newest position message.
        heartbeat_age_s: Seconds since the newest heartbeat.
    """

    t_s: float
    mode: FlightMode | None
    mode_name: str
    armed: bool
    airborne: bool
    speed_mps: float
    position_age_s: float
    heartbeat_age_s: float


@dataclass(frozen=True)
class SafetyConfig:
    """Supervisor limits.

    Attributes:
        loss_s: No position (or heartbeat) message for this long is telemetry loss, s.
        heartbeat_loss_s: No heartbeat for this long is telemetry loss, s.
        release_after_s: Telemetry loss this long releases the vehicle, s (issue 9: 2 s).
        hover_speed_mps: Engage only below this speed (hovering), m/s.
        landing_timeout_s: After the land command, give up waiting for the disarm after this, s.
    """

    loss_s: float = 0.3
    heartbeat_loss_s: float = 1.5
    release_after_s: float = 2.0
    hover_speed_mps: float = 0.5
    landing_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("loss_s", "heartbeat_loss_s", "release_after_s", "hover_speed_mps",
                     "landing_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")


@dataclass(frozen=True)
class Decision:
    """The supervisor's answer for one tick."""

    state: SupervisorState
    output: Output


class SafetySupervisor:
    """Tick-by-tick decision whether and what deckland may command.

    Args:
        dialect: The autopilot's dialect.
        config: Limits.
        taking_off: Start in ``TAKING_OFF`` (``--arm-and-takeoff``) instead of ``WAITING``.
    """

    def __init__(
        self, dialect: Dialect, config: SafetyConfig | None = None, *, taking_off: bool = False
    ) -> None:
        self.dialect = dialect
        self.config = config if config is not None else SafetyConfig()
        self.state = SupervisorState.TAKING_OFF if taking_off else SupervisorState.WAITING
        self.reason = ReleaseReason.NONE
        self.detail = ""
        self._loss_since_s: float | None = None
        self._landing_since_s: float | None = None
        self.engaged_t_s: float | None = None

    # --- events from the session ------------------------------------------------------------

    def release(self, reason: ReleaseReason, detail: str) -> None:
        """Stop commanding for good (logged once)."""
        if self.state.terminal:
            return
        self.state = SupervisorState.RELEASED
        self.reason = reason
        self.detail = detail
        _LOG.warning("deckland stops commanding: %s (%s)", reason.value, detail)

    def start_landing(self, t_s: float) -> None:
        """The mission commanded touchdown: set-points stop, the motors are stopped."""
        if self.state in (SupervisorState.ENGAGED, SupervisorState.HOLDING):
            self.state = SupervisorState.LANDING
            self._landing_since_s = t_s
            _LOG.info("touchdown: stopping the motors")

    def takeoff_done(self) -> None:
        """The take-off sequence put the vehicle in the companion mode, hovering."""
        if self.state is SupervisorState.TAKING_OFF:
            self.state = SupervisorState.WAITING

    # --- the tick ---------------------------------------------------------------------------

    def step(self, v: VehicleStatus) -> Decision:
        """Decide this tick's output from the vehicle's status."""
        c = self.config
        s = self.state
        if s.terminal:
            return Decision(s, Output.NOTHING)
        lost = v.position_age_s > c.loss_s or v.heartbeat_age_s > c.heartbeat_loss_s
        if s is SupervisorState.LANDING:
            since = self._landing_since_s if self._landing_since_s is not None else v.t_s
            if not v.armed and v.heartbeat_age_s <= c.heartbeat_loss_s:
                self.state = SupervisorState.DONE
                _LOG.info("landed and disarmed")
            elif v.t_s - since > c.landing_timeout_s:
                self.state = SupervisorState.DONE
                _LOG.warning("no disarm %.1f s after the land command", c.landing_timeout_s)
            return Decision(self.state, Output.NOTHING)
        if s is SupervisorState.TAKING_OFF:
            return Decision(s, Output.ZERO_VELOCITY if self.dialect.is_px4 else Output.NOTHING)
        if s is SupervisorState.WAITING:
            if not lost and v.mode is FlightMode.COMPANION and v.armed and v.airborne and (
                math.isfinite(v.speed_mps) and v.speed_mps < c.hover_speed_mps
            ):
                self.state = SupervisorState.ENGAGED
                self.engaged_t_s = v.t_s
                _LOG.info("vehicle hovering in %s: deckland takes over", v.mode_name)
                return Decision(self.state, Output.MISSION)
            out = Output.ZERO_VELOCITY if self.dialect.needs_setpoints_before_switch and (
                not lost) else Output.NOTHING
            return Decision(s, out)
        # ENGAGED or HOLDING
        if v.heartbeat_age_s <= c.heartbeat_loss_s:
            if v.mode is not FlightMode.COMPANION:
                self.release(ReleaseReason.PILOT_MODE_CHANGE, f"mode changed to {v.mode_name}")
                return Decision(self.state, Output.NOTHING)
            if not v.armed:
                self.release(ReleaseReason.DISARMED, "vehicle disarmed")
                return Decision(self.state, Output.NOTHING)
        if lost:
            if self._loss_since_s is None:
                age = v.position_age_s if v.position_age_s > c.loss_s else v.heartbeat_age_s
                self._loss_since_s = v.t_s - age
                _LOG.warning("telemetry lost: commanding zero velocity")
            if v.t_s - self._loss_since_s >= c.release_after_s:
                self.release(
                    ReleaseReason.TELEMETRY_LOST,
                    f"no telemetry for {v.t_s - self._loss_since_s:.1f} s: leaving it to the "
                    "autopilot's failsafe",
                )
                return Decision(self.state, Output.NOTHING)
            self.state = SupervisorState.HOLDING
            return Decision(self.state, Output.ZERO_VELOCITY)
        if self._loss_since_s is not None:
            _LOG.info("telemetry back after %.2f s", v.t_s - self._loss_since_s)
        self._loss_since_s = None
        self.state = SupervisorState.ENGAGED
        return Decision(self.state, Output.MISSION)
