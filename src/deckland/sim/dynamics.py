"""Multirotor in SDK velocity mode, gimbal and wind (plain-float state: a few hundred ns per op).

Multirotor (DJI Matrice 100 class, paper Table 1) as its flight controller flies it in
velocity mode:

1. the set-point ``(vx, vy, vz, yaw_rate)`` in the heading frame ``H`` is clamped to the speed
   limits and rotated to ENU with the current yaw, then shaped as the configured autopilot
   does (``velocity_response``: PX4 or ArduPilot presets; none for the M100 default);
2. a P velocity loop plus a disturbance observer (the flight controller's integral action)
   gives the desired acceleration, clamped to the tilt limit horizontally
   (``(g + a_z) tan(max_tilt)``) and ``max_vertical_accel_mps2`` vertically, then shaped by a jerk
   limit;
3. the thrust direction follows the commanded specific force ``a_cmd + g z`` with the attitude
   time constant (so the body tilts and a body-fixed camera tilts with it);
4. the physics integrates thrust, gravity and drag ``-(c_lin + c_quad |v_rel|) v_rel`` on the
   air-relative velocity ``v_rel = v - wind`` (semi-implicit Euler at the fixed physics rate).

Command latency is applied by the runner (a delay line), not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray
from deckland.frames import rot_y, rot_z, rpy_from_rotation
from deckland.messages import GimbalAngles
from deckland.sim.config import GimbalConfig, GimbalMode, MultirotorConfig, WindConfig
from deckland.sim.velocity_response import make_shaper

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class MultirotorState:
    """Truth state of the multirotor (ENU, SI).

    Attributes:
        position_w_m: (3,) body origin, metres.
        velocity_w_mps: (3,) velocity, m/s.
        w_R_b: (3, 3) attitude (FLU body in ENU).
        yaw_rad: Yaw, radians.
        yaw_rate_radps: Yaw rate, rad/s.
        accel_cmd_w_mps2: (3,) jerk-limited acceleration set-point of the velocity loop.
    """

    position_w_m: FloatArray
    velocity_w_mps: FloatArray
    w_R_b: FloatArray
    yaw_rad: float
    yaw_rate_radps: float
    accel_cmd_w_mps2: FloatArray

    @property
    def roll_pitch_yaw(self) -> tuple[float, float, float]:
        """Z-Y-X Euler angles of ``w_R_b``, radians."""
        return rpy_from_rotation(self.w_R_b)

    @property
    def tilt_rad(self) -> float:
        """Angle between the body z axis and the world's up axis, radians."""
        return math.acos(max(-1.0, min(1.0, float(self.w_R_b[2, 2]))))


def attitude_from_thrust(nx: float, ny: float, nz: float, yaw: float) -> FloatArray:
    """``w_R_b`` with body z along the unit thrust direction and the given Z-Y-X yaw.

    The body x axis is perpendicular to ``y_c = (-sin yaw, cos yaw, 0)`` (PX4's
    ``bodyzToAttitude`` construction), so the Z-Y-X Euler yaw of the result is ``yaw`` at any
    tilt: the yaw the odometry reports and the heading frame the velocity set-points are
    rotated by are the same (building the body y axis perpendicular to ``x_c`` instead gives
    an Euler yaw off by about ``roll * pitch``: 8 deg at 18 deg roll and 24 deg pitch).
    """
    cx, cy = math.cos(yaw), math.sin(yaw)
    # x_b = normalize(y_c x n), y_c = (-sin yaw, cos yaw, 0)
    xx, xy, xz = cx * nz, cy * nz, -cy * ny - cx * nx
    ln = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / ln, xy / ln, xz / ln
    # y_b = n x x_b
    yx, yy, yz = ny * xz - nz * xy, nz * xx - nx * xz, nx * xy - ny * xx
    return np.array([[xx, yx, nx], [xy, yy, ny], [xz, yz, nz]])


