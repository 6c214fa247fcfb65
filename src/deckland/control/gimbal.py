"""Proportional gimbal-pitch controller keeping the deck centre at a desired image row.

Keipour et al. (Sensors 2022, Section 3.4) keep the gimbal pointed at the deck with a separate
proportional controller while IBVS moves the vehicle. The gimbal's pitch axis is the heading
frame's y axis (the camera's -x axis), so pitching the camera down by ``d`` lowers the angle of
every viewing ray in the camera's y-z plane by exactly ``d``: the ray of normalized ``(x, y)``
has that angle ``atan(y)`` whatever ``x`` is. The pitch error is therefore
``atan(y) - atan(y_des)`` and the command is the set-point

    pitch_cmd = pitch_at_exposure + gain * (atan(y) - atan(y_des)),

clamped so the *gimbal* angle stays in its limits. ``mount_pitch_offset_rad`` is the optical
axis's pitch relative to the reported gimbal pitch (camera pitch = gimbal pitch + offset): it
cancels in the error but shifts which camera pitches the limits allow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from deckland._validate import finite_float, float_in_range

__all__ = ["GimbalPitchController", "pitch_error_rad"]


def pitch_error_rad(y_norm: float, y_desired_norm: float) -> float:
    """Camera pitch change that moves normalized row ``y`` to ``y_desired`` (positive = down).

    Args:
        y_norm: Current normalized image y of the deck centre (image down positive).
        y_desired_norm: Desired normalized image y.

    Returns:
        Radians; positive means the camera must pitch further down.
    """
    return math.atan(y_norm) - math.atan(y_desired_norm)


@dataclass(frozen=True)
class GimbalPitchController:
    """Proportional gimbal-pitch set-point controller.

    Attributes:
        desired_y_norm: Desired normalized image row of the deck centre (0 = image centre).
        gain: Fraction of the pitch error corrected per update, in (0, 1].
        mount_pitch_offset_rad: Optical-axis pitch minus the reported gimbal pitch, radians.
        min_pitch_rad: Lowest gimbal pitch command, radians (0 = forward).
        max_pitch_rad: Highest gimbal pitch command, radians (pi/2 = straight down).
    """

    desired_y_norm: float = 0.0
    gain: float = 0.8
    mount_pitch_offset_rad: float = 0.0
    min_pitch_rad: float = 0.0
    max_pitch_rad: float = math.pi / 2.0

    def __post_init__(self) -> None:
        finite_float(self.desired_y_norm, "desired_y_norm")
        float_in_range(self.gain, "gain", 1e-6, 1.0)
        float_in_range(self.mount_pitch_offset_rad, "mount_pitch_offset_rad", -math.pi, math.pi)
        lo = float_in_range(self.min_pitch_rad, "min_pitch_rad", -math.pi, math.pi)
        hi = float_in_range(self.max_pitch_rad, "max_pitch_rad", -math.pi, math.pi)
        if hi < lo:
            raise ValueError(f"max_pitch_rad: must be >= min_pitch_rad ({lo}), got {hi}")

    def clamp(self, pitch_rad: float) -> float:
        """Clamp a gimbal pitch to ``[min_pitch_rad, max_pitch_rad]``."""
        return min(max(pitch_rad, self.min_pitch_rad), self.max_pitch_rad)

    def command(self, y_norm: float, gimbal_pitch_rad: float) -> float:
        """Gimbal pitch set-point from the deck centre's row.

        Args:
            y_norm: Normalized image y of the deck centre in the image taken at
                ``gimbal_pitch_rad``.
            gimbal_pitch_rad: Reported gimbal pitch when that image was exposed, radians.

        Returns:
            Gimbal pitch command, radians, within the limits (the reported pitch, clamped, if an
            input is not finite).
        """
        if not (math.isfinite(y_norm) and math.isfinite(gimbal_pitch_rad)):
            return self.clamp(gimbal_pitch_rad) if math.isfinite(gimbal_pitch_rad) else (
                self.max_pitch_rad
            )
        camera_pitch = gimbal_pitch_rad + self.mount_pitch_offset_rad
        camera_cmd = camera_pitch + self.gain * pitch_error_rad(y_norm, self.desired_y_norm)
        return self.clamp(camera_cmd - self.mount_pitch_offset_rad)
