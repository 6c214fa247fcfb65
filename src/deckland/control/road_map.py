"""The known road map: where the vehicle will turn, and the deck moved along the road.

A vehicle follows its road: on a known track (the MBZIRC figure 8) its turn rate at arc length
``s`` is ``speed * curvature(s)``, known before the turn begins, while the deck's own track
(:mod:`deckland.mission.path`) sees a turn only after it started, and not at all while the deck
is out of view (the blind final). This module turns a sampled centreline into a
:class:`RoadMap` and predicts a vehicle on it (pure functions; frames ENU, metres, seconds):

* :func:`nearest_arc_length_m`: the arc length of the centreline point nearest a position;
* :meth:`RoadMap.heading_at_rad`, :meth:`RoadMap.curvature_at_per_m`: the road's tangent
  direction (unwrapped along the road) and its curvature;
* :func:`road_turn_rate_radps`: the turn rate the road imposes on a vehicle at a position and
  speed (the coordinated-turn rate of :class:`deckland.control.estimator.DeckVelocityEstimator`);
* :func:`predict_on_road`: a vehicle carried along the road at its speed, keeping its lateral
  offset from the centreline (exact for a vehicle driving parallel to the centreline).

The map is in the odometry's (GPS) frame: the mission's deck positions are off the map by the
UAV's position error (about a metre); the along-road error shifts the predicted curve entry by
that distance, a lateral one only the offset the vehicle is believed to drive at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float

__all__ = [
    "RoadMap",
    "curvature_bounds_per_m",
    "curvature_spread_per_m",
    "nearest_arc_length_m",
    "predict_on_road",
    "road_fits_track",
    "road_turn_rate_radps",
]

#: Shortest centreline segment kept when building a map, metres (shorter ones are merged).
_MIN_SEGMENT_M = 1e-6

#: Half width of the road searched around a known arc length, metres.
NEAR_WINDOW_M = 25.0

#: Farthest a deck track may lie from the map's centreline and still be on that road, metres
#: (the UAV's GPS error plus a lane or two).
MAP_MAX_OFFSET_M = 5.0

#: Largest angle between a moving deck's velocity and the road's direction on that road, rad.
MAP_MAX_HEADING_ERROR_RAD = math.radians(60.0)

#: Below this speed a deck track's direction says nothing about the road, m/s.
MAP_MIN_HEADING_SPEED_MPS = 1.0


@dataclass(frozen=True, eq=False)
class RoadMap:
    """A road centreline sampled as a polyline (ENU metres).

    Attributes:
        points_w_m: (N, 2) centreline points along the direction of travel.
        s_m: (N,) arc length of each point from the first, metres.
        heading_rad: (N,) unwrapped direction of travel at each point (ENU yaw), radians: the
            direction of the segment to the next point (the last repeats the one before).
        closed: Whether the road is a loop (the last point joins the first).
    """

    points_w_m: FloatArray
    s_m: FloatArray
    heading_rad: FloatArray
    closed: bool

    @classmethod
    def from_polyline(cls, points_w_m: object, closed: bool) -> RoadMap:
        """Build a map from centreline points (in the direction of travel).

        Args:
            points_w_m: (N, 2) or (N, 3) points (only x, y are used), ENU metres, N >= 2.
            closed: Whether the road is a loop: a closing segment from the last point to the
                first is added unless they coincide.

        Raises:
            ValueError: Fewer than two distinct points, or non-finite coordinates.
        """
        a = np.asarray(points_w_m, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] not in (2, 3):
            raise ValueError(f"points_w_m: expected shape (N, 2) or (N, 3), got {a.shape}")
        pts = as_float_array(a[:, :2], "points_w_m", (None, 2))
        keep = [0]
        for i in range(1, pts.shape[0]):
            if float(np.hypot(*(pts[i] - pts[keep[-1]]))) > _MIN_SEGMENT_M:
                keep.append(i)
        pts = pts[keep]
        if closed and pts.shape[0] >= 2 and float(np.hypot(*(pts[-1] - pts[0]))) > _MIN_SEGMENT_M:
            pts = np.vstack([pts, pts[:1]])
        if pts.shape[0] < 2:
            raise ValueError("points_w_m: need at least two distinct points")
        d = np.diff(pts, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        s = np.concatenate([[0.0], np.cumsum(seg)])
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        heading = np.concatenate([h, h[-1:]])
        return cls(pts, s, heading, bool(closed))

    @property
    def length_m(self) -> float:
        """Length of the centreline, metres."""
        return float(self.s_m[-1])

    def _wrap_s(self, s_m: float) -> float:
        if self.closed:
            return float(s_m) % self.length_m
        return min(max(float(s_m), 0.0), self.length_m)

    def point_at_w_m(self, s_m: float) -> FloatArray:
        """(2,) the centreline point at arc length ``s_m`` (wrapped on a loop, clamped else)."""
        s = self._wrap_s(finite_float(s_m, "s_m"))
        return np.array([np.interp(s, self.s_m, self.points_w_m[:, 0]),
                         np.interp(s, self.s_m, self.points_w_m[:, 1])])

    def heading_at_rad(self, s_m: float) -> float:
        """Unwrapped road direction at ``s_m``, radians: continuous along the road.

        On a loop, arc lengths beyond one lap add the heading gained per lap (0 for a figure 8,
        ``2 pi`` for a circle), so differences of this give the road's turn between two points.
        """
        s = finite_float(s_m, "s_m")
        # piecewise linear between segment midpoints: the heading of segment i holds at its
        # middle, so the turn at a vertex is spread over the two half segments beside it
        mid = 0.5 * (self.s_m[:-1] + self.s_m[1:])
        hs = self.heading_rad[:-1]
        if not self.closed:
            return float(np.interp(min(max(s, 0.0), self.length_m), mid, hs))
        length = self.length_m
        laps = math.floor(s / length)
        s -= laps * length
        per_lap = self.turn_per_lap_rad
        mid = np.concatenate([[mid[-1] - length], mid, [mid[0] + length]])
        hs = np.concatenate([[hs[-1] - per_lap], hs, [hs[0] + per_lap]])
        return float(np.interp(s, mid, hs)) + laps * per_lap

    @property
    def turn_per_lap_rad(self) -> float:
        """The heading a loop gains per lap (0 for a figure 8, 2 pi for a left circle), rad."""
        if not self.closed:
            return 0.0
        turn = float(self.heading_rad[-2] - self.heading_rad[0])
        return round(turn / (2.0 * math.pi)) * 2.0 * math.pi

    @property
    def vertex_curvature_per_m(self) -> FloatArray:
        """(N - 1,) curvature at the vertices ``s_m[:-1]``, 1/m: the turn over the half segments.

        Vertex ``i`` turns from segment ``i - 1`` to segment ``i``; the first vertex is the
        loop's join on a closed road (the last segment into the first), 0 on an open one.
        Cached: the map is immutable.
        """
        cached = self.__dict__.get("_vertex_curvature")
        if cached is None:
            seg = np.diff(self.s_m)
            h = self.heading_rad[:-1]
            turn = np.diff(h)
            k = turn / np.maximum(0.5 * (seg[:-1] + seg[1:]), _MIN_SEGMENT_M)
            join = 0.0
            if self.closed and seg.shape[0] >= 2:
                join = (h[0] + self.turn_per_lap_rad - h[-1]) / max(
                    0.5 * (seg[0] + seg[-1]), _MIN_SEGMENT_M)
            cached = np.concatenate([[join], k])
            object.__setattr__(self, "_vertex_curvature", cached)
        out: FloatArray = cached
        return out

    def curvature_at_per_m(self, s_m: float, window_m: float = 1.0) -> float:
        """Signed curvature of the road at ``s_m`` (positive: a left turn), 1/m.

        The heading change over ``window_m`` centred on ``s_m`` divided by ``window_m``.
        """
        s = finite_float(s_m, "s_m")
        w = max(finite_float(window_m, "window_m"), 1e-3)
        return (self.heading_at_rad(s + 0.5 * w) - self.heading_at_rad(s - 0.5 * w)) / w


def curvature_bounds_per_m(road: RoadMap, s_lo_m: float, s_hi_m: float) -> tuple[float, float]:
    """``(smallest, largest)`` curvature of the road between two arc lengths, 1/m.

    Over the map's vertices in ``[s_lo_m, s_hi_m]`` and the vertex either side of it (the
    window's ends lie on the segments they bracket; :attr:`RoadMap.vertex_curvature_per_m`).
    On a loop the window wraps; on an open road it is clipped to the road.

    Args:
        road: The map.
        s_lo_m: Start of the window, metres.
        s_hi_m: End of the window (>= ``s_lo_m``), metres.

    Raises:
        ValueError: Non-finite bounds, or ``s_hi_m < s_lo_m``.
    """
    lo, hi = finite_float(s_lo_m, "s_lo_m"), finite_float(s_hi_m, "s_hi_m")
    if hi < lo:
        raise ValueError(f"s_hi_m: {hi} is below s_lo_m {lo}")
    k_v, s_v = road.vertex_curvature_per_m, road.s_m[:-1]
    if road.closed:
        # the vertices of every lap the window touches, and a lap either side
        length = road.length_m
        laps = np.arange(math.floor(lo / length) - 1, math.floor(hi / length) + 2)
        s_v = (s_v[None, :] + laps[:, None] * length).ravel()
        k_v = np.tile(k_v, laps.shape[0])
    # the vertices in the window and the one either side of it (the window's ends lie on the
    # segments they bracket)
    i_lo = max(int(np.searchsorted(s_v, lo, side="right")) - 1, 0)
    i_hi = min(int(np.searchsorted(s_v, hi, side="left")), s_v.shape[0] - 1)
    ks = k_v[i_lo:i_hi + 1]
    return float(ks.min()), float(ks.max())


def curvature_spread_per_m(road: RoadMap, s_lo_m: float, s_hi_m: float) -> float:
    """How much the road's curvature changes between two arc lengths, 1/m.

    The largest minus the smallest of :func:`curvature_bounds_per_m`: 0 along a straight or a
    constant arc, ``1 / R`` across the entry or the exit of an arc of radius ``R``.

    Raises:
        ValueError: Non-finite bounds, or ``s_hi_m < s_lo_m``.
    """
    k_min, k_max = curvature_bounds_per_m(road, s_lo_m, s_hi_m)
    return k_max - k_min


def nearest_arc_length_m(
    road: RoadMap, position_w_m: object, near_s_m: float | None = None,
    window_m: float = NEAR_WINDOW_M,
) -> tuple[float, float]:
    """``(s_m, lateral_m)``: the nearest centreline point's arc length and the signed offset.

    Args:
        road: The map.
        position_w_m: (2,) or (3,) position, ENU metres (x, y used).
        near_s_m: If given, only the road within ``window_m`` of this arc length is searched
            (where the road crosses itself, as the figure 8 does, the vehicle stays on the
            branch it drives on); None: the whole road.
        window_m: Half width of that search window, metres.

    Returns:
        The arc length of the nearest point on the polyline, metres (within ``[0, length)``
        on a loop), and the position's offset from it to the left of the direction of travel,
        metres.
    """
    p = as_float_array(np.asarray(position_w_m, dtype=np.float64).ravel()[:2], "position_w_m",
                       (2,))
    a = road.points_w_m[:-1]
    d = road.points_w_m[1:] - a
    seg2 = np.einsum("ij,ij->i", d, d)
    u = np.clip(np.einsum("ij,ij->i", p - a, d) / seg2, 0.0, 1.0)
    foot = a + u[:, None] * d
    dist2 = np.einsum("ij,ij->i", p - foot, p - foot)
    if near_s_m is not None and math.isfinite(near_s_m):
        s_seg = road.s_m[:-1] + u * np.sqrt(seg2)
        gap = np.abs(s_seg - float(near_s_m))
        if road.closed:
            gap = np.minimum(gap % road.length_m, (-gap) % road.length_m)
        dist2 = np.where(gap <= window_m, dist2, np.inf)
        if not np.any(np.isfinite(dist2)):
            return nearest_arc_length_m(road, p)
    i = int(np.argmin(dist2))
    s = float(road.s_m[i] + u[i] * math.sqrt(float(seg2[i])))
    t = d[i] / math.sqrt(float(seg2[i]))
    r = p - foot[i]
    return s, float(t[0] * r[1] - t[1] * r[0])


def road_turn_rate_radps(
    road: RoadMap, position_w_m: object, velocity_w_mps: object, near_s_m: float | None = None
) -> float:
    """The turn rate the road imposes on a vehicle here at this velocity, rad/s.

    ``speed_along * curvature(s)`` at the nearest centreline point (searched near
    ``near_s_m`` if given, :func:`nearest_arc_length_m`); 0 for a vehicle standing or driving
    against the road's direction.
    """
    v = as_float_array(np.asarray(velocity_w_mps, dtype=np.float64).ravel()[:2],
                       "velocity_w_mps", (2,))
    s, _ = nearest_arc_length_m(road, position_w_m, near_s_m)
    h = road.heading_at_rad(s)
    along = float(v[0] * math.cos(h) + v[1] * math.sin(h))
    return max(along, 0.0) * road.curvature_at_per_m(s)


def road_fits_track(
    road: RoadMap, s_m: float, lateral_m: float, velocity_w_mps: object
) -> bool:
    """Whether a deck track at ``(s_m, lateral_m)`` moving at ``velocity_w_mps`` is on the road.

    A map of another road (a site file's stale track, the wrong direction of travel) must not
    steer the prediction: the track fits when it lies within :data:`MAP_MAX_OFFSET_M` of the
    centreline and, moving faster than :data:`MAP_MIN_HEADING_SPEED_MPS`, within
    :data:`MAP_MAX_HEADING_ERROR_RAD` of the road's direction there.

    Args:
        road: The map.
        s_m: The track's arc length (:func:`nearest_arc_length_m`), metres.
        lateral_m: Its signed offset from the centreline, metres.
        velocity_w_mps: (2,) its velocity, ENU m/s.
    """
    if not (math.isfinite(s_m) and math.isfinite(lateral_m)):
        return False
    if abs(lateral_m) > MAP_MAX_OFFSET_M:
        return False
    v = np.asarray(velocity_w_mps, dtype=np.float64).ravel()[:2]
    speed = float(np.hypot(v[0], v[1])) if v.size == 2 else math.nan
    if not math.isfinite(speed):
        return False
    if speed < MAP_MIN_HEADING_SPEED_MPS:
        return True
    h = road.heading_at_rad(s_m)
    along = float(v[0] * math.cos(h) + v[1] * math.sin(h))
    return along >= speed * math.cos(MAP_MAX_HEADING_ERROR_RAD)


def predict_on_road(
    road: RoadMap, position_w_m: object, velocity_w_mps: object, dt_s: float,
    near_s_m: float | None = None, lane_offset_m: float | None = None,
    accel_w_mps2: object = None,
) -> tuple[FloatArray, FloatArray]:
    """A vehicle carried ``dt_s`` along the road at its speed (positions, velocity ENU).

    The vehicle advances by ``speed_along * dt_s`` along the centreline (``speed_along``: its
    velocity's component along the road, at least 0) in its lane: its position moves as the
    point ``lane_offset_m`` left of the centreline does, and the rest of its offset from the
    centreline (the map's misalignment: positions measured in a frame off the map by the UAV's
    position error) is carried along unturned. A velocity across the road (a driver's wander,
    which reverses within a fraction of a second) is not integrated into the position. The
    velocity keeps its angle to the road and turns with it. With ``accel_w_mps2``, its
    component along the road changes the speed along it by ``a t`` (the arc length by
    ``a t^2 / 2``; a braking vehicle stops, it does not reverse).

    Args:
        road: The map.
        position_w_m: (2,) position now, ENU metres.
        velocity_w_mps: (2,) velocity now, m/s.
        dt_s: Horizon, seconds (>= 0; a negative one is taken as 0).
        near_s_m: The vehicle's arc length if known (:func:`nearest_arc_length_m`).
        lane_offset_m: The vehicle's offset left of the centreline, metres; None: all of its
            offset from the nearest centreline point (a map without misalignment).
        accel_w_mps2: (2,) the vehicle's acceleration now, ENU m/s^2; None: constant speed.

    Returns:
        ``(position_w_m, velocity_w_mps)`` after ``dt_s``, each (2,).
    """
    p = as_float_array(np.asarray(position_w_m, dtype=np.float64).ravel()[:2], "position_w_m",
                       (2,))
    v = as_float_array(np.asarray(velocity_w_mps, dtype=np.float64).ravel()[:2],
                       "velocity_w_mps", (2,))
    t = max(finite_float(dt_s, "dt_s"), 0.0)
    s0, lat = nearest_arc_length_m(road, p, near_s_m)
    h0 = road.heading_at_rad(s0)
    along = max(float(v[0] * math.cos(h0) + v[1] * math.sin(h0)), 0.0)
    a_along = 0.0
    if accel_w_mps2 is not None:
        a = as_float_array(np.asarray(accel_w_mps2, dtype=np.float64).ravel()[:2],
                           "accel_w_mps2", (2,))
        a_along = float(a[0] * math.cos(h0) + a[1] * math.sin(h0))
    t_move = t if a_along >= 0.0 or along + a_along * t >= 0.0 else along / -a_along
    s1 = s0 + along * t_move + 0.5 * a_along * t_move * t_move
    h1 = road.heading_at_rad(s1)
    dh = h1 - h0
    c, sn = math.cos(dh), math.sin(dh)
    v1 = np.array([c * v[0] - sn * v[1], sn * v[0] + c * v[1]])
    if a_along != 0.0:
        dv = max(along + a_along * t_move, 0.0) - along
        v1 = v1 + dv * np.array([math.cos(h1), math.sin(h1)])
    lane = lat if lane_offset_m is None else finite_float(lane_offset_m, "lane_offset_m")
    n0 = np.array([-math.sin(h0), math.cos(h0)])
    n1 = np.array([-math.sin(h1), math.cos(h1)])
    # the displacement of the lane's point; the rest of the offset rides along unturned
    p1 = p + road.point_at_w_m(s1) - road.point_at_w_m(s0) + lane * (n1 - n0)
    return p1, v1
