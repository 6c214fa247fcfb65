"""The MBZIRC 2017 Challenge 1 arena: a 90 x 60 m field with a figure-8 road, and its ground image.

World frame ENU, origin at the arena centre, which is also where the two straights of the 8
cross. The road centreline is two circles of radius ``r`` centred at ``(+-c, 0)`` joined by two
straight lines through the origin at angles ``+-alpha`` with ``sin(alpha) = r / c`` (tangent to
both circles). The truck drives: straight from the origin up-right, clockwise round the right
circle, straight through the origin up-left, counter-clockwise round the left circle, back to
the origin (arc length ``s`` measured from the origin along that loop).

The track map is static knowledge the mission may use (a hover point on the road, whether a
stretch is straight); the truck's live position is truth and is not.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache

import cv2
import numpy as np

import deckland.frames as frames_module
from deckland._validate import FloatArray, as_float_array, finite_float
from deckland.frames import wrap_angle
from deckland.sim.cache import cached_image
from deckland.sim.config import TrackKind, WorldConfig


class SegmentKind(Enum):
    """Shape of a track segment."""

    STRAIGHT = "straight"
    ARC = "arc"


@dataclass(frozen=True)
class TrackSegment:
    """One piece of the centreline.

    Attributes:
        kind: Straight or circular arc.
        s0_m: Arc length at the segment's start, metres.
        length_m: Segment length, metres.
        start_w_m: (x, y) start point (straight) or circle centre (arc), metres.
        heading0_rad: Heading at the start (straight) or start polar angle (arc), radians.
        radius_m: Arc radius (0 for straights), metres.
        turn: +1 counter-clockwise (left turn), -1 clockwise, 0 straight.
    """

    kind: SegmentKind
    s0_m: float
    length_m: float
    start_w_m: tuple[float, float]
    heading0_rad: float
    radius_m: float = 0.0
    turn: int = 0

    def point_at(self, ds_m: float) -> tuple[float, float, float]:
        """``(x, y, heading)`` at ``ds_m`` metres into the segment."""
        if self.kind is SegmentKind.STRAIGHT:
            c, s = math.cos(self.heading0_rad), math.sin(self.heading0_rad)
            return self.start_w_m[0] + ds_m * c, self.start_w_m[1] + ds_m * s, self.heading0_rad
        phi = self.heading0_rad + self.turn * ds_m / self.radius_m
        x = self.start_w_m[0] + self.radius_m * math.cos(phi)
        y = self.start_w_m[1] + self.radius_m * math.sin(phi)
        return x, y, wrap_angle(phi + self.turn * math.pi / 2.0)

    def closest(self, x: float, y: float) -> tuple[float, float]:
        """``(ds_m, distance_m)`` of the segment point closest to ``(x, y)``."""
        if self.kind is SegmentKind.STRAIGHT:
            c, s = math.cos(self.heading0_rad), math.sin(self.heading0_rad)
            dx, dy = x - self.start_w_m[0], y - self.start_w_m[1]
            t = min(max(dx * c + dy * s, 0.0), self.length_m)
        else:
            dx, dy = x - self.start_w_m[0], y - self.start_w_m[1]
            ang = math.atan2(dy, dx)
            sweep = self.length_m / self.radius_m
            rel = ((ang - self.heading0_rad) * self.turn) % (2.0 * math.pi)
            if rel > sweep:  # outside the arc: nearer end
                rel = sweep if rel - sweep < 2.0 * math.pi - rel else 0.0
            t = rel * self.radius_m
        px, py, _ = self.point_at(t)
        return t, math.hypot(x - px, y - py)


class Track:
    """The figure-8 road centreline, parametrised by arc length (closed loop).

    Args:
        radius_m: Radius of the two circles, metres.
        center_offset_m: Distance of the circle centres from the origin along x, metres.
    """

    def __init__(self, radius_m: float = 18.0, center_offset_m: float = 24.0) -> None:
        r = finite_float(radius_m, "radius_m")
        c = finite_float(center_offset_m, "center_offset_m")
        if not 0.0 < r < c:
            raise ValueError(f"radius_m: need 0 < radius_m < center_offset_m, got {r}, {c}")
        self.radius_m = r
        self.center_offset_m = c
        a = math.asin(r / c)
        self.crossing_angle_rad = a
        ls = math.sqrt(c * c - r * r)
        arc = r * (math.pi + 2.0 * a)
        ca, sa = math.cos(a), math.sin(a)
        t_br = (c * ca * ca, -c * sa * ca)  # bottom tangent point of the right circle
        t_tl = (-c * ca * ca, c * sa * ca)  # top tangent point of the left circle
        t_bl = (-c * ca * ca, -c * sa * ca)
        segs: list[TrackSegment] = []
        s0 = 0.0

        def add(seg_kind: SegmentKind, length: float, start: tuple[float, float],
                h0: float, rad: float = 0.0, turn: int = 0) -> None:
            nonlocal s0
            segs.append(TrackSegment(seg_kind, s0, length, start, h0, rad, turn))
            s0 += length

        add(SegmentKind.STRAIGHT, ls, (0.0, 0.0), a)
        add(SegmentKind.ARC, arc, (c, 0.0), math.pi / 2.0 + a, r, -1)
        add(SegmentKind.STRAIGHT, 2.0 * ls, t_br, math.pi - a)
        add(SegmentKind.ARC, arc, (-c, 0.0), math.pi / 2.0 - a, r, +1)
        add(SegmentKind.STRAIGHT, ls, t_bl, a)
        del t_tl
        self.segments: tuple[TrackSegment, ...] = tuple(segs)
        self._starts = [sg.s0_m for sg in segs]
        self.length_m: float = s0
        self.period_w_m: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_segments(
        cls, segments: tuple[TrackSegment, ...], period_w_m: tuple[float, float]
    ) -> Track:
        """A road made of ``segments`` (contiguous from arc length 0), repeated endlessly.

        Args:
            segments: One period of the road, ``s0_m`` increasing from 0.
            period_w_m: (x, y) displacement of the road after one period, metres; (0, 0) for a
                closed loop (arc length wraps), otherwise arc length grows without bound and
                the road repeats shifted by this vector.
        """
        if not segments:
            raise ValueError("segments: need at least one segment")
        self = cls.__new__(cls)
        arcs = [sg.radius_m for sg in segments if sg.kind is SegmentKind.ARC]
        self.radius_m = min(arcs) if arcs else math.inf
        self.center_offset_m = math.nan
        self.crossing_angle_rad = math.nan
        self.segments = tuple(segments)
        self._starts = [sg.s0_m for sg in segments]
        self.length_m = segments[-1].s0_m + segments[-1].length_m
        self.period_w_m = (float(period_w_m[0]), float(period_w_m[1]))
        return self

    @classmethod
    def from_config(cls, world: WorldConfig) -> Track:
        """The track of a :class:`WorldConfig` (the figure 8 or the highway)."""
        if world.track_kind is TrackKind.HIGHWAY:
            from deckland.sim.highway import highway_track

            return highway_track(world)
        return cls(world.track_radius_m, world.track_center_offset_m)

    @property
    def closed(self) -> bool:
        """Whether the road is a closed loop (arc length wraps) rather than an endless road."""
        return self.period_w_m == (0.0, 0.0)

    @property
    def min_radius_m(self) -> float:
        """Radius of the tightest curve, metres (inf without curves)."""
        arcs = [sg.radius_m for sg in self.segments if sg.kind is SegmentKind.ARC]
        return min(arcs) if arcs else math.inf

    def segment_at(self, s_m: float) -> tuple[TrackSegment, float]:
        """The segment containing arc length ``s_m`` (wrapped) and the offset into it."""
        s = finite_float(s_m, "s_m") % self.length_m
        i = max(0, bisect.bisect_right(self._starts, s) - 1)
        seg = self.segments[i]
        return seg, min(s - seg.s0_m, seg.length_m)

    def point_at(self, s_m: float) -> tuple[FloatArray, float]:
        """Centreline point and heading at arc length ``s_m`` (wrapped to the loop).

        Returns:
            ``(position_w_m, heading_rad)``: (2,) ENU position, metres; road direction (ENU yaw).
        """
        seg, ds = self.segment_at(s_m)
        x, y, h = seg.point_at(ds)
        if not self.closed:  # endless road: the k-th repetition is shifted k periods
            k = math.floor(finite_float(s_m, "s_m") / self.length_m)
            x += k * self.period_w_m[0]
            y += k * self.period_w_m[1]
        return np.array([x, y]), h

    def curvature_at(self, s_m: float) -> float:
        """Signed curvature at ``s_m`` (1/m, positive = left turn; 0 on straights)."""
        seg, _ = self.segment_at(s_m)
        return 0.0 if seg.kind is SegmentKind.STRAIGHT else seg.turn / seg.radius_m

    def is_straight(self, s_m: float, margin_m: float = 0.0) -> bool:
        """Whether the road is straight from ``s_m - margin_m`` to ``s_m + margin_m``."""
        return all(
            self.curvature_at(s_m + d) == 0.0 for d in np.linspace(-margin_m, margin_m, 5)
        )

    def nearest(self, position_w_m: object) -> float:
        """Arc length of the centreline point nearest to a (2,) or (3,) ENU position, metres.

        At the crossing both straights are equally near; the first one found is returned. On
        an endless road (not :attr:`closed`) the arc length is not wrapped.
        """
        p = np.asarray(position_w_m, dtype=np.float64).ravel()
        p = as_float_array(p[:2], "position_w_m", (2,))
        if not self.closed:  # endless road: search the repetitions around the point
            per = np.array(self.period_w_m)
            k0 = math.floor(float(p @ per) / float(per @ per))
            best_k = (math.inf, 0.0)
            for k in (k0 - 1, k0, k0 + 1):
                q = p - k * per
                for seg in self.segments:
                    t, d = seg.closest(float(q[0]), float(q[1]))
                    if d < best_k[0] - 1e-12:
                        best_k = (d, k * self.length_m + seg.s0_m + t)
            return best_k[1]
        best = (math.inf, 0.0)
        for seg in self.segments:
            t, d = seg.closest(float(p[0]), float(p[1]))
            if d < best[0] - 1e-12:
                best = (d, seg.s0_m + t)
        return best[1] % self.length_m

    def sample(self, spacing_m: float = 0.25) -> FloatArray:
        """(N, 3) ``(x, y, heading)`` along the closed loop every ``spacing_m`` metres."""
        n = max(8, math.ceil(self.length_m / spacing_m))
        out = np.empty((n + 1, 3))
        for i, s in enumerate(np.linspace(0.0, self.length_m, n + 1)):
            seg, ds = self.segment_at(float(s) if i < n else self.length_m - 1e-9)
            out[i] = seg.point_at(ds)
        return out


@dataclass(frozen=True)
class GroundMap:
    """The ground's albedo as one large image and its map to the world plane z = 0.

    Attributes:
        image: (rows, cols) uint8 albedo (read-only).
        px_per_m: Resolution, pixels per metre.
        x_min_m: World x of the image's left edge, metres.
        y_max_m: World y of the image's top edge, metres.
        mean_value: Mean grey level (used beyond the image's border).
        wrap: Whether the image tiles the plane (an endless road's ground repeats with its
            period; the renderer then wraps instead of filling with ``mean_value``).
    """

    image: np.ndarray
    px_per_m: float
    x_min_m: float
    y_max_m: float
    mean_value: int
    wrap: bool = False

    def texture_px_to_world_m(self) -> FloatArray:
        """(3, 3) affine map from pixel indices ``(col, row, 1)`` (centres) to ``(x, y, 1)``."""
        s = 1.0 / self.px_per_m
        return np.array(
            [[s, 0.0, self.x_min_m + 0.5 * s], [0.0, -s, self.y_max_m - 0.5 * s], [0, 0, 1.0]]
        )

    def world_to_px(self, xy_w_m: FloatArray) -> FloatArray:
        """(N, 2) world (x, y) -> (N, 2) continuous pixel coordinates (centres at integers)."""
        xy = np.asarray(xy_w_m, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(
            [(xy[:, 0] - self.x_min_m) * self.px_per_m - 0.5,
             (self.y_max_m - xy[:, 1]) * self.px_per_m - 0.5]
        )


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float,
                 amplitude: float, dst: np.ndarray | None = None) -> np.ndarray:
    """Smooth random field (bicubic upsampling of a coarse grid), float32.

    ``dst``: an (H, W) float32 buffer to write it into (no new image allocated).
    """
    gh = max(2, int(shape[0] / cell_px) + 2)
    gw = max(2, int(shape[1] / cell_px) + 2)
    coarse = rng.normal(0.0, amplitude, size=(gh, gw)).astype(np.float32)
    if dst is None:
        return cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    cv2.resize(coarse, (shape[1], shape[0]), dst=dst, interpolation=cv2.INTER_CUBIC)
    return dst


def _tiled_grain(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Pixel-scale white noise, tiled from a 1024 x 1024 patch to bound memory, float32."""
    tile = rng.normal(0.0, sigma, size=(1024, 1024)).astype(np.float32)
    reps = (shape[0] // 1024 + 1, shape[1] // 1024 + 1)
    return np.tile(tile, reps)[: shape[0], : shape[1]]


def _add_tiled_grain(rng: np.random.Generator, field_: np.ndarray, sigma: float) -> None:
    """``field_ += _tiled_grain(rng, field_.shape, sigma)``, in place and tile by tile.

    The same draws and sums, without the full-size tiled copy.
    """
    tile = rng.normal(0.0, sigma, size=(1024, 1024)).astype(np.float32)
    rows, cols = field_.shape
    for r in range(0, rows, 1024):
        for c in range(0, cols, 1024):
            blk = field_[r:r + 1024, c:c + 1024]
            blk += tile[: blk.shape[0], : blk.shape[1]]


def _draw_lane_edges(img: np.ndarray, gm: GroundMap, line: FloatArray, road_width_m: float,
                     ppm: float, closed: bool = False) -> None:
    """Paint the road's two edge lines, 0.15 m inside its edges, on the ground image.

    Args:
        img: Ground image being drawn, uint8, modified in place.
        gm: Its pixel mapping (only ``world_to_px`` is used).
        line: (N, 3) road centre line samples ``(x, y, heading)``, ENU metres and radians.
        road_width_m: Road width, metres.
        ppm: Ground pixels per metre.
        closed: Whether the line is a closed loop.
    """
    half = 0.5 * road_width_m - 0.15
    for side in (-1.0, 1.0):
        nx = -np.sin(line[:, 2]) * side * half
        ny = np.cos(line[:, 2]) * side * half
        edge = gm.world_to_px(np.column_stack([line[:, 0] + nx, line[:, 1] + ny]))
        _draw_polyline(img, edge, 205, 0.12 * ppm, closed=closed)


def _draw_polyline(img: np.ndarray, pts_px: FloatArray, value: int, width_px: float,
                   closed: bool = False) -> None:
    sh = 4
    p = np.round(pts_px * (1 << sh)).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(img, [p], closed, int(value), max(1, round(width_px)), cv2.LINE_AA, sh)


def build_ground(world: WorldConfig) -> GroundMap:
    """Ground albedo image of the arena (cached per configuration).

    The base (noise, road, lane lines: ~1 s) is cached per world without the distractors, so
    worlds differing only in ``distractor_count`` cost a copy plus the drawing (~20 ms).

    Contents: mottled grass/dirt noise at several scales, darker asphalt road 3 m wide along the
    track with white edge lines and a dashed centre line, and distractors a circle detector may
    fire on: painted white rings and discs of various sizes, arcs, straight lines, arrows and
    dark tyre-mark arcs (as on the real test grounds in ``../shared/data/mbzirc_deck``).
    """
    if world.track_kind is TrackKind.HIGHWAY:
        from deckland.sim.highway import build_highway_ground

        return build_highway_ground(world)
    return _build_ground_cached(world)


@lru_cache(maxsize=2)
def _base_ground_cached(world: WorldConfig) -> GroundMap:
    ppm = world.ground_px_per_m
    w_m = world.arena_x_m + 2.0 * world.ground_margin_m
    h_m = world.arena_y_m + 2.0 * world.ground_margin_m
    sources = (__file__, frames_module.__file__)  # the drawing code and the track's angles
    img = cached_image("ground", world, sources, lambda: _base_ground_image(world))
    return GroundMap(img, ppm, -0.5 * w_m, 0.5 * h_m, int(np.mean(img[::16, ::16])))


def _base_ground_image(world: WorldConfig) -> np.ndarray:
    """The ground without distractors (noise, road, lane lines), uint8."""
    track = Track.from_config(world)
    rng = np.random.default_rng(np.random.SeedSequence([world.texture_seed, 2017]))
    ppm = world.ground_px_per_m
    w_m = world.arena_x_m + 2.0 * world.ground_margin_m
    h_m = world.arena_y_m + 2.0 * world.ground_margin_m
    cols, rows = round(w_m * ppm), round(h_m * ppm)
    gm = GroundMap(np.zeros((1, 1), np.uint8), ppm, -0.5 * w_m, 0.5 * h_m, 0)
    # grass/dirt: levels and pixel-scale texture matched to the real frames (mean ~135-160,
    # high-pass std ~10-15 grey levels after the camera's sampling)
    # 142 + n1 + n2 + n3 + n4 + grain, summed in this order in float32 (in place: the image
    # is large, ~17 Mpx)
    shape = (rows, cols)
    tmp = np.empty(shape, np.float32)
    field_ = np.full(shape, 142.0, np.float32)
    for cell_m, amp in ((12.0, 10.0), (3.0, 8.0), (0.6, 8.0), (0.12, 10.0)):
        field_ += _value_noise(rng, shape, cell_m * ppm, amp, dst=tmp)
    _add_tiled_grain(rng, field_, 16.0)
    img = np.clip(field_, 0, 255, out=field_).astype(np.uint8)
    del field_
    # road
    line = track.sample(0.2)
    pts = gm.world_to_px(line[:, :2])
    road = np.zeros_like(img)
    _draw_polyline(road, pts, 255, world.road_width_m * ppm, closed=True)
    asphalt_f = _value_noise(rng, shape, 1.0 * ppm, 6.0, dst=tmp)
    asphalt_f += 112.0  # (112 + noise) + grain, as summed before
    _add_tiled_grain(rng, asphalt_f, 9.0)
    # blended where the road's coverage is not zero (elsewhere img * 1 + asphalt * 0 = img)
    on_road = np.nonzero(road)
    alpha = road[on_road].astype(np.float32) / 255.0
    asphalt = np.clip(asphalt_f[on_road], 0, 255).astype(np.uint8)
    img[on_road] = (img[on_road] * (1.0 - alpha) + asphalt * alpha).astype(np.uint8)
    if world.lane_lines:
        _draw_lane_edges(img, gm, line, world.road_width_m, ppm, closed=True)
        # dashed centre line: 3 m dashes every 6 m
        s_vals = np.linspace(0.0, track.length_m, line.shape[0])
        dash = (s_vals % 6.0) < 3.0
        starts = np.flatnonzero(np.diff(dash.astype(int)) == 1) + 1
        for st in starts:
            seg = line[st:st + 16, :2]
            _draw_polyline(img, gm.world_to_px(seg), 200, 0.10 * ppm)
    out: np.ndarray = img
    return out


@lru_cache(maxsize=8)
def _build_ground_cached(world: WorldConfig) -> GroundMap:
    base = _base_ground_cached(dataclasses.replace(world, distractor_count=0))
    img = base.image.copy()
    ppm = world.ground_px_per_m
    gm = base
    line = Track.from_config(world).sample(0.2)
    rng = np.random.default_rng(np.random.SeedSequence([world.texture_seed, 2017, 1]))
    # distractors
    hx, hy = 0.5 * world.arena_x_m, 0.5 * world.arena_y_m
    draw_distractors(img, gm, line, rng, world.distractor_count, (-hx, hx, -hy, hy))
    img.setflags(write=False)
    return GroundMap(img, ppm, gm.x_min_m, gm.y_max_m, int(np.mean(img[::16, ::16])))


def draw_distractors(
    img: np.ndarray,
    gm: GroundMap,
    line: FloatArray,
    rng: np.random.Generator,
    count: int,
    bounds_w_m: tuple[float, float, float, float],
) -> None:
    """Paint ``count`` markings a circle detector may fire on into the ground image (in place).

    Painted rings and discs of various sizes, arcs, straight lines, arrows and dark tyre-mark
    arcs; 60 % near the road (within 8 m of a centreline sample), the rest uniform in
    ``bounds_w_m = (x_min, x_max, y_min, y_max)``, metres.

    Args:
        img: (rows, cols) uint8 ground albedo, drawn into.
        gm: The map of ``img`` to the world plane.
        line: (N, 3) centreline samples ``(x, y, heading)``.
        rng: Random generator of the layout.
        count: Number of markings.
        bounds_w_m: Where the markings off the road may lie, metres.
    """
    ppm = gm.px_per_m
    for _ in range(count):
        kind = rng.integers(0, 6)
        if rng.random() < 0.6:  # near the road, where the camera looks
            k = int(rng.integers(0, line.shape[0]))
            off = rng.uniform(-8.0, 8.0)
            cx = line[k, 0] - math.sin(line[k, 2]) * off
            cy = line[k, 1] + math.cos(line[k, 2]) * off
        else:
            cx = rng.uniform(bounds_w_m[0], bounds_w_m[1])
            cy = rng.uniform(bounds_w_m[2], bounds_w_m[3])
        c_px = gm.world_to_px(np.array([[cx, cy]]))[0]
        val = int(rng.uniform(190, 225))
        lw = rng.uniform(0.08, 0.18) * ppm
        if kind == 0:  # painted ring (deck-sized or not)
            rad = rng.uniform(0.3, 2.0) * ppm
            cv2.circle(img, (round(c_px[0] * 16), round(c_px[1] * 16)), round(rad * 16), val,
                       max(1, round(lw)), cv2.LINE_AA, 4)
        elif kind == 1:  # small discs/dots
            rad = rng.uniform(0.05, 0.25) * ppm
            cv2.circle(img, (round(c_px[0] * 16), round(c_px[1] * 16)), round(rad * 16), val,
                       -1, cv2.LINE_AA, 4)
        elif kind == 2:  # arc
            rad = rng.uniform(1.0, 6.0) * ppm
            a0 = rng.uniform(0, 360)
            cv2.ellipse(img, (round(c_px[0] * 16), round(c_px[1] * 16)),
                        (round(rad * 16), round(rad * 16)), 0.0, a0, a0 + rng.uniform(60, 200),
                        val, max(1, round(lw)), cv2.LINE_AA, 4)
        elif kind == 3:  # straight painted line
            ang = rng.uniform(0, math.pi)
            ln = rng.uniform(3.0, 15.0) * ppm
            d = np.array([math.cos(ang), math.sin(ang)]) * ln / 2
            _draw_polyline(img, np.array([c_px - d, c_px + d]), val, lw)
        elif kind == 4:  # arrow
            ang = rng.uniform(0, 2 * math.pi)
            u = np.array([math.cos(ang), math.sin(ang)])
            v = np.array([-u[1], u[0]])
            sc = rng.uniform(0.8, 2.0) * ppm
            poly = np.array([c_px + sc * (1.2 * u), c_px + sc * (0.3 * u + 0.5 * v),
                             c_px + sc * (0.3 * u + 0.15 * v), c_px + sc * (-1.2 * u + 0.15 * v),
                             c_px + sc * (-1.2 * u - 0.15 * v), c_px + sc * (0.3 * u - 0.15 * v),
                             c_px + sc * (0.3 * u - 0.5 * v)])
            cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], val, cv2.LINE_AA, 4)
        else:  # dark tyre-mark arc
            rad = rng.uniform(1.5, 8.0) * ppm
            a0 = rng.uniform(0, 360)
            cv2.ellipse(img, (round(c_px[0] * 16), round(c_px[1] * 16)),
                        (round(rad * 16), round(rad * 16 * rng.uniform(0.6, 1.0))),
                        rng.uniform(0, 180), a0, a0 + rng.uniform(90, 300),
                        int(rng.uniform(55, 80)), max(1, round(0.2 * ppm)), cv2.LINE_AA, 4)
