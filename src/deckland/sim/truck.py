"""The vehicle carrying the deck: body geometry (boxes), its motion along the road, ray casts.

Truck frame ``T``: origin on the ground below the body centre, x forward (heading), y left,
z up. The deck frame ``D`` (see :mod:`deckland.sim.deck`) sits at
``(deck_center_x_m, 0, deck.height_m)`` in ``T`` with the same axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from deckland._validate import FloatArray
from deckland.sim.config import TruckConfig
from deckland.sim.world import Track


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in the truck frame.

    Attributes:
        name: Part name ("chassis", "cab", "wheel", "post", "deck").
        lo_t_m: (3,) minimum corner, metres.
        hi_t_m: (3,) maximum corner, metres.
        albedo: Grey level of its faces (0-255).
    """

    name: str
    lo_t_m: tuple[float, float, float]
    hi_t_m: tuple[float, float, float]
    albedo: int

    def corners(self) -> FloatArray:
        """(8, 3) corners in the truck frame; index bits (x, y, z) = (i & 1, i & 2, i & 4)."""
        lo, hi = self.lo_t_m, self.hi_t_m
        return np.array(
            [[(hi if i & 1 else lo)[0], (hi if i & 2 else lo)[1], (hi if i & 4 else lo)[2]]
             for i in range(8)]
        )


@lru_cache(maxsize=32)
def truck_boxes(cfg: TruckConfig) -> tuple[Box, ...]:
    """The truck body as boxes, the deck plate last (its top face is the textured deck)."""
    hl, hw = 0.5 * cfg.length_m, 0.5 * cfg.width_m
    d = cfg.deck
    deck_lo_z = d.height_m - cfg.deck_thickness_m
    boxes = [
        Box("chassis", (-hl, -hw, cfg.chassis_bottom_m), (hl, hw, cfg.chassis_top_m), 70),
        Box("cab", (hl - cfg.cab_length_m, -hw + 0.05, cfg.chassis_top_m),
            (hl, hw - 0.05, cfg.cab_top_m), 115),
    ]
    wx = hl - 0.6
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            y0, y1 = sorted((sy * (hw - 0.32), sy * (hw - 0.04)))
            boxes.append(Box("wheel", (sx * wx - 0.33, y0, 0.0), (sx * wx + 0.33, y1,
                                                                   cfg.chassis_bottom_m), 28))
    hs = 0.5 * d.side_m
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            px = cfg.deck_center_x_m + sx * (hs - 0.08)
            py = sy * (min(hs, hw) - 0.08)
            boxes.append(Box("post", (px - 0.03, py - 0.03, cfg.chassis_top_m),
                             (px + 0.03, py + 0.03, deck_lo_z), 55))
    boxes.append(Box("deck", (cfg.deck_center_x_m - hs, -hs, deck_lo_z),
                     (cfg.deck_center_x_m + hs, hs, d.height_m), 190))
    return tuple(boxes)


