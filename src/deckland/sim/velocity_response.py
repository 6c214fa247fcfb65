"""Velocity-response presets: how an autopilot shapes a velocity set-point before its loop.

The embedded multirotor's velocity loop (:class:`deckland.sim.dynamics.Multirotor`) answers a
2 m/s step from hover as a fast DJI M100-class flight controller does (1.30, 1.84, 1.96, 1.99 m/s
after 0.5, 1, 2, 4 s). PX4 and ArduPilot answer the same MAVLink velocity set-point more slowly
(issue 9, measured in their SITLs): ArduPilot copter 0.39, 1.48, 1.90, 2.01 m/s after 0.5, 1, 2,
4 s; PX4 with the SIH quadrotor 0.62, 1.20, 1.53, 1.74, 1.88 m/s after 0.5, 1, 2, 4, 8 s, settling
about 6 % short. A preset reproduces such a response by filtering the world-frame set-point
before the multirotor's own loop sees it:

- ``ardupilot``: a jerk- and acceleration-limited S-curve, as ArduPilot's position controller
  shapes guided velocity commands (fitted: 4 m/s^3, 2.5 m/s^2 = ``WPNAV_ACCEL``'s default,
  horizontally; its defaults ``PSC_JERK_Z`` = 5 m/s^3 and ``WPNAV_ACCEL_Z`` = 1 m/s^2
  vertically, not measured), with the shaped acceleration fed forward to the inner loop.
- ``px4``: a fast first-order path (gain 0.6, 0.2 s) plus a slow one (gain 0.34, 2 s: the
  velocity PID's small integral action against drag), whose steady-state gains sum to 0.94
  (the measured 6 % shortfall). PX4 flies
  offboard velocity set-points without a trajectory smoother, and its vertical velocity loop is
  stiff (``MPC_Z_VEL_P_ACC`` = 4), so the vertical axis is left to the embedded loop
  (assumption: PX4's vertical step response was not measured).
- ``m100``: no filter (the embedded loop unchanged, bit-identical).

The filters are pure state machines on plain floats (a few hundred ns per physics step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Protocol


class VelocityResponse(Enum):
    """Which autopilot's velocity-set-point response the simulated multirotor reproduces."""

    M100 = "m100"  # DJI M100-class SDK velocity mode: the embedded loop as is
    PX4 = "px4"  # PX4 offboard velocity set-points (SIH quadrotor)
    ARDUPILOT = "ardupilot"  # ArduPilot copter GUIDED velocity set-points


def parse_velocity_response(value: object, name: str = "velocity_response") -> VelocityResponse:
    """``VelocityResponse`` from an enum member or its name; a clear error otherwise.

    Args:
        value: A :class:`VelocityResponse` or one of ``"m100"``, ``"px4"``, ``"ardupilot"``.
        name: Field or option name used in the error message.

    Raises:
        ValueError: On an unknown name.
        TypeError: On a value that is neither a member nor a string.
    """
    if isinstance(value, VelocityResponse):
        return value
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected one of m100, px4, ardupilot, got {value!r}")
    try:
        return VelocityResponse(value.lower())
    except ValueError:
        allowed = ", ".join(m.value for m in VelocityResponse)
        msg = f"{name}: unknown velocity response {value!r} (known: {allowed})"
        raise ValueError(msg) from None


class SetpointShaper(Protocol):
    """Filters the world-frame velocity set-point once per physics step."""

    def shape(self, sp_w_mps: tuple[float, float, float], dt_s: float,
              velocity_gain_per_s: float) -> tuple[float, float, float]:
        """Set-point for the multirotor's P loop (ENU, m/s)."""


@dataclass(frozen=True)
class SCurveParams:
    """Jerk- and acceleration-limited shaping of one channel (horizontal vector or vertical).

    Attributes:
        max_jerk_mps3: Jerk limit of the shaped set-point, m/s^3.
        max_accel_mps2: Acceleration limit of the shaped set-point, m/s^2.
        approach_gain_per_s: Acceleration per unit of velocity error near the set-point (the
            linear part of a square-root controller), 1/s.
    """

    max_jerk_mps3: float
    max_accel_mps2: float
    approach_gain_per_s: float


def scurve_accel_target(err_mps: float, p: SCurveParams) -> float:
    """Acceleration magnitude towards the set-point that still stops there under the jerk limit.

    Braking from acceleration ``a`` to 0 at jerk ``J`` changes the velocity by ``a^2 / (2 J)``,
    so the largest acceleration with a remaining error ``e`` is ``sqrt(2 J e)``; it is also
    capped by the acceleration limit and by ``approach_gain_per_s * e`` (linear near the
    set-point, so that the filter settles without chatter).

    Args:
        err_mps: Velocity error (set-point minus shaped velocity), m/s; its sign is ignored.
        p: Limits.

    Returns:
        The target acceleration magnitude, m/s^2 (>= 0).
    """
    e = abs(err_mps)
    return min(p.max_accel_mps2, math.sqrt(2.0 * p.max_jerk_mps3 * e), p.approach_gain_per_s * e)


