"""An endless highway: straights joined by gentle curves, and its ground image (tiles the plane).

The road repeats one pattern eastwards: straight ``a`` (heading 0), a left curve of radius ``R``
turning ``theta``, straight ``b`` (heading ``theta``), a right curve back to heading 0, straight
``a``, a right curve, straight ``b`` (heading ``-theta``) and a left curve back to heading 0 and
to the pattern's starting line ``y = 0``. One period is ``2a + 2b cos(theta) + 4R sin(theta)``
metres east (about 410 m with the defaults ``R = 300 m``, ``theta = 12 deg``, ``a = b = 50 m``;
half of it in curves), so the road is as long as a trial needs (the vehicle never reaches an
end) and the ground image holds one period only: the renderer wraps it (``GroundMap.wrap``).

``a`` is stretched by under one ground pixel so that the period is a whole number of pixels,
and the image's borders are cross-faded with the texture beyond them so the tiling shows no
seam. World frame ENU; the pattern starts at the origin heading east.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from deckland.sim.cache import cached_image
from deckland.sim.config import WorldConfig
from deckland.sim.world import (
    GroundMap,
    SegmentKind,
    Track,
    TrackSegment,
    _draw_lane_edges,
    _draw_polyline,
    _tiled_grain,
    _value_noise,
    draw_distractors,
)

#: Dash length and period of the centre line (fitted to a whole number per road period), m.
_DASH_M, _DASH_PERIOD_M = 3.0, 9.0


def _pattern_period_x_m(a_m: float, b_m: float, radius_m: float, angle_rad: float) -> float:
    return 2.0 * a_m + 2.0 * b_m * math.cos(angle_rad) + 4.0 * radius_m * math.sin(angle_rad)


def highway_segments(
    straight_m: float, radius_m: float, angle_rad: float, px_per_m: float
) -> tuple[tuple[TrackSegment, ...], float]:
    """One period of the highway: eight segments and the period's eastward length.

    Args:
        straight_m: Length of each straight, metres (the two east-bound ones are stretched by
            under half a pixel each so the period is a whole number of ground pixels).
        radius_m: Curve radius, metres.
        angle_rad: Heading change of each curve, radians.
        px_per_m: Ground texture resolution, pixels per metre.

    Returns:
        ``(segments, period_x_m)``.
    """
    p0 = _pattern_period_x_m(straight_m, straight_m, radius_m, angle_rad)
    period = math.ceil(p0 * px_per_m - 1e-9) / px_per_m
    a = straight_m + 0.5 * (period - p0)
    b = straight_m
    segs: list[TrackSegment] = []
    x, y, h, s0 = 0.0, 0.0, 0.0, 0.0
    arc = radius_m * angle_rad
    for kind, length, turn in (
        ("s", a, 0), ("a", arc, +1), ("s", b, 0), ("a", arc, -1),
        ("s", a, 0), ("a", arc, -1), ("s", b, 0), ("a", arc, +1),
    ):
        if kind == "s":
            seg = TrackSegment(SegmentKind.STRAIGHT, s0, length, (x, y), h)
        else:
            # circle centre to the turn's side; start polar angle points from it to (x, y)
            cx = x - turn * radius_m * math.sin(h)
            cy = y + turn * radius_m * math.cos(h)
            seg = TrackSegment(SegmentKind.ARC, s0, length, (cx, cy), h - turn * math.pi / 2.0,
                               radius_m, turn)
        x, y, h = seg.point_at(length)
        s0 += length
        segs.append(seg)
    return tuple(segs), period


@lru_cache(maxsize=8)
def highway_track(world: WorldConfig) -> Track:
    """The endless highway of ``world`` (``world.track_kind`` is ``highway``)."""
    segs, period = highway_segments(
        world.highway_straight_m, world.highway_curve_radius_m, world.highway_curve_angle_rad,
        world.ground_px_per_m,
    )
    return Track.from_segments(segs, (period, 0.0))


def _extent_y_m(world: WorldConfig) -> tuple[float, float]:
    """South and north edges of the ground image, metres (the road's span plus margins)."""
    r, th, b = world.highway_curve_radius_m, world.highway_curve_angle_rad, world.highway_straight_m
    span = 2.0 * r * (1.0 - math.cos(th)) + b * math.sin(th)
    m = world.ground_margin_m + 0.5 * world.road_width_m
    return -m, span + m


def _fold(ext: np.ndarray, pad: int, axis: int) -> np.ndarray:
    """Crop ``pad`` pixels off both ends of ``axis``; fade the far overhang into the near end.

    The texture that lay beyond the far end is cross-faded into the near end, so the result
    tiles along ``axis`` without a seam (uint8).
    """
    n = ext.shape[axis] - 2 * pad
    a = ext if axis == 0 else ext.T
    core = a[pad:pad + n].copy()
    beyond = a[pad + n:pad + n + pad].astype(np.float32)
    w = ((np.arange(pad, dtype=np.float32) + 0.5) / pad)[:, np.newaxis]  # 0 at the edge
    core[:pad] = np.clip(np.round(w * core[:pad] + (1.0 - w) * beyond), 0, 255).astype(np.uint8)
    out: np.ndarray = core if axis == 0 else np.ascontiguousarray(core.T)
    return out


def _highway_image(world: WorldConfig) -> np.ndarray:
    """The ground of one period with distractors, uint8 (tiles the plane)."""
    track = highway_track(world)
    period = track.period_w_m[0]
    ppm = world.ground_px_per_m
    y0, y1 = _extent_y_m(world)
    pad_m = 8.0
    x_min, y_max = -pad_m, y1 + pad_m
    cols = round((period + 2.0 * pad_m) * ppm)
    rows = round((y1 - y0 + 2.0 * pad_m) * ppm)
    gm = GroundMap(np.zeros((1, 1), np.uint8), ppm, x_min, y_max, 0)
    rng = np.random.default_rng(np.random.SeedSequence([world.texture_seed, 2017, 11]))
    field_ = np.full((rows, cols), 142.0, np.float32)
    for cell_m, amp in ((12.0, 10.0), (3.0, 8.0), (0.6, 8.0), (0.12, 10.0)):
        field_ += _value_noise(rng, (rows, cols), cell_m * ppm, amp)
    field_ += _tiled_grain(rng, (rows, cols), 16.0)
    img = np.clip(field_, 0, 255).astype(np.uint8)
    del field_
    # three periods of the centreline cover the padded image
    one = track.sample(0.2)
    line = np.vstack([one[:-1] + np.array([k * period, 0.0, 0.0]) for k in (-1, 0, 1)])
    pts = gm.world_to_px(line[:, :2])
    road = np.zeros_like(img)
    _draw_polyline(road, pts, 255, world.road_width_m * ppm)
    asphalt = np.clip(
        112.0 + _value_noise(rng, (rows, cols), 1.0 * ppm, 6.0)
        + _tiled_grain(rng, (rows, cols), 9.0), 0, 255
    ).astype(np.uint8)
    alpha = road.astype(np.float32) / 255.0
    img = (img * (1.0 - alpha) + asphalt * alpha).astype(np.uint8)
    del asphalt, alpha, road
    if world.lane_lines:
        _draw_lane_edges(img, gm, line, world.road_width_m, ppm)
        dash_period = track.length_m / max(1, round(track.length_m / _DASH_PERIOD_M))
        n1 = one.shape[0] - 1
        s_vals = np.tile(np.linspace(0.0, track.length_m, n1, endpoint=False), 3)
        dash = (s_vals % dash_period) < _DASH_M * dash_period / _DASH_PERIOD_M
        starts = np.flatnonzero(np.diff(dash.astype(int)) == 1) + 1
        for st in starts:
            _draw_polyline(img, gm.world_to_px(line[st:st + 16, :2]), 200, 0.10 * ppm)
    pad = round(pad_m * ppm)
    return _fold(_fold(img, pad, 1), pad, 0)


@lru_cache(maxsize=1)
def _base_highway_ground(world: WorldConfig) -> np.ndarray:
    """The ground without distractors (cached in memory and on disk: ~5 s to build)."""
    import deckland.sim.world as world_module

    return cached_image("highway_ground", world, (__file__, world_module.__file__),
                        lambda: _highway_image(world))


@lru_cache(maxsize=2)
def build_highway_ground(world: WorldConfig) -> GroundMap:
    """The highway's ground albedo: one period, wrapping (cached).

    Contents as :func:`deckland.sim.world.build_ground` (grass and dirt noise, asphalt with
    white edge lines and a dashed centre line, ``distractor_count`` markings per period, 60 %
    of them within 8 m of the road). The base is built once per road (without distractors);
    the markings are painted on a copy, each also one period east and west so that those
    crossing the image's east or west edge continue across the wrap.
    """
    import dataclasses

    ppm = world.ground_px_per_m
    y0, y1 = _extent_y_m(world)
    img = _base_highway_ground(dataclasses.replace(world, distractor_count=0)).copy()
    track = highway_track(world)
    period = track.period_w_m[0]
    line = track.sample(0.2)
    for shift in (-period, 0.0, period):
        rng = np.random.default_rng(np.random.SeedSequence([world.texture_seed, 2017, 12]))
        gm = GroundMap(img, ppm, shift, y1, 0)
        draw_distractors(img, gm, line, rng, world.distractor_count, (0.0, period, y0, y1))
    img.setflags(write=False)
    return GroundMap(img, ppm, 0.0, y1, int(np.mean(img[::16, ::16])), wrap=True)