@dataclass(frozen=True)
class TruckState:
    """Ground truth of the truck (never shown to controllers).

    Attributes:
        t_s: Time, seconds.
        s_m: Arc length of the centreline point it is at, metres (wrapped).
        position_w_m: (3,) truck-frame origin in ENU (on the ground), metres.
        heading_rad: Yaw in ENU, radians.
        velocity_w_mps: (3,) velocity of the truck frame origin, m/s.
        yaw_rate_radps: Yaw rate, rad/s.
        speed_mps: Speed along the road, m/s.
    """

    t_s: float
    s_m: float
    position_w_m: FloatArray
    heading_rad: float
    velocity_w_mps: FloatArray
    yaw_rate_radps: float
    speed_mps: float

    def w_R_t(self) -> FloatArray:
        """(3, 3) truck-to-world rotation."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_truck(self, p_w_m: FloatArray) -> FloatArray:
        """World points (..., 3) to the truck frame."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        d = np.asarray(p_w_m, dtype=np.float64) - self.position_w_m
        out = np.empty_like(d)
        out[..., 0] = c * d[..., 0] + s * d[..., 1]
        out[..., 1] = -s * d[..., 0] + c * d[..., 1]
        out[..., 2] = d[..., 2]
        return out

    def to_world(self, p_t_m: FloatArray) -> FloatArray:
        """Truck-frame points (..., 3) to the world."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        p = np.asarray(p_t_m, dtype=np.float64)
        out = np.empty_like(p)
        out[..., 0] = c * p[..., 0] - s * p[..., 1] + self.position_w_m[0]
        out[..., 1] = s * p[..., 0] + c * p[..., 1] + self.position_w_m[1]
        out[..., 2] = p[..., 2] + self.position_w_m[2]
        return out

    def point_velocity_w(self, p_w_m: FloatArray) -> FloatArray:
        """(3,) world velocity of a point rigidly attached to the truck, m/s."""
        r = np.asarray(p_w_m, dtype=np.float64) - self.position_w_m
        w = self.yaw_rate_radps
        out: FloatArray = self.velocity_w_mps + np.array([-w * r[1], w * r[0], 0.0])
        return out


def deck_center_w(state: TruckState, cfg: TruckConfig) -> FloatArray:
    """(3,) world position of the deck centre (top surface), metres."""
    return state.to_world(np.array([cfg.deck_center_x_m, 0.0, cfg.deck.height_m]))


def curve_limited_speed_mps(cfg: TruckConfig, track: Track) -> float:
    """Highest speed the track's tightest curve allows the truck, m/s.

    ``v_max = sqrt(max_lateral_accel_mps2 * R_min)`` (inf on a road without curves).
    """
    return math.sqrt(cfg.max_lateral_accel_mps2 * track.min_radius_m)


class TrafficProfile:
    """A seeded traffic speed profile: hold a speed, then accelerate or brake to a new one.

    Target speeds are uniform in ``[traffic_min_speed_mps, traffic_max_speed_mps]``; each is
    held for ``U(0.5, 1.5) * traffic_hold_s`` seconds after it is reached, and reached at
    ``+-traffic_accel_mps2``. Starts at ``speed_mps``, holding.

    Args:
        cfg: Truck parameters (``traffic_accel_mps2 > 0``).
        rng: Random generator of the profile (its own stream).
    """

    def __init__(self, cfg: TruckConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.speed_mps = cfg.speed_mps
        self._target = cfg.speed_mps
        self._hold_s = self._draw_hold()

    def _draw_hold(self) -> float:
        return float(self._rng.uniform(0.5, 1.5)) * self.cfg.traffic_hold_s

    def step(self, dt_s: float) -> float:
        """Advance by ``dt_s`` seconds; returns the new nominal speed, m/s."""
        cfg = self.cfg
        gap = self._target - self.speed_mps
        if gap == 0.0:
            self._hold_s -= dt_s
            if self._hold_s <= 0.0:
                self._target = float(self._rng.uniform(cfg.traffic_min_speed_mps,
                                                       cfg.traffic_max_speed_mps))
                self._hold_s = self._draw_hold()
        else:
            dv = cfg.traffic_accel_mps2 * dt_s
            self.speed_mps = self._target if abs(gap) <= dv else self.speed_mps + math.copysign(
                dv, gap)
        return self.speed_mps


class Truck:
    """A human-driven truck following the road centreline.

    Speed varies slowly (Ornstein-Uhlenbeck, relative ``speed_variation_frac``) about the
    nominal speed (``speed_mps``, or a :class:`TrafficProfile` when ``traffic_accel_mps2 > 0``)
    and never exceeds the track's curve limit (:func:`curve_limited_speed_mps`); the driver
    wanders laterally: an OU intended offset (``lateral_wander_m``) that the truck follows with
    a first-order lag (``lateral_response_tau_s``); the state's lateral velocity is the exact
    derivative of its lateral position (constant over each step).

    Args:
        cfg: Truck parameters.
        track: Road centreline.
        rng: Random generator for speed and wander variation (and the traffic profile).
    """

    def __init__(self, cfg: TruckConfig, track: Track, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.track = track
        self._rng = rng
        self._s = cfg.start_s_m
        self._t = 0.0
        self._speed_x = 0.0  # OU state, unit variance
        self._lat_x = 0.0  # OU state of the driver's intended offset, unit variance
        self._lat_m = 0.0  # the truck's lateral offset from the centreline, metres
        self._lat_rate = 0.0  # its rate over the last step, m/s
        self._noise = rng.standard_normal((4096, 2))
        self._k = 0
        self.speed_limit_mps = curve_limited_speed_mps(cfg, track)
        self._traffic: TrafficProfile | None = None
        self._nominal_mps = cfg.speed_mps
        if cfg.traffic_accel_mps2 > 0.0:
            seed = int(rng.integers(0, 2**63 - 1))
            self._traffic = TrafficProfile(cfg, np.random.default_rng(seed))
        self._state: TruckState | None = self._make_state(0.0)

    @property
    def state(self) -> TruckState:
        """Current truth state (built lazily after each step)."""
        if self._state is None:
            self._state = self._make_state(self._lat_rate)
        return self._state

    def _make_state(self, lat_rate: float) -> TruckState:
        speed = self._speed()
        p, h = self.track.point_at(self._s)
        lat = self._lat_m
        nx, ny = -math.sin(h), math.cos(h)
        kappa = self.track.curvature_at(self._s)
        yaw_rate = speed * kappa
        heading = h + (math.atan2(lat_rate, speed) if speed > 0.1 else 0.0)
        # d/dt (p(s) + lat n(s)) = v (1 - kappa lat) t + lat_rate n (dn/ds = -kappa t)
        v_t = speed * (1.0 - kappa * lat)
        vel = np.array([v_t * math.cos(h) + lat_rate * nx, v_t * math.sin(h) + lat_rate * ny,
                        0.0])
        return TruckState(self._t, self._s % self.track.length_m,
                          np.array([p[0] + lat * nx, p[1] + lat * ny, 0.0]), heading, vel,
                          yaw_rate, speed)

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` seconds (read :attr:`state` for the new state)."""
        cfg = self.cfg
        if self._k >= self._noise.shape[0]:
            self._noise = self._rng.standard_normal((4096, 2))
            self._k = 0
        n1, n2 = self._noise[self._k]
        self._k += 1
        a1 = dt_s / cfg.speed_variation_tau_s
        self._speed_x += -a1 * self._speed_x + math.sqrt(2.0 * a1) * n1
        a2 = dt_s / cfg.lateral_wander_tau_s
        self._lat_x += -a2 * self._lat_x + math.sqrt(2.0 * a2) * n2
        # the truck follows the intended offset with a lag (a driver does not jerk the wheel):
        # the lateral velocity is the position's derivative, not the OU's white-noise one
        intended = cfg.lateral_wander_m * self._lat_x
        step = (intended - self._lat_m) * min(1.0, dt_s / cfg.lateral_response_tau_s)
        self._lat_m += step
        self._lat_rate = step / dt_s
        if self._traffic is not None:
            self._nominal_mps = self._traffic.step(dt_s)
        self._s += self._speed() * dt_s
        self._t += dt_s
        self._state = None

    def _speed(self) -> float:
        cfg = self.cfg
        v = self._nominal_mps * (1.0 + cfg.speed_variation_frac * self._speed_x)
        return min(max(0.0, v), self.speed_limit_mps)


