"""PX4 vs ArduPilot: flight-mode numbers, set-point rules, gimbal and landing commands.

Pure data and functions (no I/O). Facts (issue 9, measured against both autopilots' SITL):

* PX4 encodes its mode in HEARTBEAT ``custom_mode``: main mode in bits 16-23, sub mode in bits
  24-31 (OFFBOARD = main 6, POSCTL = 3, AUTO = 4 with LOITER 3, TAKEOFF 2, LAND 6). It accepts
  OFFBOARD only after set-points have streamed for about a second, and leaves OFFBOARD for
  position hold when they stop for ``COM_OF_LOSS_T``.
* ArduPilot copter's ``custom_mode`` is the mode number (GUIDED 4, LOITER 5, LAND 9, BRAKE 17).
  It keeps the last velocity set-point for ``GUID_TIMEOUT`` (3 s by default) and then hovers,
  still in GUIDED. It streams nothing until asked and refuses ODOMETRY.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from deckland.adapters.mavlink import ids


class Autopilot(Enum):
    """The autopilot firmware recognised from its HEARTBEAT."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class FlightMode(Enum):
    """What a custom mode means to deckland."""

    COMPANION = "companion"  # PX4 OFFBOARD, ArduPilot GUIDED: the companion's set-points fly
    HOLD = "hold"  # position hold (PX4 AUTO.LOITER / POSCTL, ArduPilot LOITER / BRAKE / POSHOLD)
    TAKEOFF = "takeoff"
    LAND = "land"
    RETURN = "return"
    MANUAL = "manual"  # stabilised / altitude modes flown by the pilot
    OTHER = "other"


@dataclass(frozen=True)
class ModeInfo:
    """A decoded custom mode: its name (as the autopilot's GCS shows it) and meaning."""

    name: str
    kind: FlightMode


_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
             7: "STABILIZED", 8: "RATTITUDE"}
_PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                 8: "FOLLOW_TARGET", 9: "PRECLAND"}
_AP_COPTER = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
              6: "RTL", 7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS"}

PX4_MAIN_MANUAL = 1
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_TAKEOFF = 2
PX4_SUB_LOITER = 3
PX4_SUB_LAND = 6
AP_STABILIZE = 0
AP_GUIDED = 4
AP_LOITER = 5
AP_LAND = 9
AP_BRAKE = 17


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT ``custom_mode`` for a main and sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


@dataclass(frozen=True)
class Dialect:
    """Everything that differs between the two autopilots.

    Attributes:
        autopilot: Which firmware.
    """

    autopilot: Autopilot

    @classmethod
    def from_heartbeat(cls, autopilot_id: int) -> Dialect:
        """The dialect of a HEARTBEAT ``autopilot`` field.

        Raises:
            ValueError: If it is neither MAV_AUTOPILOT_PX4 (12) nor ARDUPILOTMEGA (3).
        """
        if autopilot_id == ids.MAV_AUTOPILOT_PX4:
            return cls(Autopilot.PX4)
        if autopilot_id == ids.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return cls(Autopilot.ARDUPILOT)
        raise ValueError(
            f"autopilot: HEARTBEAT autopilot {autopilot_id} is neither PX4 (12) nor ArduPilot (3)"
        )

    @property
    def is_px4(self) -> bool:
        """Whether this is PX4."""
        return self.autopilot is Autopilot.PX4

    def decode_mode(self, custom_mode: int) -> ModeInfo:
        """Name and meaning of a HEARTBEAT ``custom_mode``."""
        cm = int(custom_mode)
        if self.is_px4:
            main, sub = (cm >> 16) & 0xFF, (cm >> 24) & 0xFF
            name = _PX4_MAIN.get(main, f"MAIN_{main}")
            if main == PX4_MAIN_OFFBOARD:
                return ModeInfo(name, FlightMode.COMPANION)
            if main == PX4_MAIN_POSCTL:
                return ModeInfo(name, FlightMode.HOLD)
            if main == PX4_MAIN_AUTO:
                sub_name = _PX4_AUTO_SUB.get(sub, f"SUB_{sub}")
                kind = {
                    PX4_SUB_LOITER: FlightMode.HOLD,
                    PX4_SUB_TAKEOFF: FlightMode.TAKEOFF,
                    PX4_SUB_LAND: FlightMode.LAND,
                    5: FlightMode.RETURN,
                    9: FlightMode.LAND,
                }.get(sub, FlightMode.OTHER)
                return ModeInfo(f"AUTO.{sub_name}", kind)
            kind = FlightMode.MANUAL if main in (1, 2, 5, 7, 8) else FlightMode.OTHER
            return ModeInfo(name, kind)
        name = _AP_COPTER.get(cm, f"MODE_{cm}")
        kind = {
            AP_GUIDED: FlightMode.COMPANION,
            AP_LOITER: FlightMode.HOLD,
            16: FlightMode.HOLD,
            AP_BRAKE: FlightMode.HOLD,
            AP_LAND: FlightMode.LAND,
            6: FlightMode.RETURN,
            0: FlightMode.MANUAL,
            1: FlightMode.MANUAL,
            2: FlightMode.MANUAL,
        }.get(cm, FlightMode.OTHER)
        return ModeInfo(name, kind)

    # --- MAV_CMD_DO_SET_MODE parameters (param1, param2, param3) ---------------------------

    def companion_mode_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE parameters of OFFBOARD (PX4) or GUIDED (ArduPilot)."""
        flag = float(ids.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.is_px4:
            return flag, float(PX4_MAIN_OFFBOARD), 0.0
        return flag, float(AP_GUIDED), 0.0

    def hold_mode_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE parameters of position hold (PX4 AUTO.LOITER, ArduPilot BRAKE)."""
        flag = float(ids.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.is_px4:
            return flag, float(PX4_MAIN_AUTO), float(PX4_SUB_LOITER)
        return flag, float(AP_BRAKE), 0.0

    def land_mode_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE parameters of LAND (PX4 AUTO.LAND, ArduPilot LAND)."""
        flag = float(ids.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.is_px4:
            return flag, float(PX4_MAIN_AUTO), float(PX4_SUB_LAND)
        return flag, float(AP_LAND), 0.0

    # --- rules ------------------------------------------------------------------------------

    @property
    def setpoint_timeout_param(self) -> str:
        """The parameter that sets how long the autopilot flies a stale set-point."""
        return "COM_OF_LOSS_T" if self.is_px4 else "GUID_TIMEOUT"

    @property
    def needs_setpoints_before_switch(self) -> bool:
        """PX4 accepts OFFBOARD only while set-points stream (ArduPilot's GUIDED does not)."""
        return self.is_px4

    @property
    def streams_odometry(self) -> bool:
        """Whether ODOMETRY (331) can be requested (ArduPilot refuses it)."""
        return self.is_px4

    def takeoff_params(self, height_m: float) -> tuple[float, ...]:
        """MAV_CMD_NAV_TAKEOFF param1..7.

        PX4 with NaN arguments climbs to its ``MIS_TAKEOFF_ALT``; ArduPilot (GUIDED, armed)
        climbs to ``param7`` metres above home.
        """
        if self.is_px4:
            return (math.nan,) * 7
        return (0.0, 0.0, 0.0, math.nan, 0.0, 0.0, float(height_m))

    def takeoff_height_m(self, requested_m: float) -> float:
        """Height the take-off command climbs to (PX4: its default ``MIS_TAKEOFF_ALT``)."""
        return 2.5 if self.is_px4 else float(requested_m)
