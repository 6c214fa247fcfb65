"""The simulated autopilot's core: arming, modes, take-off, hold, LAND and set-points (pure).

No sockets and no clock: every call takes the time ``t_s`` (seconds, the world's clock) and the
vehicle's estimated state, so tests drive it with fake time. Frames are the autopilot's: local
NED position and velocity (metres, m/s), NED yaw (0 north, clockwise) and NED yaw rate
(positive clockwise seen from above). :meth:`Autopilot.update` returns the velocity the vehicle's
velocity loop should fly, still in NED; :mod:`.world` turns it into the simulator's command.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

from deckland.adapters.sim_vehicle.dialect import Dialect, DialectSpec, FlightMode

log = logging.getLogger(__name__)

#: SET_POSITION_TARGET_LOCAL_NED type masks the vehicle follows.
MASK_VELOCITY_YAW_RATE = 1479  # velocity + yaw rate (the contract's mask)
MASK_VELOCITY_YAW = 2503  # velocity + yaw angle (e.g. MAVSDK's set_velocity_ned)
MASK_VELOCITY = 3527  # velocity only, yaw ignored

#: MAV_FRAME values accepted for velocity set-points.
FRAME_LOCAL_NED = 1
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 12

#: Magic param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm (ArduPilot and PX4).
FORCE_DISARM_MAGIC = 21196.0


class CommandResult(Enum):
    """COMMAND_ACK results (values are MAV_RESULT's)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(Enum):
    """EXTENDED_SYS_STATE landed state (values are MAV_LANDED_STATE's)."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class EstimatedState:
    """What the autopilot's estimator knows (local NED).

    Attributes:
        position_ned_m: (north, east, down) position, metres.
        velocity_ned_mps: (north, east, down) velocity, m/s.
        yaw_ned_rad: Heading, radians (0 north, clockwise).
        on_ground: The vehicle rests on the ground or on the deck (its land detector's input).
        usable: False once the vehicle has crashed (it cannot fly again).
    """

    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    yaw_ned_rad: float
    on_ground: bool
    usable: bool = True


@dataclass(frozen=True)
class VelocityDemand:
    """What the autopilot asks its velocity loop to fly (local NED).

    Attributes:
        velocity_ned_mps: (north, east, down) velocity, m/s.
        yaw_rate_ned_radps: Yaw rate, rad/s (positive clockwise seen from above).
        motors_off: Disarmed: no thrust.
    """

    velocity_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate_ned_radps: float = 0.0
    motors_off: bool = True


@dataclass(frozen=True)
class _Setpoint:
    t_s: float
    velocity_ned_mps: tuple[float, float, float]
    yaw_rate_ned_radps: float | None  # None: yaw target below (or hold yaw)
    yaw_ned_rad: float | None
    face_travel: bool


#: Position-hold and yaw gains of the simulated position controller.
HOLD_GAIN_PER_S = 1.0
HOLD_VERTICAL_GAIN_PER_S = 1.5
HOLD_MAX_SPEED_MPS = 3.0
YAW_GAIN_PER_S = 2.0
#: Speed below which a braking vehicle starts holding its position, m/s.
BRAKE_DONE_MPS = 0.3
#: Take-off is done within this distance of the target altitude, metres.
TAKEOFF_TOLERANCE_M = 0.15
#: Deceleration planned when arriving at the take-off altitude, m/s^2.
TAKEOFF_DECEL_MPS2 = 0.5


class Mount:
    """The camera mount's commanded angles (MAVLink convention: pitch positive up), radians.

    Args:
        pitch_up_rad: Initial pitch (default straight down).
    """

    def __init__(self, pitch_up_rad: float = -math.pi / 2.0) -> None:
        self.pitch_up_rad = pitch_up_rad
        self.yaw_rad = 0.0

    def point(self, pitch_up_rad: float, yaw_rad: float) -> CommandResult:
        """Set pitch (clamped to [-90, +30] deg) and yaw; NaN keeps an angle unchanged."""
        if math.isnan(pitch_up_rad) and math.isnan(yaw_rad):
            return CommandResult.DENIED
        if math.isinf(pitch_up_rad) or math.isinf(yaw_rad):
            return CommandResult.DENIED
        if math.isfinite(pitch_up_rad):
            self.pitch_up_rad = max(-math.pi / 2.0, min(math.pi / 6.0, pitch_up_rad))
        if math.isfinite(yaw_rad):
            self.yaw_rad = math.remainder(yaw_rad, 2.0 * math.pi)
        return CommandResult.ACCEPTED


class Autopilot:
    """Mode, arming and set-point state machine of one dialect.

    Args:
        spec: The dialect's behaviour.
        armed: Start armed (``--start hovering``).
        mode: Initial flight mode.
        hold_position_ned_m: Initial hold position when starting in ``HOLD``.
    """

    def __init__(self, spec: DialectSpec, *, armed: bool = False,
                 mode: FlightMode = FlightMode.MANUAL,
                 hold_position_ned_m: tuple[float, float, float] | None = None) -> None:
        self.spec = spec
        self.armed = armed
        self.mode = mode
        self.requested_custom_mode: int | None = None
        self.params: dict[str, float] = {spec.timeout_param: spec.setpoint_timeout_s}
        if spec.takeoff_alt_param:
            self.params[spec.takeoff_alt_param] = spec.default_takeoff_alt_m
        self._hold: tuple[float, float, float] | None = hold_position_ned_m
        self._braking = False
        self._hold_yaw: float | None = None
        self._takeoff_alt_m: float | None = None  # target height above home, metres
        self._setpoint: _Setpoint | None = None
        self._stream_start_t: float | None = None
        self._last_sp_t = -math.inf
        self._ground_since: float | None = None
        self._landed_t: float | None = None
        self._armed_t = -math.inf
        self._airborne = armed  # armed at start = hovering
        self._land_done = False
        self.offboard_entries = 0
        self.setpoints_accepted = 0
        self.setpoints_rejected = 0
        self.mount = Mount()
        self.events: list[tuple[float, str]] = []

    # ------------------------------------------------------------------ state for telemetry
    @property
    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode`` of the current mode."""
        return self.spec.custom_mode(self.mode, self.requested_custom_mode)

    @property
    def airborne(self) -> bool:
        """The vehicle is flying (left the ground since the last landing)."""
        return self._airborne

    def taking_off(self) -> bool:
        """A take-off climb is in progress."""
        return self._takeoff_alt_m is not None

    def landed_state(self, state: EstimatedState) -> LandedState:
        """EXTENDED_SYS_STATE's landed state."""
        if self.taking_off():
            return LandedState.TAKEOFF
        if not self._airborne or (state.on_ground and not self.armed):
            return LandedState.ON_GROUND
        if self.mode is FlightMode.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def controlled_externally(self) -> bool:
        """In OFFBOARD/GUIDED, airborne and not taking off (the truck starts on this)."""
        return (self.mode is FlightMode.OFFBOARD and self.armed and self._airborne
                and not self.taking_off())

    def setpoint_timeout_s(self) -> float:
        """The set-point timeout parameter now (COM_OF_LOSS_T / GUID_TIMEOUT), seconds."""
        return float(self.params[self.spec.timeout_param])

    def _event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))
        log.info("t=%.2f s: %s", t_s, text)

    def hold_here(self, state: EstimatedState) -> None:
        """Hold the current position and heading (e.g. when starting airborne)."""
        self._hold = state.position_ned_m
        self._hold_yaw = state.yaw_ned_rad
        self._braking = False

    # ------------------------------------------------------------------ commands
    def arm(self, t_s: float, arm: bool, state: EstimatedState, force: bool = False
            ) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM.

        Arming is denied after a crash and in LAND or TAKEOFF; disarming in the air is denied
        unless forced (param2 = 21196).
        """
        if arm:
            if self.armed:
                return CommandResult.ACCEPTED
            if not state.usable:
                return CommandResult.DENIED
            if self.mode in (FlightMode.LAND, FlightMode.TAKEOFF):
                return CommandResult.DENIED
            if self.mode is FlightMode.OFFBOARD and self.spec.dialect is Dialect.PX4 and (
                    not self._streaming(t_s)):
                return CommandResult.DENIED
            self.armed = True
            self._armed_t = t_s
            self._land_done = False
            self._hold = state.position_ned_m
            self._hold_yaw = state.yaw_ned_rad
            self._event(t_s, "armed")
            return CommandResult.ACCEPTED
        if not self.armed:
            return CommandResult.ACCEPTED
        if self._airborne and not state.on_ground and not force:
            return CommandResult.DENIED
        self._disarm(t_s, "disarmed by command" + (" (forced)" if force else ""))
        return CommandResult.ACCEPTED

    def _disarm(self, t_s: float, why: str) -> None:
        self.armed = False
        self._takeoff_alt_m = None
        self._airborne = False
        self._ground_since = None
        self._landed_t = None
        if self.spec.dialect is Dialect.PX4 and self.mode is FlightMode.TAKEOFF:
            self.mode = FlightMode.HOLD
            self.requested_custom_mode = None
        self._event(t_s, why)

    def set_mode(self, t_s: float, main_mode: int, sub_mode: int, state: EstimatedState
                 ) -> CommandResult:
        """MAV_CMD_DO_SET_MODE / SET_MODE with the dialect's custom mode numbers."""
        mode = self.spec.decode_mode(int(main_mode), int(sub_mode))
        if mode is None:
            return CommandResult.UNSUPPORTED
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(t_s, math.nan, state)
        if mode is FlightMode.OFFBOARD and self.spec.offboard_min_stream_s > 0.0 and (
                not self._streaming(t_s)):
            return CommandResult.DENIED
        self._enter(t_s, mode, state, self.spec.encode_request(int(main_mode), int(sub_mode)))
        return CommandResult.ACCEPTED

    def _enter(self, t_s: float, mode: FlightMode, state: EstimatedState,
               custom: int | None = None) -> None:
        if mode is not self.mode:
            self._event(t_s, f"mode {self.mode.value} -> {mode.value}")
        if mode is FlightMode.OFFBOARD and self.mode is not FlightMode.OFFBOARD:
            self.offboard_entries += 1
        # a mode change ends a take-off climb (ArduPilot climbs inside GUIDED, PX4 in TAKEOFF)
        climbing_mode = (FlightMode.TAKEOFF if self.spec.dialect is Dialect.PX4
                         else FlightMode.OFFBOARD)
        if mode is not climbing_mode:
            self._takeoff_alt_m = None
        self.mode = mode
        self.requested_custom_mode = custom
        if mode in (FlightMode.HOLD, FlightMode.LAND, FlightMode.OFFBOARD):
            self._start_brake(state)

    def _start_brake(self, state: EstimatedState) -> None:
        self._hold = state.position_ned_m
        self._hold_yaw = state.yaw_ned_rad
        self._braking = True

    def takeoff(self, t_s: float, altitude_param: float, state: EstimatedState,
                home_amsl_m: float = 0.0) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF.

        Args:
            t_s: Time, seconds.
            altitude_param: param7: PX4 altitude AMSL (NaN: ``MIS_TAKEOFF_ALT`` above home);
                ArduPilot: altitude above home, metres.
            state: Estimated state.
            home_amsl_m: Home altitude AMSL (PX4), metres.
        """
        if not self.armed or not state.usable:
            return CommandResult.DENIED
        if self._airborne and not self.taking_off():
            return CommandResult.DENIED
        if self.spec.dialect is Dialect.ARDUPILOT:
            if self.mode is not FlightMode.OFFBOARD:
                return CommandResult.DENIED
            alt = float(altitude_param)
            if not math.isfinite(alt) or alt <= 0.0:
                return CommandResult.DENIED
        else:
            if math.isfinite(altitude_param):
                alt = float(altitude_param) - home_amsl_m
            else:
                alt = float(self.params.get(self.spec.takeoff_alt_param,
                                            self.spec.default_takeoff_alt_m))
            if not math.isfinite(alt) or alt <= 0.0:
                return CommandResult.DENIED
            self._enter(t_s, FlightMode.TAKEOFF, state)
        if alt > 100.0:
            return CommandResult.DENIED
        self._takeoff_alt_m = alt
        self._hold = state.position_ned_m
        self._hold_yaw = state.yaw_ned_rad
        self._braking = False
        self._airborne = True
        self._event(t_s, f"take-off to {alt:.2f} m")
        return CommandResult.ACCEPTED

    def land(self, t_s: float, state: EstimatedState) -> CommandResult:
        """MAV_CMD_NAV_LAND: descend where the vehicle is, disarm once landed."""
        if not self.armed:
            return CommandResult.DENIED
        self._enter(t_s, FlightMode.LAND, state, None)
        return CommandResult.ACCEPTED

    def setpoint(self, t_s: float, frame: int, type_mask: int,
                 velocity_ned_mps: tuple[float, float, float], yaw_rad: float,
                 yaw_rate_radps: float, state: EstimatedState) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED; returns False (ignored) for unsupported ones.

        Velocity in ``frame`` (LOCAL_NED, or BODY_NED/BODY_OFFSET_NED: rotated by the heading),
        with ``type_mask`` 1479 (yaw rate), 2503 (yaw angle) or 3527 (yaw ignored: PX4 holds its
        heading, ArduPilot turns to face its direction of travel).
        """
        if type_mask not in (MASK_VELOCITY_YAW_RATE, MASK_VELOCITY_YAW, MASK_VELOCITY):
            self.setpoints_rejected += 1
            return False
        if frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
            self.setpoints_rejected += 1
            return False
        vx, vy, vz = (float(v) for v in velocity_ned_mps)
        used = [vx, vy, vz]
        if type_mask == MASK_VELOCITY_YAW_RATE:
            used.append(float(yaw_rate_radps))
        elif type_mask == MASK_VELOCITY_YAW:
            used.append(float(yaw_rad))
        if not all(math.isfinite(u) for u in used):
            self.setpoints_rejected += 1
            return False
        if frame != FRAME_LOCAL_NED:
            c, s = math.cos(state.yaw_ned_rad), math.sin(state.yaw_ned_rad)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        rate = float(yaw_rate_radps) if type_mask == MASK_VELOCITY_YAW_RATE else None
        yaw = float(yaw_rad) if type_mask == MASK_VELOCITY_YAW else None
        face = type_mask == MASK_VELOCITY and self.spec.dialect is Dialect.ARDUPILOT
        if t_s - self._last_sp_t > 0.5 or self._stream_start_t is None:
            self._stream_start_t = t_s
        self._last_sp_t = t_s
        self._setpoint = _Setpoint(t_s, (vx, vy, vz), rate, yaw, face)
        self.setpoints_accepted += 1
        return True

    def _streaming(self, t_s: float) -> bool:
        """Set-points have streamed (>= 2 Hz) for ``offboard_min_stream_s`` up to now."""
        if self._stream_start_t is None or t_s - self._last_sp_t > 0.5:
            return False
        return t_s - self._stream_start_t >= self.spec.offboard_min_stream_s - 1e-9

    # ------------------------------------------------------------------ the control step
    def update(self, t_s: float, state: EstimatedState) -> VelocityDemand:
        """One step of the autopilot: mode logic, failsafes, land detector, the demand.

        Args:
            t_s: Time, seconds (non-decreasing).
            state: Estimated state now.

        Returns:
            The velocity the vehicle should fly now.
        """
        self._supervise(t_s, state)
        if not self.armed:
            return VelocityDemand()
        if self._takeoff_alt_m is not None:
            return self._climb(t_s, state)
        if self.mode is FlightMode.OFFBOARD:
            sp = self._setpoint
            timeout = self.setpoint_timeout_s()
            if sp is not None and t_s - sp.t_s <= timeout:
                self._hold = None
                return self._follow(sp, state)
            if self._hold is None:
                self._start_brake(state)
            return self._hold_demand(state)
        if self.mode is FlightMode.LAND:
            d = self._hold_demand(state)
            v = d.velocity_ned_mps
            return VelocityDemand((v[0], v[1], self.spec.land_speed_mps),
                                  d.yaw_rate_ned_radps, False)
        if self.mode is FlightMode.MANUAL:
            # no position control: hover in place on the vertical axis only
            return VelocityDemand((0.0, 0.0, 0.0), 0.0, False)
        return self._hold_demand(state)

    def _supervise(self, t_s: float, state: EstimatedState) -> None:
        if self.armed and not state.usable:
            self._disarm(t_s, "crashed: motors stopped")
            return
        if not self.armed:
            return
        if not self._airborne:
            if t_s - self._armed_t > self.spec.preflight_disarm_s:
                self._disarm(t_s, "auto-disarm: armed on the ground without take-off")
            return
        # set-point timeout
        if self.mode is FlightMode.OFFBOARD and self._setpoint is not None:
            stale = t_s - self._last_sp_t
            timeout = self.setpoint_timeout_s()
            if stale > timeout:
                if self.spec.timeout_leaves_offboard:
                    self._event(t_s, f"set-points lost for {stale:.2f} s > {timeout:.2f} s: "
                                     "failsafe to position hold")
                    self._enter(t_s, FlightMode.HOLD, state, None)
                elif self._setpoint is not None:
                    self._event(t_s, f"no set-point for {stale:.2f} s > {timeout:.2f} s: "
                                     "stop and hover in GUIDED")
                    self._setpoint = None
                    self._start_brake(state)
        # land detector (disarms in LAND once landed)
        if state.on_ground and not self.taking_off():
            if self._ground_since is None:
                self._ground_since = t_s
            if (self._landed_t is None
                    and t_s - self._ground_since >= self.spec.land_detect_s):
                self._landed_t = t_s
                self._event(t_s, "land detector: landed")
            if (self._landed_t is not None and self.mode is FlightMode.LAND
                    and t_s - self._landed_t >= self.spec.disarm_after_land_s):
                self._disarm(t_s, "landed: auto-disarm")
        else:
            self._ground_since = None
            self._landed_t = None

    def _climb(self, t_s: float, state: EstimatedState) -> VelocityDemand:
        assert self._takeoff_alt_m is not None
        target_down = -self._takeoff_alt_m
        err = target_down - state.position_ned_m[2]
        if abs(err) < TAKEOFF_TOLERANCE_M and abs(state.velocity_ned_mps[2]) < 0.3:
            self._event(t_s, "take-off done")
            self._takeoff_alt_m = None
            hold = (self._hold[0], self._hold[1], target_down) if self._hold else (
                state.position_ned_m[0], state.position_ned_m[1], target_down)
            if self.spec.dialect is Dialect.PX4:
                self._enter(t_s, FlightMode.HOLD, state, None)
            self._hold = hold
            self._braking = False
            return self._hold_demand(state)
        # climb at the take-off speed, slowing down to arrive without overshoot
        v_max = min(self.spec.takeoff_speed_mps,
                    math.sqrt(2.0 * TAKEOFF_DECEL_MPS2 * abs(err)))
        vz = math.copysign(min(v_max, HOLD_VERTICAL_GAIN_PER_S * abs(err) + 0.05), err)
        d = self._hold_demand(state)
        v = d.velocity_ned_mps
        return VelocityDemand((v[0], v[1], vz), d.yaw_rate_ned_radps, False)

    def _hold_demand(self, state: EstimatedState) -> VelocityDemand:
        p, v = state.position_ned_m, state.velocity_ned_mps
        if self._hold is None or self._braking:
            if math.hypot(v[0], v[1]) > BRAKE_DONE_MPS:
                self._hold = p
                return VelocityDemand((0.0, 0.0, 0.0), 0.0, False)
            self._braking = False
            self._hold = p if self._hold is None else self._hold
        h = self._hold
        d = [HOLD_GAIN_PER_S * (h[0] - p[0]), HOLD_GAIN_PER_S * (h[1] - p[1]),
             HOLD_VERTICAL_GAIN_PER_S * (h[2] - p[2])]
        sp = math.hypot(d[0], d[1])
        if sp > HOLD_MAX_SPEED_MPS:
            d[0], d[1] = d[0] * HOLD_MAX_SPEED_MPS / sp, d[1] * HOLD_MAX_SPEED_MPS / sp
        d[2] = max(-HOLD_MAX_SPEED_MPS, min(HOLD_MAX_SPEED_MPS, d[2]))
        rate = 0.0
        if self._hold_yaw is not None:
            rate = YAW_GAIN_PER_S * math.remainder(self._hold_yaw - state.yaw_ned_rad,
                                                   2 * math.pi)
        return VelocityDemand((d[0], d[1], d[2]), rate, False)

    def _follow(self, sp: _Setpoint, state: EstimatedState) -> VelocityDemand:
        if sp.yaw_rate_ned_radps is not None:
            rate = sp.yaw_rate_ned_radps
            self._hold_yaw = None
        else:
            target = sp.yaw_ned_rad
            if target is None and sp.face_travel and math.hypot(*sp.velocity_ned_mps[:2]) > 0.2:
                target = math.atan2(sp.velocity_ned_mps[1], sp.velocity_ned_mps[0])
            if target is None:
                if self._hold_yaw is None:
                    self._hold_yaw = state.yaw_ned_rad
                target = self._hold_yaw
            rate = YAW_GAIN_PER_S * math.remainder(target - state.yaw_ned_rad, 2 * math.pi)
        return VelocityDemand(sp.velocity_ned_mps, rate, False)