class SCurveShaper:
    """ArduPilot-like set-point shaping: S-curve velocity with acceleration feed-forward.

    The shaped velocity ``v_s`` and acceleration ``a_s`` follow the raw set-point under the jerk
    and acceleration limits (the horizontal pair as one vector); the output
    ``v_s + a_s / k_p`` makes the multirotor's P loop command ``k_p (v_s - v) + a_s``, i.e.
    track the S-curve with acceleration feed-forward.

    Args:
        horizontal: Limits of the horizontal (x, y) channel.
        vertical: Limits of the vertical channel.
    """

    def __init__(self, horizontal: SCurveParams, vertical: SCurveParams) -> None:
        self.h = horizontal
        self.z = vertical
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]

    def shape(self, sp_w_mps: tuple[float, float, float], dt_s: float,
              velocity_gain_per_s: float) -> tuple[float, float, float]:
        """Advance the S-curve by ``dt_s``; returns the P loop's set-point, ENU m/s."""
        v, a = self.v, self.a
        # horizontal: one vector channel
        ex, ey = sp_w_mps[0] - v[0], sp_w_mps[1] - v[1]
        en = math.hypot(ex, ey)
        if en > 0.0:
            mag = scurve_accel_target(en, self.h)
            tx, ty = ex / en * mag, ey / en * mag
        else:
            tx = ty = 0.0
        dx, dy = tx - a[0], ty - a[1]
        dn = math.hypot(dx, dy)
        jl = self.h.max_jerk_mps3 * dt_s
        if dn > jl:
            dx, dy = dx * jl / dn, dy * jl / dn
        a[0] += dx
        a[1] += dy
        # vertical
        ez = sp_w_mps[2] - v[2]
        tz = math.copysign(scurve_accel_target(ez, self.z), ez)
        jz = self.z.max_jerk_mps3 * dt_s
        a[2] += max(-jz, min(jz, tz - a[2]))
        for i in range(3):
            v[i] += a[i] * dt_s
        k = 1.0 / velocity_gain_per_s
        return (v[0] + a[0] * k, v[1] + a[1] * k, v[2] + a[2] * k)


@dataclass(frozen=True)
class LagParams:
    """Two parallel first-order paths from the set-point (horizontal only).

    Attributes:
        fast_gain: Steady-state gain of the fast path.
        fast_tau_s: Time constant of the fast path, s.
        slow_gain: Steady-state gain of the slow (integral-like) path.
        slow_tau_s: Time constant of the slow path, s.
    """

    fast_gain: float
    fast_tau_s: float
    slow_gain: float
    slow_tau_s: float


class LagShaper:
    """PX4-like response: a fast first-order lag plus a slow one, settling short of the set-point.

    Horizontal set-point ``u`` -> ``y_f + y_s`` with ``tau_f y_f' = g_f u - y_f`` and
    ``tau_s y_s' = g_s u - y_s``; the vertical set-point passes unchanged.

    Args:
        params: Gains and time constants.
    """

    def __init__(self, params: LagParams) -> None:
        self.p = params
        self.fast = [0.0, 0.0]
        self.slow = [0.0, 0.0]

    def shape(self, sp_w_mps: tuple[float, float, float], dt_s: float,
              velocity_gain_per_s: float) -> tuple[float, float, float]:
        """Advance the lags by ``dt_s``; returns the P loop's set-point, ENU m/s."""
        p = self.p
        kf = min(1.0, dt_s / p.fast_tau_s)
        ks = min(1.0, dt_s / p.slow_tau_s)
        out = [0.0, 0.0]
        for i in range(2):
            self.fast[i] += kf * (p.fast_gain * sp_w_mps[i] - self.fast[i])
            self.slow[i] += ks * (p.slow_gain * sp_w_mps[i] - self.slow[i])
            out[i] = self.fast[i] + self.slow[i]
        return (out[0], out[1], sp_w_mps[2])


# Fitted to issue 9's step responses (max error 0.04 m/s, tests/unit/test_velocity_response.py);
# ArduPilot's vertical limits are its defaults (WPNAV_ACCEL_Z 1 m/s^2, PSC_JERK_Z 5 m/s^3).
ARDUPILOT_HORIZONTAL = SCurveParams(max_jerk_mps3=4.0, max_accel_mps2=2.5, approach_gain_per_s=2.0)
ARDUPILOT_VERTICAL = SCurveParams(max_jerk_mps3=5.0, max_accel_mps2=1.0, approach_gain_per_s=2.0)
PX4_HORIZONTAL = LagParams(fast_gain=0.6, fast_tau_s=0.2, slow_gain=0.34, slow_tau_s=2.0)


@dataclass(frozen=True)
class ResponseFigures:
    """What a user reads off a 2 m/s velocity step from hover (e.g. in a SITL log).

    Attributes:
        rise_time_s: Time to 63 % of the settled velocity, s (first-order time constant).
        steady_gain: Settled velocity per unit set-point.
    """

    rise_time_s: float
    steady_gain: float


#: The presets' step figures (checked against the simulated step in the tests); the mission is
#: given them as its vehicle-response model (``eval.trial.build_setup``).
RESPONSE_FIGURES: dict[VelocityResponse, ResponseFigures] = {
    VelocityResponse.M100: ResponseFigures(rise_time_s=0.49, steady_gain=1.0),
    VelocityResponse.PX4: ResponseFigures(rise_time_s=0.95, steady_gain=0.94),
    VelocityResponse.ARDUPILOT: ResponseFigures(rise_time_s=0.86, steady_gain=1.0),
}


def make_shaper(response: VelocityResponse) -> SetpointShaper | None:
    """A fresh set-point filter for ``response`` (None for ``m100``: no filter)."""
    if response is VelocityResponse.ARDUPILOT:
        return SCurveShaper(ARDUPILOT_HORIZONTAL, ARDUPILOT_VERTICAL)
    if response is VelocityResponse.PX4:
        return LagShaper(PX4_HORIZONTAL)
    return None
