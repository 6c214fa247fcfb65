"""Compass (yaw) bias from flight: GPS course versus the commanded heading-frame velocity.

A flight controller executes heading-frame velocity commands in the *true* heading frame of the
airframe, while the reported yaw carries a compass bias of a few degrees. Converting a world
velocity (the deck's, from GPS-referenced odometry) to the heading frame with the biased yaw then
rotates the feed-forward by the bias: at 15 km/h a 2 deg bias is a 0.15 m/s lateral disturbance
that IBVS, whose lateral gain is weak high above the deck, turns into a ~0.5 m offset.

The bias is observable whenever the UAV flies steadily: the GPS course ``atan2(v_w)`` equals the
true yaw plus the direction of the velocity the flight controller is executing in its heading
frame. That velocity is modelled as the commanded one through a first-order lag
(``response_tau_s``); samples are used only while the command is steady and the speed is
above ``min_speed_mps``, and the estimate is a first-order filter of those samples.
``corrected yaw = reported yaw - bias``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, positive_float
from deckland.frames import wrap_angle

__all__ = ["HeadingBiasConfig", "HeadingBiasEstimator"]


@dataclass(frozen=True)
class HeadingBiasConfig:
    """Parameters of :class:`HeadingBiasEstimator`.

    Attributes:
        response_tau_s: Time constant of the flight controller's velocity response, s.
        min_speed_mps: Samples need both the modelled and the GPS speed above this, m/s.
        max_mismatch_mps: Samples need ``|v_cmd - v_model|`` below this (steady command), m/s.
        time_constant_s: Time constant of the bias filter, s.
        max_bias_rad: Samples implying a larger bias are discarded; the estimate is clamped.
    """

    response_tau_s: float = 0.4
    min_speed_mps: float = 2.0
    max_mismatch_mps: float = 0.3
    time_constant_s: float = 1.5
    max_bias_rad: float = math.radians(10.0)

    def __post_init__(self) -> None:
        for name in (
            "response_tau_s",
            "min_speed_mps",
            "max_mismatch_mps",
            "time_constant_s",
            "max_bias_rad",
        ):
            positive_float(getattr(self, name), name)


class HeadingBiasEstimator:
    """Online estimate of ``reported yaw - true yaw`` (see the module docstring)."""

    def __init__(self, config: HeadingBiasConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (bias 0)."""
        self._v_model_h: FloatArray = np.zeros(2)
        self.bias_rad = 0.0
        self.samples = 0

    def update(
        self, v_cmd_h_mps: FloatArray, v_w_mps: FloatArray, yaw_reported_rad: float, dt_s: float
    ) -> float:
        """Advance by ``dt_s`` with the command in force and the odometry of this tick.

        Args:
            v_cmd_h_mps: (2,) horizontal command sent for the last interval, heading frame, m/s.
            v_w_mps: (2,) or (3,) odometry velocity in ENU, m/s.
            yaw_reported_rad: Reported yaw, radians.
            dt_s: Elapsed time, seconds (>= 0).

        Returns:
            The bias estimate, radians.
        """
        cfg = self.config
        cmd = np.asarray(v_cmd_h_mps, dtype=np.float64).reshape(-1)[:2]
        v_w = np.asarray(v_w_mps, dtype=np.float64).reshape(-1)[:2]
        if (
            cmd.shape != (2,)
            or v_w.shape != (2,)
            or not (np.all(np.isfinite(cmd)) and np.all(np.isfinite(v_w)))
            or not (math.isfinite(yaw_reported_rad) and math.isfinite(dt_s) and dt_s > 0.0)
        ):
            return self.bias_rad
        self._v_model_h = self._v_model_h + min(1.0, dt_s / cfg.response_tau_s) * (
            cmd - self._v_model_h
        )
        steady = float(np.linalg.norm(cmd - self._v_model_h)) < cfg.max_mismatch_mps
        fast = (
            float(np.linalg.norm(self._v_model_h)) > cfg.min_speed_mps
            and float(np.linalg.norm(v_w)) > cfg.min_speed_mps
        )
        if steady and fast:
            course_w = math.atan2(v_w[1], v_w[0])
            course_h = math.atan2(self._v_model_h[1], self._v_model_h[0])
            sample = wrap_angle(yaw_reported_rad + course_h - course_w)
            if abs(sample) <= cfg.max_bias_rad:
                k = min(1.0, dt_s / cfg.time_constant_s)
                self.bias_rad = wrap_angle(self.bias_rad + k * wrap_angle(sample - self.bias_rad))
                self.bias_rad = min(max(self.bias_rad, -cfg.max_bias_rad), cfg.max_bias_rad)
                self.samples += 1
        return self.bias_rad
