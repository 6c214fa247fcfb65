"""Point lasers (SF30 class) and the flight controller's odometry.

Lasers (paper Section 3.2): one pointing straight down and two rolled +-``tilt`` about the body
x axis (towards the body's left and right, i.e. across the road when the UAV is aligned with
it), ray-cast against the ground, the truck's boxes and the deck, with range noise, dropouts
(NaN) and spurious returns. Order as :data:`deckland.messages.LASER_NAMES`.

Odometry: GPS position with a metre-level Gauss-Markov drift plus white noise, velocity with
noise, attitude with noise and a constant compass bias, barometric height with noise.
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray
from deckland.messages import Odometry
from deckland.sim.config import LaserConfig, OdometryConfig
from deckland.sim.truck import Box, TruckState, ray_cast


def laser_directions_b(tilt_rad: float) -> FloatArray:
    """(3, 3) unit directions in the body frame (FLU): down, left, right (rows)."""
    s, c = math.sin(tilt_rad), math.cos(tilt_rad)
    return np.array([[0.0, 0.0, -1.0], [0.0, s, -c], [0.0, -s, -c]])


class Lasers:
    """Three point lasers.

    Args:
        cfg: Laser parameters.
        boxes: Truck boxes to ray-cast against.
        rng: Generator for noise, dropouts and spurious returns.
    """

    def __init__(self, cfg: LaserConfig, boxes: tuple[Box, ...], rng: np.random.Generator
                 ) -> None:
        self.cfg = cfg
        self.boxes = boxes
        self._rng = rng
        self.dirs_b = laser_directions_b(cfg.tilt_rad)
        self.b_t_l = np.array(cfg.b_t_l_m)

    def true_ranges(self, position_w_m: FloatArray, w_R_b: FloatArray, truck: TruckState | None
                    ) -> tuple[FloatArray, list[str]]:
        """Noise-free ranges (inf when nothing within ``max_range_m``) and what each hit."""
        origin = position_w_m + w_R_b @ self.b_t_l
        dirs = self.dirs_b @ w_R_b.T
        out = np.empty(3)
        hits = []
        for i in range(3):
            r, what = ray_cast(origin, dirs[i], truck, self.boxes, self.cfg.max_range_m)
            out[i] = r
            hits.append(what)
        return out, hits

    def measure(self, position_w_m: FloatArray, w_R_b: FloatArray, truck: TruckState | None
                ) -> FloatArray:
        """One noisy reading (3,), metres; NaN for dropouts and out-of-range."""
        c = self.cfg
        rng = self._rng
        true, _ = self.true_ranges(position_w_m, w_R_b, truck)
        u = rng.random(6)
        noise = rng.normal(0.0, c.noise_sigma_m, size=3) if c.noise_sigma_m > 0 else np.zeros(3)
        out = np.full(3, np.nan)
        for i in range(3):
            r = true[i]
            if u[i] < c.dropout_probability:
                continue
            if u[3 + i] < c.spurious_probability:
                hi = min(r, c.max_range_m) if math.isfinite(r) else c.max_range_m
                out[i] = c.min_range_m + (hi - c.min_range_m) * float(rng.random())
                continue
            if not math.isfinite(r):
                continue
            m = r + float(noise[i])
            if m < c.min_range_m or m > c.max_range_m:
                continue
            out[i] = m
        return out


class OdometrySensor:
    """Flight-controller estimate built from the truth with drift and noise.

    Args:
        cfg: Odometry parameters.
        rng: Generator (initial drift, noise, compass bias).
    """

    def __init__(self, cfg: OdometryConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.drift = rng.normal(0.0, cfg.position_drift_sigma_m, size=3) * np.array(
            [1.0, 1.0, 0.5])
        self.yaw_bias = float(rng.normal(0.0, cfg.yaw_bias_sigma_rad))
        self.baro_bias = float(rng.normal(0.0, 0.3))
        self._last_t: float | None = None

    def measure(self, t_s: float, position_w_m: FloatArray, velocity_w_mps: FloatArray,
                w_R_b: FloatArray) -> Odometry:
        """One estimate at truth time ``t_s``."""
        c = self.cfg
        rng = self._rng
        if self._last_t is not None:
            dt = t_s - self._last_t
            a = dt / c.position_drift_tau_s
            self.drift += -a * self.drift + c.position_drift_sigma_m * math.sqrt(2.0 * a) * (
                rng.standard_normal(3) * np.array([1.0, 1.0, 0.5]))
        self._last_t = t_s
        n = rng.standard_normal(10)
        pos = position_w_m + self.drift + c.position_noise_sigma_m * n[0:3]
        vel = velocity_w_mps + c.velocity_noise_sigma_mps * n[3:6]
        # Z-Y-X angles of w_R_b (a valid rotation by construction: no re-validation)
        p = math.asin(max(-1.0, min(1.0, -float(w_R_b[2, 0]))))
        r = math.atan2(float(w_R_b[2, 1]), float(w_R_b[2, 2]))
        y = math.atan2(float(w_R_b[1, 0]), float(w_R_b[0, 0]))
        s = c.attitude_noise_sigma_rad
        yaw = math.remainder(y + self.yaw_bias + s * float(n[8]), 2.0 * math.pi)
        baro = float(position_w_m[2]) + self.baro_bias + c.baro_noise_sigma_m * float(n[9])
        return Odometry(t_s, pos, vel, r + s * float(n[6]), p + s * float(n[7]), yaw, baro)
