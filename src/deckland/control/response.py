"""A first-order model of the flight controller's velocity tracking, and commands shaped by it.

The mission's guidance (IBVS gains, catch-up, blind final) was tuned on a vehicle whose
velocity loop answers a step with a time constant of about 0.4 s (DJI M100 SDK velocity mode).
PX4 and ArduPilot answer MAVLink velocity set-points two to three times more slowly (issue 9):
when the vehicle passes below the hovering UAV, the deck then runs several metres ahead before
the UAV has matched its speed, and IBVS, whose horizontal gain is weak high above the deck,
needs seconds to close that gap. Knowing the vehicle's response, the mission can command it so
that it responds as the guidance expects.

Model (horizontal, heading frame, per axis): ``tau v' = G u - v`` with the command ``u``, the
velocity ``v``, the time constant ``tau`` and the steady-state gain ``G`` (PX4's velocity loop
settles about 6 % short). Requiring the nominal response ``tau_n v' = v_d - v`` toward the
desired velocity ``v_d`` gives the *pre-compensated* command

    u = (v + (tau / tau_n) (v_d - v)) / G,

which equals ``v_d`` when ``tau = tau_n`` and ``G = 1`` (no change for the nominal vehicle), and
otherwise adds the velocity error the slower loop still has to make up. It is the inverse of the
lag composed with the nominal lag (a lead-lag pre-filter), driven by the measured velocity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array, positive_float

__all__ = [
    "VelocityResponseModel",
    "precompensate_command",
    "precompensate_velocity",
    "predict_relative_position",
    "predict_velocity",
    "relative_after_lag",
]


@dataclass(frozen=True)
class VelocityResponseModel:
    """First-order horizontal velocity response of the flight controller.

    Attributes:
        tau_s: Time constant of the velocity response to a step set-point, s (> 0).
        steady_gain: Steady-state velocity per unit set-point (1 = no shortfall), in (0.5, 1.5].
    """

    tau_s: float = 0.4
    steady_gain: float = 1.0

    def __post_init__(self) -> None:
        positive_float(self.tau_s, "tau_s")
        g = positive_float(self.steady_gain, "steady_gain")
        if not 0.5 < g <= 1.5:
            raise ValueError(f"steady_gain: must be in (0.5, 1.5], got {g}")


def precompensate_velocity(
    v_desired_h_mps: object,
    v_measured_h_mps: object,
    model: VelocityResponseModel,
    nominal_tau_s: float,
) -> FloatArray:
    """The horizontal command that makes ``model`` respond to ``v_desired`` with ``nominal_tau_s``.

    Args:
        v_desired_h_mps: (2,) desired horizontal velocity (the guidance's command), heading
            frame, m/s.
        v_measured_h_mps: (2,) current horizontal velocity (odometry), heading frame, m/s.
        model: The vehicle's velocity response.
        nominal_tau_s: Response time constant the guidance was tuned for, s (> 0).

    Returns:
        (2,) command ``(v + (tau / tau_n) (v_d - v)) / G``, heading frame, m/s.

    Raises:
        ValueError: On wrong shapes, NaN/inf or a non-positive ``nominal_tau_s``.
    """
    vd = as_float_array(v_desired_h_mps, "v_desired_h_mps", (2,))
    v = as_float_array(v_measured_h_mps, "v_measured_h_mps", (2,))
    ratio = model.tau_s / positive_float(nominal_tau_s, "nominal_tau_s")
    if ratio == 1.0 and model.steady_gain == 1.0:
        return vd.copy()  # the nominal vehicle: the command as it is (no rounding)
    return np.asarray((v + ratio * (vd - v)) / model.steady_gain)


def predict_velocity(
    v_now_mps: object, command_mps: object, model: VelocityResponseModel, horizon_s: float
) -> FloatArray:
    """Velocity after ``horizon_s`` under a constant command (exact solution of the model).

    Args:
        v_now_mps: (n,) velocity now, m/s.
        command_mps: (n,) command held over the horizon, m/s.
        model: The vehicle's velocity response.
        horizon_s: Prediction horizon, s (>= 0).

    Returns:
        (n,) ``G u + (v - G u) exp(-horizon / tau)``, m/s.
    """
    v = np.asarray(v_now_mps, dtype=np.float64)
    u = np.asarray(command_mps, dtype=np.float64)
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"horizon_s: must be finite and >= 0, got {horizon_s}")
    target = model.steady_gain * u
    return np.asarray(target + (v - target) * math.exp(-horizon_s / model.tau_s))


def predict_relative_position(
    rel_w_m: object,
    v_target_w_mps: object,
    v_uav_w_mps: object,
    command_w_mps: object,
    model: VelocityResponseModel,
    horizon_s: float,
) -> FloatArray:
    """Target position relative to the UAV after ``horizon_s`` (target at constant velocity).

    The UAV's velocity follows the held ``command`` through ``model``; integrating
    ``v_target - v_uav(t)`` over the horizon gives

        rel + (v_t - G u) T + (G u - v_0) tau (1 - exp(-T / tau)).

    Args:
        rel_w_m: (n,) target minus UAV position now, metres.
        v_target_w_mps: (n,) target velocity, m/s.
        v_uav_w_mps: (n,) UAV velocity now, m/s.
        command_w_mps: (n,) velocity command held over the horizon (same frame), m/s.
        model: The vehicle's velocity response.
        horizon_s: Horizon ``T``, s (>= 0).

    Returns:
        (n,) predicted relative position, metres.
    """
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"horizon_s: must be finite and >= 0, got {horizon_s}")
    rel = np.asarray(rel_w_m, dtype=np.float64)
    vt = np.asarray(v_target_w_mps, dtype=np.float64)
    v0 = np.asarray(v_uav_w_mps, dtype=np.float64)
    gu = model.steady_gain * np.asarray(command_w_mps, dtype=np.float64)
    lag = model.tau_s * (1.0 - math.exp(-horizon_s / model.tau_s))
    return np.asarray(rel + (vt - gu) * horizon_s + (gu - v0) * lag)


def _heading_to_world(v_h: FloatArray, yaw_rad: float) -> FloatArray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * v_h[0] - s * v_h[1], s * v_h[0] + c * v_h[1]])


def precompensate_command(
    command_h: object,
    velocity_w_mps: object,
    yaw_rad: float,
    model: VelocityResponseModel,
    nominal_tau_s: float,
) -> FloatArray:
    """A ``[vx, vy, vz, yaw_rate]`` command (heading frame) with its horizontal part shaped.

    Args:
        command_h: (4,) the guidance's command in the heading frame ``H``; a non-finite one is
            returned as it is (the command limiter's fallback handles it).
        velocity_w_mps: (2,) or (3,) the UAV's velocity (odometry), ENU, m/s.
        yaw_rad: The UAV's yaw (heading of ``H``), radians.
        model: The vehicle's velocity response.
        nominal_tau_s: Response time constant the guidance was tuned for, s.

    Returns:
        (4,) the command with :func:`precompensate_velocity` applied to ``vx, vy``.
    """
    cmd = np.array(command_h, dtype=np.float64).reshape(-1)
    if cmd.shape != (4,) or not np.all(np.isfinite(cmd)):
        return cmd
    v_w = np.asarray(velocity_w_mps, dtype=np.float64).reshape(-1)[:2]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    v_h = np.array([c * v_w[0] + s * v_w[1], -s * v_w[0] + c * v_w[1]])
    cmd[:2] = precompensate_velocity(cmd[:2], v_h, model, nominal_tau_s)
    return cmd


def relative_after_lag(
    rel_w_m: object,
    v_target_w_mps: object,
    v_uav_w_mps: object,
    command_h: object,
    yaw_rad: float,
    model: VelocityResponseModel,
    horizon_s: float,
) -> FloatArray:
    """:func:`predict_relative_position` in ENU with the held command given in the heading frame.

    Args:
        rel_w_m: (2,) target minus UAV, ENU metres.
        v_target_w_mps: (2,) target velocity, ENU m/s.
        v_uav_w_mps: (2,) or (3,) UAV velocity, ENU m/s.
        command_h: (2,) or (4,) the command held (heading frame; only vx, vy are used).
        yaw_rad: The UAV's yaw, radians.
        model: The vehicle's velocity response.
        horizon_s: Horizon, s (>= 0).

    Returns:
        (2,) predicted relative position, ENU metres.
    """
    u_h = np.asarray(command_h, dtype=np.float64).reshape(-1)[:2]
    v_u = np.asarray(v_uav_w_mps, dtype=np.float64).reshape(-1)[:2]
    v_t = np.asarray(v_target_w_mps, dtype=np.float64).reshape(-1)[:2]
    return predict_relative_position(
        rel_w_m, v_t, v_u, _heading_to_world(u_h, yaw_rad), model, horizon_s
    )
