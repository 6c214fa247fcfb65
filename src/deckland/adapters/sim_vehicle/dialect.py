"""What differs between the PX4 and the ArduPilot copter the simulated vehicle imitates.

Facts (deckland issue 9, measured against ArduPilot copter SITL and PX4 SITL SIH; and
``/work/mavlink_contract.md``):

* custom modes: PX4 packs the main mode in bits 16-23 and the sub mode in bits 24-31 of
  ``custom_mode`` (POSCTL main 3, AUTO main 4 with sub TAKEOFF 2 / LOITER 3 / LAND 6, OFFBOARD
  main 6); ArduPilot copter uses the mode number (STABILIZE 0, GUIDED 4, LOITER 5, LAND 9,
  BRAKE 17);
* set-point timeout: PX4 leaves OFFBOARD for position hold when set-points stop for
  ``COM_OF_LOSS_T`` (1.0 s); ArduPilot keeps flying the last velocity for ``GUID_TIMEOUT`` (3 s),
  then stops and hovers, still in GUIDED;
* OFFBOARD is accepted by PX4 only after set-points have streamed for about a second;
* ArduPilot streams only HEARTBEAT until asked and refuses ODOMETRY; PX4 streams its defaults;
* take-off: PX4 ``NAV_TAKEOFF`` with NaN arguments climbs to ``MIS_TAKEOFF_ALT`` (2.5 m) and then
  holds in AUTO LOITER; ArduPilot takes off only in GUIDED and armed, to param7 metres, and stays
  in GUIDED;
* the simulator's true state (what ``--external-autopilot`` places the world at): ArduPilot's
  SITL streams SIM_STATE (108: true attitude, position, NED velocity), PX4's SITL
  HIL_STATE_QUATERNION (115, from its ground-truth topics); LOCAL_POSITION_NED is the
  estimator's output, not the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from deckland.adapters.mavlink.dialect import (
    AP_BRAKE,
    AP_GUIDED,
    AP_LAND,
    AP_LOITER,
    AP_STABILIZE,
    PX4_MAIN_AUTO,
    PX4_MAIN_MANUAL,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_SUB_LAND,
    PX4_SUB_LOITER,
    PX4_SUB_TAKEOFF,
)
from deckland.adapters.mavlink.ids import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MSG_ATTITUDE,
    MSG_DISTANCE_SENSOR,
    MSG_EXTENDED_SYS_STATE,
    MSG_GIMBAL_DEVICE_ATTITUDE_STATUS,
    MSG_GLOBAL_POSITION_INT,
    MSG_HEARTBEAT,
    MSG_HIL_STATE_QUATERNION,
    MSG_HOME_POSITION,
    MSG_LOCAL_POSITION_NED,
    MSG_MOUNT_STATUS,
    MSG_ODOMETRY,
    MSG_SIM_STATE,
    MSG_SYS_STATUS,
    MSG_SYSTEM_TIME,
)

__all__ = [
    "ARDUPILOT",
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_AUTOPILOT_PX4",
    "MSG_ATTITUDE",
    "MSG_DISTANCE_SENSOR",
    "MSG_EXTENDED_SYS_STATE",
    "MSG_GIMBAL_DEVICE_ATTITUDE_STATUS",
    "MSG_GLOBAL_POSITION_INT",
    "MSG_HEARTBEAT",
    "MSG_HIL_STATE_QUATERNION",
    "MSG_HOME_POSITION",
    "MSG_LOCAL_POSITION_NED",
    "MSG_MOUNT_STATUS",
    "MSG_ODOMETRY",
    "MSG_SIM_STATE",
    "MSG_SYSTEM_TIME",
    "MSG_SYS_STATUS",
    "PX4",
    "Dialect",
    "DialectSpec",
    "FlightMode",
    "dialect_spec",
]


class Dialect(Enum):
    """The autopilot the simulated vehicle behaves like."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class FlightMode(Enum):
    """What the simulated autopilot does (the dialect reports it as its own custom mode)."""

    MANUAL = "manual"  # PX4 MANUAL, ArduPilot STABILIZE: no position control (sits on the ground)
    TAKEOFF = "takeoff"  # PX4 AUTO TAKEOFF (ArduPilot takes off inside GUIDED)
    HOLD = "hold"  # PX4 POSCTL / AUTO LOITER, ArduPilot LOITER / BRAKE
    OFFBOARD = "offboard"  # PX4 OFFBOARD, ArduPilot GUIDED
    LAND = "land"  # PX4 AUTO LAND, ArduPilot LAND