def ray_cast(
    origin_w_m: FloatArray,
    direction_w: FloatArray,
    truck: TruckState | None,
    boxes: tuple[Box, ...],
    max_range_m: float = math.inf,
) -> tuple[float, str]:
    """Distance along a ray to the first hit on the ground plane or a truck box.

    Args:
        origin_w_m: (3,) ray origin, ENU metres.
        direction_w: (3,) unit direction, ENU.
        truck: Truck pose (None: ground only).
        boxes: Truck boxes (:func:`truck_boxes`).
        max_range_m: Beyond this the ray is a miss.

    Returns:
        ``(range_m, what)``: ``what`` is "ground", a box name, or "none" (range inf).
    """
    ox, oy, oz = float(origin_w_m[0]), float(origin_w_m[1]), float(origin_w_m[2])
    dx, dy, dz = float(direction_w[0]), float(direction_w[1]), float(direction_w[2])
    best, what = math.inf, "none"
    if dz < -1e-12:
        t = -oz / dz
        if t >= 0.0:
            best, what = t, "ground"
    if truck is not None:
        c, s = math.cos(truck.heading_rad), math.sin(truck.heading_rad)
        rx, ry = ox - float(truck.position_w_m[0]), oy - float(truck.position_w_m[1])
        o = (c * rx + s * ry, -s * rx + c * ry, oz - float(truck.position_w_m[2]))
        d = (c * dx + s * dy, -s * dx + c * dy, dz)
        for box in boxes:
            t0, t1 = 0.0, best
            hit = True
            for k in range(3):
                if abs(d[k]) < 1e-12:
                    if o[k] < box.lo_t_m[k] or o[k] > box.hi_t_m[k]:
                        hit = False
                        break
                    continue
                inv = 1.0 / d[k]
                ta, tb = (box.lo_t_m[k] - o[k]) * inv, (box.hi_t_m[k] - o[k]) * inv
                if ta > tb:
                    ta, tb = tb, ta
                t0, t1 = max(t0, ta), min(t1, tb)
                if t0 > t1:
                    hit = False
                    break
            if hit and t0 < best:
                best, what = t0, box.name
    if best > max_range_m:
        return math.inf, "none"
    return best, what
