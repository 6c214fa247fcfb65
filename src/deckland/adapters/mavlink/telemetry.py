"""Telemetry from the autopilot -> :class:`deckland.messages.Observation`.

Every message arrives stamped with the companion's receive clock (:class:`.link.Received`);
those stamps are what the mission sees. The autopilot's own boot time (``time_boot_ms`` /
``time_usec``) is tracked per stream: a small step backwards is an out-of-order message
(dropped, counted), a large one is a reboot of the autopilot (logged; everything received
before is forgotten). Streams older than their staleness limit become missing data (odometry
None, NaN ranges, NaN gimbal angles), which the mission already handles.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.conversions import (
    LaserSlot,
    distance_m,
    gimbal_from_mavlink,
    gimbal_from_quaternion,
    odometry_from_local_ned,
    odometry_from_odometry_msg,
    slot_from_orientation,
)
from deckland.adapters.mavlink.dialect import Dialect, ModeInfo
from deckland.adapters.mavlink.link import Received
from deckland.messages import CameraFrame, GimbalAngles, Observation, Odometry

_LOG = logging.getLogger(__name__)

#: Gimbal angles meaning "not known" (the mission drops detections without valid angles).
MISSING_GIMBAL = GimbalAngles(math.nan, math.nan, math.nan)


class LaserMapping(Enum):
    """How DISTANCE_SENSOR messages are assigned to deckland's down/left/right lasers."""

    ID = "id"  # by the sensor ``id`` (``laser_sensor_ids``)
    ORIENTATION = "orientation"  # by ``orientation`` / ``quaternion``


@dataclass(frozen=True)
class TelemetryConfig:
    """Parameters of the telemetry decoder.

    Attributes:
        laser_sensor_ids: DISTANCE_SENSOR ids of the down, left and right lasers.
        laser_mapping: Map lasers by id or by orientation.
        stale_odometry_s: Position/attitude older than this is missing, s.
        stale_laser_s: A range older than this is missing (NaN), s.
        stale_gimbal_s: Gimbal angles older than this are missing, s.
        reboot_jump_s: A backwards step of the autopilot's boot clock larger than this is a
            reboot (smaller ones are out-of-order messages), s.
    """

    laser_sensor_ids: tuple[int, int, int] = (0, 1, 2)
    laser_mapping: LaserMapping = LaserMapping.ID
    stale_odometry_s: float = 0.5
    stale_laser_s: float = 0.3
    stale_gimbal_s: float = 0.5
    reboot_jump_s: float = 2.0

    def __post_init__(self) -> None:
        if len(set(self.laser_sensor_ids)) != 3 or not all(
            isinstance(i, int) and 0 <= i <= 255 for i in self.laser_sensor_ids
        ):
            raise ValueError(
                f"laser_sensor_ids: expected three different ids in [0, 255], got "
                f"{self.laser_sensor_ids!r}"
            )
        if not isinstance(self.laser_mapping, LaserMapping):
            raise TypeError(f"laser_mapping: expected LaserMapping, got {self.laser_mapping!r}")
        for name in ("stale_odometry_s", "stale_laser_s", "stale_gimbal_s", "reboot_jump_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number of seconds, got {v!r}")


#: Messages whose arrival completes a tick's odometry (the session's tick trigger).
POSITION_TYPES = frozenset({"ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE"})


@dataclass
class TelemetryCounters:
    """Messages the decoder dropped, and autopilot reboots seen."""

    stale_order: int = 0
    bad_values: int = 0
    reboots: int = 0
    unmapped_lasers: int = 0

    def as_dict(self) -> dict[str, int]:
        """``telemetry_*`` columns."""
        return {
            "telemetry_out_of_order": self.stale_order,
            "telemetry_bad_values": self.bad_values,
            "telemetry_reboots": self.reboots,
            "telemetry_unmapped_lasers": self.unmapped_lasers,
        }


@dataclass
class _Latest:
    """The newest decoded value of each stream, with its receive stamp."""

    odometry: tuple[float, Odometry] | None = None
    local: tuple[float, Any] | None = None
    attitude: tuple[float, Any] | None = None
    ranges: dict[int, tuple[float, float]] = field(default_factory=dict)
    gimbal: deque[tuple[float, GimbalAngles]] = field(default_factory=lambda: deque(maxlen=64))