_PX4_MODES: dict[tuple[int, int], FlightMode] = {
    (PX4_MAIN_MANUAL, 0): FlightMode.MANUAL,
    (PX4_MAIN_POSCTL, 0): FlightMode.HOLD,
    (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF): FlightMode.TAKEOFF,
    (PX4_MAIN_AUTO, PX4_SUB_LOITER): FlightMode.HOLD,
    (PX4_MAIN_AUTO, PX4_SUB_LAND): FlightMode.LAND,
    (PX4_MAIN_OFFBOARD, 0): FlightMode.OFFBOARD,
}
_PX4_REPORT: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (PX4_MAIN_MANUAL, 0),
    FlightMode.TAKEOFF: (PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
    FlightMode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_LOITER),
    FlightMode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
    FlightMode.LAND: (PX4_MAIN_AUTO, PX4_SUB_LAND),
}
_ARDUPILOT_MODES: dict[int, FlightMode] = {
    AP_STABILIZE: FlightMode.MANUAL,
    AP_GUIDED: FlightMode.OFFBOARD,
    AP_LOITER: FlightMode.HOLD,
    AP_LAND: FlightMode.LAND,
    AP_BRAKE: FlightMode.HOLD,
}
_ARDUPILOT_REPORT: dict[FlightMode, int] = {
    FlightMode.MANUAL: AP_STABILIZE,
    FlightMode.TAKEOFF: AP_GUIDED,  # ArduPilot takes off in GUIDED
    FlightMode.HOLD: AP_LOITER,
    FlightMode.OFFBOARD: AP_GUIDED,
    FlightMode.LAND: AP_LAND,
}


@dataclass(frozen=True)
class DialectSpec:
    """The behaviour of one autopilot (values as its defaults ship).

    Attributes:
        dialect: Which autopilot.
        autopilot_id: HEARTBEAT ``autopilot`` (MAV_AUTOPILOT).
        timeout_param: Name of the set-point timeout parameter.
        setpoint_timeout_s: Its default, seconds.
        timeout_leaves_offboard: True: PX4 switches to position hold on timeout; False:
            ArduPilot stops and hovers in GUIDED.
        offboard_min_stream_s: Set-points must have streamed this long before OFFBOARD is
            accepted, seconds (0: no condition).
        supports_odometry: Whether ODOMETRY (331) can be streamed.
        default_streams_hz: Messages streamed before anyone asks (id -> Hz).
        takeoff_alt_param: Parameter holding the default take-off altitude (PX4), or "".
        default_takeoff_alt_m: Default take-off altitude above home, metres.
        takeoff_speed_mps: Climb speed during take-off, m/s.
        land_speed_mps: Descent speed in LAND, m/s.
        land_detect_s: Time on the ground before the land detector reports landed, seconds.
        disarm_after_land_s: Further time before the automatic disarm, seconds.
        preflight_disarm_s: Armed on the ground without taking off this long: disarm, seconds.
        velocity_response: The simulator's ``multirotor.velocity_response`` preset name.
        truth_message: The message carrying the simulator's true state (SIM_STATE or
            HIL_STATE_QUATERNION), streamed only when asked.
    """

    dialect: Dialect
    autopilot_id: int
    timeout_param: str
    setpoint_timeout_s: float
    timeout_leaves_offboard: bool
    offboard_min_stream_s: float
    supports_odometry: bool
    default_streams_hz: dict[int, float] = field(default_factory=dict)
    takeoff_alt_param: str = ""
    default_takeoff_alt_m: float = 2.5
    takeoff_speed_mps: float = 1.5
    land_speed_mps: float = 0.7
    land_detect_s: float = 0.5
    disarm_after_land_s: float = 1.0
    preflight_disarm_s: float = 10.0
    velocity_response: str = "m100"
    truth_message: int = MSG_SIM_STATE

    def decode_mode(self, main_mode: int, sub_mode: int) -> FlightMode | None:
        """The flight mode a custom mode request names, or None if not supported.

        Args:
            main_mode: PX4 main mode, or ArduPilot mode number.
            sub_mode: PX4 sub mode (ignored for ArduPilot and for PX4 modes without one).
        """
        if self.dialect is Dialect.PX4:
            if main_mode in (PX4_MAIN_MANUAL, PX4_MAIN_POSCTL, PX4_MAIN_OFFBOARD):
                sub_mode = 0
            return _PX4_MODES.get((main_mode, sub_mode))
        return _ARDUPILOT_MODES.get(main_mode)

    def custom_mode(self, mode: FlightMode, requested: int | None = None) -> int:
        """HEARTBEAT ``custom_mode`` for ``mode`` (``requested``: the number that was set).

        Args:
            mode: The current flight mode.
            requested: The ArduPilot mode number or PX4 ``(main << 16) | (sub << 24)`` that
                selected it (LOITER vs BRAKE, POSCTL vs AUTO LOITER), if it maps to ``mode``.
        """
        if requested is not None:
            main, sub = self.split_custom_mode(requested)
            if self.decode_mode(main, sub) is mode:
                return requested
        if self.dialect is Dialect.PX4:
            main, sub = _PX4_REPORT[mode]
            return (main << 16) | (sub << 24)
        return _ARDUPILOT_REPORT[mode]

    def split_custom_mode(self, custom_mode: int) -> tuple[int, int]:
        """``(main, sub)`` of a HEARTBEAT custom mode (ArduPilot: ``(number, 0)``)."""
        if self.dialect is Dialect.PX4:
            return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return custom_mode, 0

    def encode_request(self, main_mode: int, sub_mode: int) -> int:
        """The custom mode number a request ``(main, sub)`` selects."""
        if self.dialect is Dialect.PX4:
            if main_mode in (PX4_MAIN_MANUAL, PX4_MAIN_POSCTL, PX4_MAIN_OFFBOARD):
                sub_mode = 0
            return (main_mode << 16) | (sub_mode << 24)
        return main_mode