class Multirotor:
    """Velocity-mode multirotor plant.

    Args:
        cfg: Vehicle parameters.
    """

    def __init__(self, cfg: MultirotorConfig) -> None:
        self.cfg = cfg
        self.p = [float(v) for v in cfg.initial_position_w_m]
        self.v = [0.0, 0.0, 0.0]
        self.a_cmd = [0.0, 0.0, 0.0]
        self.dist = [0.0, 0.0, 0.0]  # disturbance-observer state, m/s^2
        self.n = [0.0, 0.0, 1.0]
        self.yaw = float(cfg.initial_yaw_rad)
        self.yaw_rate = 0.0
        self.motors_off = False
        self._tan_tilt = math.tan(cfg.max_tilt_rad)
        self._shaper = make_shaper(cfg.velocity_response)

    def state(self) -> MultirotorState:
        """Current truth state."""
        n = self.n
        return MultirotorState(
            np.array(self.p), np.array(self.v), attitude_from_thrust(n[0], n[1], n[2], self.yaw),
            self.yaw, self.yaw_rate, np.array(self.a_cmd),
        )

    def w_R_b(self) -> FloatArray:
        """Current attitude."""
        return attitude_from_thrust(self.n[0], self.n[1], self.n[2], self.yaw)

    def step(self, dt_s: float, cmd: tuple[float, float, float, float], motors_off: bool,
             wind_w_mps: tuple[float, float, float]) -> None:
        """Advance by ``dt_s`` under the (already delayed) velocity command.

        Args:
            dt_s: Physics step, seconds.
            cmd: ``(vx, vy, vz, yaw_rate)`` in the heading frame, m/s and rad/s.
            motors_off: Cut thrust (after touchdown).
            wind_w_mps: Air velocity in ENU, m/s.
        """
        c = self.cfg
        g = GRAVITY_MPS2
        vx, vy, vz, wz = cmd
        # 1. set-point limits, heading -> world
        hs = math.hypot(vx, vy)
        if hs > c.max_horizontal_speed_mps:
            k = c.max_horizontal_speed_mps / hs
            vx, vy = vx * k, vy * k
        vz = max(-c.max_vertical_speed_mps, min(c.max_vertical_speed_mps, vz))
        wz = max(-c.max_yaw_rate_radps, min(c.max_yaw_rate_radps, wz))
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        sp = (cy * vx - sy * vy, sy * vx + cy * vy, vz)
        if self._shaper is not None:  # autopilot preset (px4, ardupilot): shaped set-point
            sp = self._shaper.shape(sp, dt_s, c.velocity_gain_per_s)
        # 2. P velocity loop plus a disturbance observer (drag, wind: the flight controller's
        #    integral action without transient wind-up), accel and jerk limits
        a_h_lim = g * self._tan_tilt
        kp = c.velocity_gain_per_s
        ad = [kp * (sp[i] - self.v[i]) - self.dist[i] for i in range(3)]
        ad[2] = max(-c.max_vertical_accel_mps2, min(c.max_vertical_accel_mps2, ad[2]))
        a_h_max = (g + ad[2]) * self._tan_tilt
        ah = math.hypot(ad[0], ad[1])
        if ah > a_h_max:
            ad[0], ad[1] = ad[0] * a_h_max / ah, ad[1] * a_h_max / ah
        dj = [ad[i] - self.a_cmd[i] for i in range(3)]
        jn = math.sqrt(dj[0] ** 2 + dj[1] ** 2 + dj[2] ** 2)
        jmax = c.max_jerk_mps3 * dt_s
        if jn > jmax:
            dj = [d * jmax / jn for d in dj]
        a = self.a_cmd
        for i in range(3):
            a[i] += dj[i]
        # 3. thrust direction follows the commanded specific force
        fx, fy, fz = a[0], a[1], a[2] + g
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        k_att = min(1.0, dt_s / c.attitude_tau_s)
        n = self.n
        nx = n[0] + k_att * (fx / fn - n[0])
        ny = n[1] + k_att * (fy / fn - n[1])
        nz = n[2] + k_att * (fz / fn - n[2])
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        self.n = [nx / nn, ny / nn, nz / nn]
        thrust = 0.0 if motors_off else fn
        # 4. physics
        rx, ry, rz = (self.v[0] - wind_w_mps[0], self.v[1] - wind_w_mps[1],
                      self.v[2] - wind_w_mps[2])
        sp_air = math.sqrt(rx * rx + ry * ry + rz * rz)
        kd = c.drag_linear_per_s + c.drag_quadratic_per_m * sp_air
        acc = (thrust * self.n[0] - kd * rx, thrust * self.n[1] - kd * ry,
               thrust * self.n[2] - g - kd * rz)
        k_obs = min(1.0, c.disturbance_observer_bandwidth_per_s * dt_s)
        dlim = (a_h_lim, a_h_lim, c.max_vertical_accel_mps2)
        for i in range(3):
            self.v[i] += acc[i] * dt_s
            self.p[i] += self.v[i] * dt_s
            # observed disturbance: actual minus commanded acceleration, low-passed
            dd = self.dist[i] + k_obs * (acc[i] - a[i] - self.dist[i])
            self.dist[i] = max(-dlim[i], min(dlim[i], dd))
        k_yaw = min(1.0, dt_s / c.yaw_tau_s)
        self.yaw_rate += k_yaw * (wz - self.yaw_rate)
        self.yaw = math.remainder(self.yaw + self.yaw_rate * dt_s, 2.0 * math.pi)
        self.motors_off = motors_off


