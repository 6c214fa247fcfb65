"""Saturation of every command to the vehicle's limits, and the non-finite fallback.

Every command that leaves :mod:`deckland.mission` passes through :class:`CommandLimiter`, so it is
finite and within :class:`VehicleLimits` whatever the inputs were (DESIGN.md, "Bad input ...
never a NaN command"). Velocities are in the heading frame ``H`` (FLU, level, yaw-aligned).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, float_in_range, non_negative_float, positive_float
from deckland.messages import GimbalCommand, VelocityCommand

__all__ = [
    "CommandLimiter",
    "VehicleLimits",
    "clamp_gimbal_pitch",
    "saturate_velocity",
]

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class VehicleLimits:
    """Command limits of the vehicle (defaults: DJI Matrice 100 with a Zenmuse X3).

    Attributes:
        max_horizontal_speed_mps: Limit on the norm of ``(vx, vy)``, m/s (M100: 17 m/s).
        max_vertical_speed_mps: Limit on ``|vz|``, m/s (M100: 4 m/s descent).
        max_yaw_rate_radps: Limit on ``|yaw_rate|``, rad/s.
        min_gimbal_pitch_rad: Lowest gimbal pitch (0 = looking forward), radians.
        max_gimbal_pitch_rad: Highest gimbal pitch (pi/2 = straight down), radians.
    """

    max_horizontal_speed_mps: float = 17.0
    max_vertical_speed_mps: float = 4.0
    max_yaw_rate_radps: float = math.radians(100.0)
    min_gimbal_pitch_rad: float = 0.0
    max_gimbal_pitch_rad: float = math.pi / 2.0

    def __post_init__(self) -> None:
        positive_float(self.max_horizontal_speed_mps, "max_horizontal_speed_mps")
        positive_float(self.max_vertical_speed_mps, "max_vertical_speed_mps")
        positive_float(self.max_yaw_rate_radps, "max_yaw_rate_radps")
        lo = float_in_range(self.min_gimbal_pitch_rad, "min_gimbal_pitch_rad", -math.pi, math.pi)
        hi = float_in_range(self.max_gimbal_pitch_rad, "max_gimbal_pitch_rad", -math.pi, math.pi)
        if hi < lo:
            raise ValueError(
                f"max_gimbal_pitch_rad: must be >= min_gimbal_pitch_rad ({lo}), got {hi}"
            )


def saturate_velocity(v: FloatArray, limits: VehicleLimits) -> FloatArray | None:
    """Saturate ``[vx, vy, vz, yaw_rate]`` to the limits, keeping the horizontal direction.

    Args:
        v: (4,) command in the heading frame, m/s and rad/s.
        limits: The vehicle's limits.

    Returns:
        The saturated (4,) command, or None if ``v`` has a wrong shape or a non-finite entry.
    """
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (4,) or not np.all(np.isfinite(a)):
        return None
    out = a.copy()
    h = math.hypot(out[0], out[1])
    if h > limits.max_horizontal_speed_mps:
        out[:2] *= limits.max_horizontal_speed_mps / h
    out[2] = min(max(out[2], -limits.max_vertical_speed_mps), limits.max_vertical_speed_mps)
    out[3] = min(max(out[3], -limits.max_yaw_rate_radps), limits.max_yaw_rate_radps)
    return out


def clamp_gimbal_pitch(pitch_rad: float, limits: VehicleLimits) -> float | None:
    """Clamp a gimbal pitch to ``[min_gimbal_pitch_rad, max_gimbal_pitch_rad]``; None if NaN."""
    p = float(pitch_rad)
    if not math.isfinite(p):
        return None
    return min(max(p, limits.min_gimbal_pitch_rad), limits.max_gimbal_pitch_rad)


class CommandLimiter:
    """Saturates commands and replaces non-finite ones (the last line before the plant).

    A non-finite velocity is replaced by the last valid one if it is younger than
    ``hold_last_s``, else by hover (zero velocity); a non-finite gimbal pitch by the last valid
    pitch (initially straight down, clamped to the limits). ``motors_off`` passes through.

    Args:
        limits: The vehicle's limits.
        hold_last_s: How long a last valid velocity may be held, seconds (>= 0).
    """

    def __init__(self, limits: VehicleLimits, hold_last_s: float = 0.2) -> None:
        self.limits = limits
        self.hold_last_s = non_negative_float(hold_last_s, "hold_last_s")
        self._last_v: FloatArray = np.zeros(4)
        self._last_v_t_s = -math.inf
        initial = clamp_gimbal_pitch(math.pi / 2.0, limits)
        self._last_pitch_rad = math.pi / 2.0 if initial is None else initial
        self.fallback_count = 0

    def reset(self) -> None:
        """Forget the held commands."""
        self._last_v = np.zeros(4)
        self._last_v_t_s = -math.inf
        self.fallback_count = 0

    def velocity(self, v: object, t_s: float, motors_off: bool = False) -> VelocityCommand:
        """Limited velocity command for the raw ``[vx, vy, vz, yaw_rate]`` at mission time ``t_s``.

        Args:
            v: (4,) raw command in the heading frame (may contain NaN).
            t_s: Mission clock, seconds (monotonic, finite).
            motors_off: Passed through; when True the velocity is zero.
        """
        if motors_off:
            return VelocityCommand(0.0, 0.0, 0.0, 0.0, motors_off=True)
        sat = saturate_velocity(np.asarray(v, dtype=np.float64), self.limits)
        if sat is None:
            self.fallback_count += 1
            age = t_s - self._last_v_t_s
            sat = self._last_v.copy() if 0.0 <= age <= self.hold_last_s else np.zeros(4)
            _LOG.warning("non-finite velocity command %r replaced by %r", v, sat)
        else:
            self._last_v = sat
            self._last_v_t_s = t_s
        return VelocityCommand(float(sat[0]), float(sat[1]), float(sat[2]), float(sat[3]))

    def gimbal(self, pitch_rad: float) -> GimbalCommand:
        """Limited gimbal command; a non-finite pitch holds the last valid one."""
        p = clamp_gimbal_pitch(pitch_rad, self.limits)
        if p is None:
            self.fallback_count += 1
            p = self._last_pitch_rad
        self._last_pitch_rad = p
        return GimbalCommand(p)