PX4 = DialectSpec(
    dialect=Dialect.PX4,
    autopilot_id=MAV_AUTOPILOT_PX4,
    timeout_param="COM_OF_LOSS_T",
    setpoint_timeout_s=1.0,
    timeout_leaves_offboard=True,
    offboard_min_stream_s=1.0,
    supports_odometry=True,
    default_streams_hz={
        MSG_HEARTBEAT: 1.0, MSG_SYS_STATUS: 1.0, MSG_SYSTEM_TIME: 1.0,
        MSG_EXTENDED_SYS_STATE: 2.0, MSG_ATTITUDE: 20.0, MSG_LOCAL_POSITION_NED: 30.0,
        MSG_GLOBAL_POSITION_INT: 10.0, MSG_HOME_POSITION: 0.5, MSG_DISTANCE_SENSOR: 10.0,
        MSG_GIMBAL_DEVICE_ATTITUDE_STATUS: 5.0,
    },
    takeoff_alt_param="MIS_TAKEOFF_ALT",
    default_takeoff_alt_m=2.5,
    takeoff_speed_mps=1.5,  # MPC_TKO_SPEED
    land_speed_mps=0.7,  # MPC_LAND_SPEED
    land_detect_s=0.5,
    disarm_after_land_s=2.0,  # COM_DISARM_LAND
    preflight_disarm_s=10.0,  # COM_DISARM_PRFLT
    velocity_response="px4",
    truth_message=MSG_HIL_STATE_QUATERNION,
)

ARDUPILOT = DialectSpec(
    dialect=Dialect.ARDUPILOT,
    autopilot_id=MAV_AUTOPILOT_ARDUPILOTMEGA,
    timeout_param="GUID_TIMEOUT",
    setpoint_timeout_s=3.0,
    timeout_leaves_offboard=False,
    offboard_min_stream_s=0.0,
    supports_odometry=False,
    default_streams_hz={MSG_HEARTBEAT: 1.0},
    takeoff_alt_param="",
    default_takeoff_alt_m=2.5,
    takeoff_speed_mps=2.5,  # WPNAV_SPEED_UP
    land_speed_mps=0.5,  # LAND_SPEED
    land_detect_s=1.0,
    disarm_after_land_s=0.0,  # LAND mode disarms once landed
    preflight_disarm_s=10.0,  # DISARM_DELAY
    velocity_response="ardupilot",
    truth_message=MSG_SIM_STATE,
)


def dialect_spec(name: str | Dialect) -> DialectSpec:
    """The spec of a dialect by name (``px4`` or ``ardupilot``).

    Raises:
        ValueError: If the name is not a known dialect.
    """
    try:
        d = name if isinstance(name, Dialect) else Dialect(str(name).lower())
    except ValueError:
        raise ValueError(
            f"dialect: must be one of {[x.value for x in Dialect]}, got {name!r}") from None
    return PX4 if d is Dialect.PX4 else ARDUPILOT