class Gimbal:
    """Camera mount: stabilised 3-axis gimbal (pitch rate-limited) or fixed to the body.

    Args:
        cfg: Gimbal parameters.
        rng: Generator for the reported-angle noise.
    """

    def __init__(self, cfg: GimbalConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.pitch_rad = cfg.initial_pitch_rad if cfg.mode is GimbalMode.STABILISED else 0.0

    def step(self, dt_s: float, pitch_cmd_rad: float) -> None:
        """Move the pitch towards the command at the rate limit (stabilised mode only)."""
        if self.cfg.mode is not GimbalMode.STABILISED:
            return
        c = self.cfg
        target = max(c.min_pitch_rad, min(c.max_pitch_rad, pitch_cmd_rad))
        d = target - self.pitch_rad
        lim = c.max_pitch_rate_radps * dt_s
        self.pitch_rad += max(-lim, min(lim, d))

    def angles(self, w_R_b: FloatArray, yaw_rad: float) -> GimbalAngles:
        """True camera angles relative to the heading frame ``H``."""
        if self.cfg.mode is GimbalMode.STABILISED:
            return GimbalAngles(0.0, self.pitch_rad, 0.0)
        h_R_m = rot_z(-yaw_rad) @ w_R_b @ rot_y(self.cfg.fixed_pitch_rad)
        r, p, y = rpy_from_rotation(h_R_m)
        return GimbalAngles(r, p, y)

    def measured(self, truth: GimbalAngles) -> GimbalAngles:
        """Reported angles: truth plus encoder/IMU noise."""
        s = self.cfg.angle_noise_rad
        if s <= 0.0:
            return truth
        n = self._rng.normal(0.0, s, size=3)
        return GimbalAngles(truth.roll_rad + float(n[0]), truth.pitch_rad + float(n[1]),
                            truth.yaw_rad + float(n[2]))


class Wind:
    """Steady wind plus Dryden-type gusts: first-order shaped noise with time constant L / V.

    Args:
        cfg: Wind parameters.
        rng: Generator for the gusts.
    """

    def __init__(self, cfg: WindConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.steady = (cfg.steady_speed_mps * math.cos(cfg.direction_rad),
                       cfg.steady_speed_mps * math.sin(cfg.direction_rad), 0.0)
        sig = cfg.gust_sigma_mps
        self.sigma = (sig, sig, sig * cfg.gust_vertical_fraction)
        self.gust = [float(rng.normal(0.0, s)) if s > 0 else 0.0 for s in self.sigma]
        self._noise = rng.standard_normal((4096, 3)) if sig > 0 else np.zeros((1, 3))
        self._k = 0

    def current(self) -> tuple[float, float, float]:
        """Air velocity now (steady plus gust), ENU, m/s."""
        return (self.steady[0] + self.gust[0], self.steady[1] + self.gust[1],
                self.steady[2] + self.gust[2])

    def step(self, dt_s: float, airspeed_mps: float) -> tuple[float, float, float]:
        """Advance the gust state; returns the air velocity in ENU, m/s."""
        if self.cfg.gust_sigma_mps > 0.0:
            if self._k >= self._noise.shape[0]:
                self._noise = self._rng.standard_normal((4096, 3))
                self._k = 0
            nz = self._noise[self._k]
            self._k += 1
            a = dt_s * max(airspeed_mps, 2.0) / self.cfg.gust_length_scale_m
            q = math.sqrt(2.0 * a)
            for i in range(3):
                self.gust[i] += -a * self.gust[i] + self.sigma[i] * q * float(nz[i])
        return (self.steady[0] + self.gust[0], self.steady[1] + self.gust[1],
                self.steady[2] + self.gust[2])