class TelemetryState:
    """Decodes the locked autopilot's messages and builds observations.

    Args:
        dialect: The autopilot's dialect (mode names).
        config: Decoder parameters.
    """

    def __init__(self, dialect: Dialect, config: TelemetryConfig | None = None) -> None:
        self.dialect = dialect
        self.config = config if config is not None else TelemetryConfig()
        self.counters = TelemetryCounters()
        self.mode: ModeInfo | None = None
        self.armed = False
        self.landed_state = ids.MAV_LANDED_STATE_UNDEFINED
        self.heartbeat_t_s = -math.inf
        self.last_message_t_s = -math.inf
        self.boot_offset_s = math.nan  # receive time minus autopilot boot time, s
        self._latest = _Latest()
        self._boot: dict[tuple[str, int], float] = {}
        self._slot_ids = {sid: LaserSlot(i) for i, sid in enumerate(self.config.laser_sensor_ids)}

    # --- ingest -----------------------------------------------------------------------------

    def ingest(self, rec: Received) -> bool:
        """Decode one message; returns True if it was position/attitude (a tick trigger)."""
        msg, t = rec.msg, rec.t_s
        mtype = msg.get_type()
        self.last_message_t_s = t
        try:
            if not self._in_order(mtype, msg, t):
                return False
            if mtype == "HEARTBEAT":
                self.heartbeat_t_s = t
                self.armed = bool(msg.base_mode & ids.MAV_MODE_FLAG_SAFETY_ARMED)
                new_mode = self.dialect.decode_mode(msg.custom_mode)
                if self.mode != new_mode:
                    _LOG.info("autopilot mode %s (armed %s)", new_mode.name, self.armed)
                self.mode = new_mode
            elif mtype == "EXTENDED_SYS_STATE":
                self.landed_state = int(msg.landed_state)
            elif mtype == "LOCAL_POSITION_NED":
                self._check_finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
                self._latest.local = (t, msg)
                return True
            elif mtype == "ATTITUDE":
                self._check_finite(msg.roll, msg.pitch, msg.yaw)
                self._latest.attitude = (t, msg)
                return True
            elif mtype == "ODOMETRY":
                self._odometry(t, msg)
                return True
            elif mtype == "DISTANCE_SENSOR":
                self._distance(t, msg)
            elif mtype == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                self._gimbal_device(t, msg)
            elif mtype == "MOUNT_STATUS":
                g = gimbal_from_mavlink(
                    math.radians(msg.pointing_b / 100.0), math.radians(msg.pointing_a / 100.0),
                    math.radians(msg.pointing_c / 100.0),
                )
                self._latest.gimbal.append((t, g))
        except (ValueError, TypeError, AttributeError) as exc:
            self.counters.bad_values += 1
            _LOG.debug("dropped %s: %s", mtype, exc)
        return False

    @staticmethod
    def _check_finite(*values: float) -> None:
        if not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"non-finite value in {values}")

    def _in_order(self, mtype: str, msg: Any, t: float) -> bool:
        """Track the autopilot's boot clock per stream; False drops the message."""
        if hasattr(msg, "time_boot_ms"):
            boot_s = float(msg.time_boot_ms) / 1000.0
        elif mtype == "ODOMETRY":
            boot_s = float(msg.time_usec) / 1e6
        else:
            return True
        key = (mtype, int(getattr(msg, "id", 0)) if mtype == "DISTANCE_SENSOR" else 0)
        last = self._boot.get(key)
        if last is not None and boot_s < last:
            if last - boot_s > self.config.reboot_jump_s:
                self.counters.reboots += 1
                _LOG.warning(
                    "autopilot boot clock went back from %.3f s to %.3f s (%s): reboot; "
                    "forgetting earlier telemetry", last, boot_s, mtype,
                )
                self._latest = _Latest()
                self._boot = {}
            else:
                self.counters.stale_order += 1
                return False
        self._boot[key] = boot_s
        if mtype != "SYSTEM_TIME" and boot_s > 0.0:
            offset = t - boot_s
            if math.isfinite(self.boot_offset_s) and abs(offset - self.boot_offset_s) > (
                self.config.reboot_jump_s
            ):
                _LOG.info("autopilot boot time offset moved %.3f -> %.3f s",
                          self.boot_offset_s, offset)
                self.boot_offset_s = offset
            elif not math.isfinite(self.boot_offset_s) or offset < self.boot_offset_s:
                self.boot_offset_s = offset  # the smallest delay seen: latency-free estimate
        return True

    def _odometry(self, t: float, msg: Any) -> None:
        child = int(getattr(msg, "child_frame_id", ids.MAV_FRAME_BODY_FRD))
        body = child in (ids.MAV_FRAME_BODY_FRD, ids.MAV_FRAME_BODY_NED, 0)
        odom = odometry_from_odometry_msg(
            t, (msg.x, msg.y, msg.z), tuple(msg.q), (msg.vx, msg.vy, msg.vz), body
        )
        self._latest.odometry = (t, odom)

    def _distance(self, t: float, msg: Any) -> None:
        slot: LaserSlot | None
        if self.config.laser_mapping is LaserMapping.ID:
            slot = self._slot_ids.get(int(msg.id))
        else:
            slot = slot_from_orientation(int(msg.orientation), tuple(getattr(msg, "quaternion",
                                                                            (0, 0, 0, 0))))
        if slot is None:
            self.counters.unmapped_lasers += 1
            return
        r = distance_m(int(msg.current_distance), int(msg.min_distance), int(msg.max_distance))
        self._latest.ranges[slot.value] = (t, r)

    def _gimbal_device(self, t: float, msg: Any) -> None:
        g = gimbal_from_quaternion(tuple(msg.q))
        flags = int(msg.flags)
        if flags & 64 and not flags & ids.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
            # yaw in the earth frame: make it relative to the vehicle's heading
            att = self._latest.attitude
            if att is None:
                return
            g = GimbalAngles(g.roll_rad, g.pitch_rad,
                             math.remainder(g.yaw_rad + float(att[1].yaw), 2.0 * math.pi))
        self._latest.gimbal.append((t, g))

    # --- what the mission sees --------------------------------------------------------------

    def odometry(self, now_s: float) -> Odometry | None:
        """The newest fresh odometry (ODOMETRY, else LOCAL_POSITION_NED + ATTITUDE), or None."""
        lim = self.config.stale_odometry_s
        od = self._latest.odometry
        if od is not None and now_s - od[0] <= lim:
            return od[1]
        loc, att = self._latest.local, self._latest.attitude
        if loc is None or att is None or now_s - loc[0] > lim or now_s - att[0] > lim:
            return None
        m, a = loc[1], att[1]
        try:
            return odometry_from_local_ned(
                loc[0], m.x, m.y, m.z, m.vx, m.vy, m.vz, a.roll, a.pitch, a.yaw
            )
        except ValueError:
            return None

    def position_age_s(self, now_s: float) -> float:
        """Seconds since the newest position message (inf if none)."""
        stamps = [x[0] for x in (self._latest.odometry, self._latest.local) if x is not None]
        return now_s - max(stamps) if stamps else math.inf

    def ranges(self, now_s: float) -> tuple[np.ndarray, float]:
        """``(laser_ranges_m (3,), laser_t_s)``: NaN where missing or stale."""
        out = np.full(3, np.nan)
        newest = math.nan
        for slot, (t, r) in self._latest.ranges.items():
            if now_s - t <= self.config.stale_laser_s:
                out[slot] = r
                newest = t if not math.isfinite(newest) else max(newest, t)
        return out, newest

    def gimbal_at(self, t_s: float, now_s: float) -> GimbalAngles:
        """The gimbal angles the companion had at ``t_s`` (MISSING_GIMBAL if none fresh)."""
        best: GimbalAngles | None = None
        best_t = -math.inf
        for t, g in self._latest.gimbal:
            if t <= t_s + 1e-3 and t > best_t:
                best, best_t = g, t
        if best is None and self._latest.gimbal:
            best_t, best = self._latest.gimbal[0]
        if best is None or t_s - best_t > self.config.stale_gimbal_s or (
            now_s - best_t > self.config.stale_gimbal_s + (now_s - t_s)
        ):
            return MISSING_GIMBAL
        return best

    def observation(self, now_s: float, frame: CameraFrame | None = None) -> Observation:
        """The observation of a control tick at ``now_s`` (receive clock, seconds)."""
        ranges, laser_t = self.ranges(now_s)
        return Observation(
            t_s=now_s,
            odometry=self.odometry(now_s),
            laser_ranges_m=ranges,
            laser_t_s=laser_t,
            frame=frame,
            gimbal=self.gimbal_at(now_s, now_s),
        )
