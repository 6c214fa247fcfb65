"""A SITL's true vehicle state (SIM_STATE, HIL_STATE_QUATERNION) placed in its local NED frame.

``--external-autopilot`` puts the world's UAV (what the camera sees, what touches the deck)
where the SITL's *physics* has it. LOCAL_POSITION_NED and ATTITUDE are the autopilot's
*estimate*: a real EKF's is smooth, but it is still an estimate, and the simulated vehicle's
(standing in for a SITL) carries white noise of 0.1 m and 0.3 deg per sample. Rendering the world
from that made the picture jump by about 9 cm between frames (measured: 0.089 m rms frame to
frame against 0.003 m for the stand-in's own truth), which no camera on a real vehicle does.

The truth messages give a geodetic position; :class:`TruthAnchor` ties it to the autopilot's local
frame once, by the mean offset to LOCAL_POSITION_NED over a few samples while the vehicle is
slow (so the world keeps the local frame the companion flies in; afterwards no estimate noise
enters the world).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from deckland.adapters.sim_vehicle import dialect as d
from deckland.adapters.sim_vehicle.telemetry import EARTH_RADIUS_M
from deckland.frames import rpy_from_rotation

__all__ = ["TruthAnchor", "TruthFix", "decode_truth", "flat_ned_m"]


@dataclass(frozen=True)
class TruthFix:
    """One true state of the SITL's vehicle.

    Attributes:
        lat_deg: Latitude, degrees.
        lon_deg: Longitude, degrees.
        alt_m: Altitude (AMSL), metres.
        velocity_ned_mps: (north, east, down) velocity, m/s.
        rpy_ned_rad: FRD roll, pitch and NED yaw, radians.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_ned_mps: tuple[float, float, float]
    rpy_ned_rad: tuple[float, float, float]

    def is_finite(self) -> bool:
        """All fields finite."""
        return all(math.isfinite(x) for x in (self.lat_deg, self.lon_deg, self.alt_m,
                                              *self.velocity_ned_mps, *self.rpy_ned_rad))


def _rpy_from_quaternion(q: Any) -> tuple[float, float, float]:
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 0.0):
        return (math.nan, math.nan, math.nan)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    r, p, yaw = rpy_from_rotation(R)
    return float(r), float(p), float(yaw)


def decode_truth(msg: Any) -> TruthFix | None:
    """The true state in a SIM_STATE or HIL_STATE_QUATERNION message (None: another message).

    SIM_STATE's integer ``lat_int``/``lon_int`` (1e-7 deg, about 1 cm) are preferred over its
    float degrees (about 0.5 m at 47 deg in float32) when present.
    """
    msg_id = msg.get_msgId()
    if msg_id == d.MSG_SIM_STATE:
        lat_i, lon_i = int(getattr(msg, "lat_int", 0)), int(getattr(msg, "lon_int", 0))
        lat = lat_i * 1e-7 if (lat_i or lon_i) else float(msg.lat)
        lon = lon_i * 1e-7 if (lat_i or lon_i) else float(msg.lon)
        return TruthFix(lat, lon, float(msg.alt), (float(msg.vn), float(msg.ve), float(msg.vd)),
                        (float(msg.roll), float(msg.pitch), float(msg.yaw)))
    if msg_id == d.MSG_HIL_STATE_QUATERNION:
        return TruthFix(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                        (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
                        _rpy_from_quaternion(msg.attitude_quaternion))
    return None


def flat_ned_m(fix: TruthFix, ref: TruthFix) -> tuple[float, float, float]:
    """``fix`` relative to ``ref`` in NED metres (flat earth at ``ref``; fine over kilometres)."""
    n = math.radians(fix.lat_deg - ref.lat_deg) * EARTH_RADIUS_M
    e = math.radians(fix.lon_deg - ref.lon_deg) * EARTH_RADIUS_M * math.cos(
        math.radians(ref.lat_deg))
    return n, e, -(fix.alt_m - ref.alt_m)


class TruthAnchor:
    """Ties the SITL's geodetic truth to the autopilot's local NED frame.

    Args:
        samples: Offsets averaged before the anchor is ready.
        max_speed_mps: Only samples slower than this count (an estimate and a truth message
            are not sent at the same instant: at speed the pairing would skew the offset).
    """

    def __init__(self, samples: int = 25, max_speed_mps: float = 0.3) -> None:
        if samples < 1:
            raise ValueError(f"samples: must be >= 1, got {samples}")
        self.samples = int(samples)
        self.max_speed_mps = float(max_speed_mps)
        self.ref: TruthFix | None = None
        self._sum = np.zeros(3)
        self._n = 0
        self.offset_ned_m: tuple[float, float, float] | None = None

    @property
    def ready(self) -> bool:
        """The offset is fixed: :meth:`local_ned_m` may be used."""
        return self.offset_ned_m is not None

    def add(self, fix: TruthFix, local_ned_m: tuple[float, float, float],
            local_speed_mps: float) -> bool:
        """One pair of truth and the newest LOCAL_POSITION_NED (ignored once ready or fast).

        Args:
            fix: The true state.
            local_ned_m: The autopilot's estimated local NED position at about that time, m.
            local_speed_mps: The estimated speed, m/s.

        Returns:
            Whether the anchor is ready (now or before).
        """
        if self.ready or not fix.is_finite() or not all(math.isfinite(x) for x in local_ned_m):
            return self.ready
        if not (math.hypot(*fix.velocity_ned_mps) < self.max_speed_mps
                and local_speed_mps < self.max_speed_mps):
            return False
        if self.ref is None:
            self.ref = fix
        self._sum += np.asarray(local_ned_m) - np.asarray(flat_ned_m(fix, self.ref))
        self._n += 1
        if self._n >= self.samples:
            m = self._sum / self._n
            self.offset_ned_m = (float(m[0]), float(m[1]), float(m[2]))
        return self.ready

    def local_ned_m(self, fix: TruthFix) -> tuple[float, float, float]:
        """The true position in the autopilot's local NED frame, metres.

        Raises:
            RuntimeError: If the anchor is not ready.
        """
        if self.offset_ned_m is None or self.ref is None:
            raise RuntimeError("TruthAnchor.local_ned_m: not anchored yet")
        n, e, dn = flat_ned_m(fix, self.ref)
        o = self.offset_ned_m
        return n + o[0], e + o[1], dn + o[2]
