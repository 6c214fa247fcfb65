"""A negatives set for the deck detector: scenes full of ellipses that are not the deck.

Every scene is generated deterministically from one seed (:func:`make_negatives`; the same seed
gives byte-identical images). Kinds (:class:`NegativeKind`):

* ``outline``: thin single-line ellipse outlines (1-3 px) on paper, asphalt or grey, some
  partly occluded by rectangles;
* ``ring_width``: black rings of every width from 2 % to 50 % of their radius, white inside,
  on white or grey, no cross;
* ``dots``: black dots, single and in calibration-board grids (symmetric and asymmetric);
* ``ring_grid``: calibration boards of small rings, some with a dot inside;
* ``wheel``: tyres (dark ring) around a light rim and a dark hub, with or without spokes,
  seen from above or at an angle;
* ``manhole``: dark metal covers with a rim, grid or concentric grooves, on asphalt;
* ``road_marking``: painted arrows, painted white rings and disks, lane lines;
* ``no_cross``: the deck's pattern (square, ring, disk) with the cross missing, in
  perspective, large enough for the cross to be seen;
* ``no_square``: ring, disk and cross painted on asphalt or grass (no white square around);
* ``real_masked``: the real dev frames of the MBZIRC deck dataset with the deck covered by a
  road-like texture (the labelled outer ellipse grown 2.6 times, which holds the whole square),
  plus the frames labelled without a deck.

Sizes and formats: most synthetic scenes are 640x360, some 1024x769 and 300x300; most are 8-bit
grayscale, some 3-channel colour and some 16-bit grayscale (PNG), so that the detector's input
handling is exercised with them. ``manifest.json`` in the output folder lists every file with
its kind, size and format.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from deckland.eval.detector_eval import (
    GROUND_TRUTH_FILE,
    LabelKind,
    find_sequences,
    read_ground_truth,
)

FloatImage = NDArray[np.float32]

MANIFEST_FILE = "manifest.json"

#: Frame sizes (width, height) of the synthetic scenes, cycled with these weights.
SIZES_PX: tuple[tuple[int, int], ...] = ((640, 360), (1024, 769), (300, 300))
_SIZE_WEIGHTS = (0.7, 0.15, 0.15)
_FORMAT_WEIGHTS = (0.7, 0.15, 0.15)  # gray8, bgr8, gray16


class NegativeKind(enum.Enum):
    """What a negative scene shows (module docstring)."""

    OUTLINE = "outline"
    RING_WIDTH = "ring_width"
    DOTS = "dots"
    RING_GRID = "ring_grid"
    WHEEL = "wheel"
    MANHOLE = "manhole"
    ROAD_MARKING = "road_marking"
    NO_CROSS = "no_cross"
    NO_SQUARE = "no_square"
    REAL_MASKED = "real_masked"


class ImageFormat(enum.Enum):
    """How a scene is stored."""

    GRAY8 = "gray8"
    BGR8 = "bgr8"
    GRAY16 = "gray16"


@dataclass(frozen=True)
class NegativeFrame:
    """One scene of the set.

    Attributes:
        kind: What it shows.
        name: File name (PNG) inside the kind's folder.
        image: (H, W) uint8/uint16 or (H, W, 3) uint8 image.
    """

    kind: NegativeKind
    name: str
    image: NDArray[np.generic]


@dataclass(frozen=True)
class ManifestEntry:
    """One row of ``manifest.json``."""

    file: str
    kind: str
    width_px: int
    height_px: int
    format: str


#: Scenes per synthetic kind at the default ``count``.
DEFAULT_PER_KIND = 40


# --------------------------------------------------------------------------------------------
# textures and drawing


def _background(rng: np.random.Generator, shape: tuple[int, int], kind: str) -> FloatImage:
    """A textured background: ``asphalt``, ``grass``, ``paper`` or ``grey``."""
    level, texture, grain = {
        "asphalt": (rng.uniform(80, 125), 14.0, 9.0),
        "grass": (rng.uniform(60, 110), 22.0, 10.0),
        "paper": (rng.uniform(205, 240), 3.0, 3.0),
        "grey": (rng.uniform(120, 170), 5.0, 4.0),
    }[kind]
    img = np.full(shape, level, np.float32)
    img += cv2.GaussianBlur(
        rng.normal(0.0, texture, shape).astype(np.float32), (0, 0), rng.uniform(1.5, 4.0)
    )
    img += rng.normal(0.0, grain, shape).astype(np.float32)
    # A gentle illumination gradient.
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    g = rng.uniform(-0.15, 0.15, 2) / max(shape)
    img *= 1.0 + g[0] * (xx - shape[1] / 2) + g[1] * (yy - shape[0] / 2)
    return img


def _rect(cx: float, cy: float, w: float, h: float, ang: float) -> cv2.typing.RotatedRect:
    return ((float(cx), float(cy)), (float(max(w, 0.5)), float(max(h, 0.5))), float(ang))


_SS = 4  # supersampling of drawn shapes


class _Canvas:
    """Shapes drawn anti-aliased (supersampled) over a float image, composited on ``flush``."""

    def __init__(self, base: FloatImage) -> None:
        self.base = base
        h, w = base.shape
        self.value = np.zeros((h * _SS, w * _SS), np.float32)
        self.alpha = np.zeros((h * _SS, w * _SS), np.float32)

    def ellipse(
        self, cx: float, cy: float, w: float, h: float, ang: float, level: float, thick: int = -1
    ) -> None:
        """Ellipse (full axes w, h, px), filled (``thick`` -1) or outlined ``thick`` px wide."""
        r = _rect(_SS * cx + 0.5 * (_SS - 1), _SS * cy + 0.5 * (_SS - 1), _SS * w, _SS * h, ang)
        t = -1 if thick < 0 else max(1, round(_SS * thick))
        cv2.ellipse(self.value, r, float(level), t)
        cv2.ellipse(self.alpha, r, 1.0, t)

    def poly(self, pts: NDArray[np.float64], level: float) -> None:
        """Filled polygon (N, 2), pixels."""
        p = np.round(_SS * pts + 0.5 * (_SS - 1)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(self.value, [p], float(level))
        cv2.fillPoly(self.alpha, [p], 1.0)

    def line(
        self, p0: tuple[float, float], p1: tuple[float, float], level: float, w: float
    ) -> None:
        """Straight stroke ``w`` px wide."""
        a = (round(_SS * p0[0]), round(_SS * p0[1]))
        b = (round(_SS * p1[0]), round(_SS * p1[1]))
        t = max(1, round(_SS * w))
        cv2.line(self.value, a, b, float(level), t)
        cv2.line(self.alpha, a, b, 1.0, t)

    def flush(self) -> FloatImage:
        """Composite everything drawn so far onto the base image and clear the layer."""
        h, w = self.base.shape
        v = cv2.resize(self.value, (w, h), interpolation=cv2.INTER_AREA)
        a = cv2.resize(self.alpha, (w, h), interpolation=cv2.INTER_AREA)
        base: FloatImage = self.base * (1.0 - a) + v * a
        self.base = base
        self.value[:] = 0.0
        self.alpha[:] = 0.0
        return base


def _finish(rng: np.random.Generator, img: FloatImage) -> NDArray[np.uint8]:
    """Optical blur, sensor noise, quantisation."""
    img = np.asarray(cv2.GaussianBlur(img, (0, 0), rng.uniform(0.4, 1.2)), dtype=np.float32)
    img = img + rng.normal(0.0, rng.uniform(1.5, 5.0), img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _random_homography(
    rng: np.random.Generator, w: int, h: int, strength: float
) -> NDArray[np.float64]:
    """A homography of the frame onto itself moving its corners up to ``strength`` of its size."""
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    jitter = rng.uniform(-strength, strength, (4, 2)) * np.array([w, h])
    dst = (src + jitter).astype(np.float32)
    return np.asarray(cv2.getPerspectiveTransform(src, dst), dtype=np.float64)


def _warp(img: FloatImage, hmat: NDArray[np.float64], fill: FloatImage) -> FloatImage:
    h, w = img.shape
    out = cv2.warpPerspective(img, hmat, (w, h), flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.ones_like(img), hmat, (w, h), flags=cv2.INTER_LINEAR)
    return np.asarray(out * mask + fill * (1.0 - mask), dtype=np.float32)


# --------------------------------------------------------------------------------------------
# scene generators: (rng, (height, width)) -> uint8 grayscale


def _scene_outline(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    img = _background(rng, shape, str(rng.choice(["paper", "asphalt", "grey"])))
    dark = float(np.mean(img)) < 150
    cv = _Canvas(img)
    for _ in range(int(rng.integers(1, 5))):
        major = rng.uniform(30, 0.9 * min(h, w))
        minor = major * rng.uniform(0.3, 1.0)
        level = rng.uniform(210, 250) if dark and rng.random() < 0.5 else rng.uniform(10, 60)
        cv.ellipse(
            rng.uniform(0.2, 0.8) * w,
            rng.uniform(0.2, 0.8) * h,
            minor,
            major,
            rng.uniform(0, 180),
            level,
            int(rng.integers(1, 4)),
        )
    img = cv.flush()
    for _ in range(int(rng.integers(0, 3))):  # occluders
        x0, y0 = rng.uniform(0, w), rng.uniform(0, h)
        bw, bh = rng.uniform(20, 0.4 * w), rng.uniform(20, 0.4 * h)
        pts = np.array([[x0, y0], [x0 + bw, y0], [x0 + bw, y0 + bh], [x0, y0 + bh]])
        cv.poly(pts, rng.uniform(20, 230))
        img = cv.flush()
    return _finish(rng, img)


def _scene_ring_width(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    img = _background(rng, shape, str(rng.choice(["paper", "paper", "grey", "asphalt"])))
    cv = _Canvas(img)
    n = int(rng.integers(1, 4))
    for i in range(n):
        r = rng.uniform(8, 0.42 * min(h, w) / max(1, n // 2 + 1))
        frac = float(np.exp(rng.uniform(math.log(0.02), math.log(0.5))))
        ratio = rng.uniform(0.35, 1.0)
        cx = (i + 0.5) / n * w + rng.uniform(-0.05, 0.05) * w
        cy = rng.uniform(0.3, 0.7) * h
        ang = rng.uniform(0, 180)
        white = rng.uniform(200, 250)
        cv.ellipse(cx, cy, 2 * r * ratio, 2 * r, ang, rng.uniform(10, 60))
        ri = r * (1.0 - frac)
        cv.ellipse(cx, cy, 2 * ri * ratio, 2 * ri, ang, white)
    return _finish(rng, cv.flush())


def _board(
    rng: np.random.Generator,
    shape: tuple[int, int],
    draw: Callable[[_Canvas, float, float, float], None],
) -> NDArray[np.uint8]:
    """A white calibration board with a grid of marks, in perspective, on a background."""
    h, w = shape
    bg = _background(rng, shape, str(rng.choice(["asphalt", "grey", "grass"])))
    board = _background(rng, shape, "paper")
    cv = _Canvas(board)
    rows, cols = int(rng.integers(3, 9)), int(rng.integers(4, 12))
    pitch = min(0.8 * w / cols, 0.8 * h / rows)
    x0 = 0.5 * (w - pitch * (cols - 1))
    y0 = 0.5 * (h - pitch * (rows - 1))
    asym = rng.random() < 0.5
    r = pitch * rng.uniform(0.15, 0.4)
    for i in range(rows):
        for j in range(cols):
            x = x0 + pitch * j + (0.5 * pitch if asym and i % 2 else 0.0)
            if x > w - pitch * 0.3:
                continue
            draw(cv, x, y0 + pitch * i, r)
    board = cv.flush()
    # The board's own extent: a margin around the marks.
    m = 0.6 * pitch
    mask = np.zeros(shape, np.float32)
    cv2.rectangle(
        mask,
        (int(x0 - m), int(y0 - m)),
        (int(x0 + pitch * (cols - 0.5) + m), int(y0 + pitch * (rows - 1) + m)),
        1.0,
        -1,
    )
    scene = board * mask + bg * (1.0 - mask)
    scene = _warp(scene, _random_homography(rng, w, h, 0.12), bg)
    return _finish(rng, scene)


def _scene_dots(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    level = rng.uniform(10, 50)
    if rng.random() < 0.3:  # single dots of many sizes on paper
        h, w = shape
        cv = _Canvas(_background(rng, shape, "paper"))
        for _ in range(int(rng.integers(1, 6))):
            d = rng.uniform(8, 0.5 * min(h, w))
            cv.ellipse(
                rng.uniform(0.2, 0.8) * w,
                rng.uniform(0.2, 0.8) * h,
                d * rng.uniform(0.5, 1),
                d,
                rng.uniform(0, 180),
                level,
            )
        return _finish(rng, cv.flush())

    def dot(cv: _Canvas, x: float, y: float, r: float) -> None:
        cv.ellipse(x, y, 2 * r, 2 * r, 0.0, level)

    return _board(rng, shape, dot)


def _scene_ring_grid(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    level = rng.uniform(10, 50)
    frac = rng.uniform(0.12, 0.4)
    inner_dot = rng.random() < 0.4

    def ring(cv: _Canvas, x: float, y: float, r: float) -> None:
        cv.ellipse(x, y, 2 * r, 2 * r, 0.0, level)
        cv.ellipse(x, y, 2 * r * (1 - frac), 2 * r * (1 - frac), 0.0, 230.0)
        if inner_dot:
            cv.ellipse(x, y, 0.5 * r, 0.5 * r, 0.0, level)

    return _board(rng, shape, ring)


def _scene_wheel(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    cv = _Canvas(_background(rng, shape, "asphalt"))
    n = int(rng.integers(1, 3))
    for i in range(n):
        r = rng.uniform(15, 0.4 * min(h, w) / n)
        ratio = rng.uniform(0.3, 1.0)
        cx, cy = (i + 0.5) / n * w, rng.uniform(0.35, 0.65) * h
        ang = rng.uniform(0, 180)
        tyre = rng.uniform(15, 45)
        rim = rng.uniform(120, 220)
        cv.ellipse(cx, cy, 2 * r * ratio, 2 * r, ang, tyre)
        rr = r * rng.uniform(0.55, 0.75)
        cv.ellipse(cx, cy, 2 * rr * ratio, 2 * rr, ang, rim)
        spokes = int(rng.choice([0, 4, 5, 6]))
        t = math.radians(ang)
        for k in range(spokes):
            phi = 2 * math.pi * k / spokes + rng.uniform(0, 1)
            ux, uy = math.cos(phi) * rr * ratio, math.sin(phi) * rr
            ex = cx + ux * math.cos(t) - uy * math.sin(t)
            ey = cy + ux * math.sin(t) + uy * math.cos(t)
            cv.line((cx, cy), (ex, ey), rim * 0.4, max(1.0, 0.12 * rr))
        hub = r * rng.uniform(0.15, 0.3)
        cv.ellipse(cx, cy, 2 * hub * ratio, 2 * hub, ang, rng.uniform(20, 80))
    return _finish(rng, cv.flush())


def _scene_manhole(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    cv = _Canvas(_background(rng, shape, "asphalt"))
    r = rng.uniform(20, 0.45 * min(h, w))
    ratio = rng.uniform(0.35, 1.0)
    cx, cy = rng.uniform(0.3, 0.7) * w, rng.uniform(0.3, 0.7) * h
    ang = rng.uniform(0, 180)
    rim, metal = rng.uniform(100, 170), rng.uniform(40, 90)
    cv.ellipse(cx, cy, 2 * r * ratio, 2 * r, ang, rim)
    cv.ellipse(cx, cy, 2 * 0.9 * r * ratio, 2 * 0.9 * r, ang, metal)
    style = int(rng.integers(0, 3))
    t = math.radians(ang)
    if style == 0:  # concentric grooves
        for f in np.arange(0.75, 0.1, -0.15):
            cv.ellipse(
                cx, cy, 2 * f * r * ratio, 2 * f * r, ang, metal + 40, max(1, round(0.03 * r))
            )
    elif style == 1:  # a grid of bars
        for f in np.linspace(-0.7, 0.7, 7):
            for vert in (False, True):
                a = (f, -0.7) if vert else (-0.7, f)
                b = (f, 0.7) if vert else (0.7, f)
                pa = (
                    cx + r * (a[0] * ratio * math.cos(t) - a[1] * math.sin(t)),
                    cy + r * (a[0] * ratio * math.sin(t) + a[1] * math.cos(t)),
                )
                pb = (
                    cx + r * (b[0] * ratio * math.cos(t) - b[1] * math.sin(t)),
                    cy + r * (b[0] * ratio * math.sin(t) + b[1] * math.cos(t)),
                )
                cv.line(pa, pb, metal + 50, max(1.0, 0.04 * r))
    else:  # a light cover with a dark ring around (a painted utility lid)
        cv.ellipse(cx, cy, 2 * 0.8 * r * ratio, 2 * 0.8 * r, ang, rng.uniform(150, 220))
    return _finish(rng, cv.flush())


def _arrow(cx: float, cy: float, s: float, phi: float) -> NDArray[np.float64]:
    shape = np.array(
        [
            [-1.0, -0.12],
            [0.3, -0.12],
            [0.3, -0.35],
            [1.0, 0.0],
            [0.3, 0.35],
            [0.3, 0.12],
            [-1.0, 0.12],
        ]
    )
    c, sn = math.cos(phi), math.sin(phi)
    rot = np.array([[c, -sn], [sn, c]])
    out: NDArray[np.float64] = (shape * s) @ rot.T + np.array([cx, cy])
    return out


def _scene_road_marking(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    cv = _Canvas(_background(rng, shape, "asphalt"))
    paint = rng.uniform(190, 245)
    for _ in range(int(rng.integers(0, 3))):  # lane lines
        y = rng.uniform(0, h)
        cv.line((0.0, y), (float(w), y + rng.uniform(-0.3, 0.3) * h), paint, rng.uniform(4, 14))
    for _ in range(int(rng.integers(1, 4))):
        cx, cy = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        s = rng.uniform(15, 0.35 * min(h, w))
        ratio = rng.uniform(0.35, 1.0)
        ang = rng.uniform(0, 180)
        what = int(rng.integers(0, 4))
        if what == 0:
            cv.poly(_arrow(cx, cy, s, rng.uniform(0, 2 * math.pi)), paint)
        elif what == 1:  # painted white ring (asphalt inside)
            cv.ellipse(
                cx, cy, 2 * s * ratio, 2 * s, ang, paint, max(2, round(s * rng.uniform(0.1, 0.3)))
            )
        elif what == 2:  # white disk with a dark painted outline (a roundabout centre)
            cv.ellipse(cx, cy, 2 * s * ratio, 2 * s, ang, rng.uniform(20, 50))
            cv.ellipse(cx, cy, 2 * 0.85 * s * ratio, 2 * 0.85 * s, ang, paint)
        else:  # a filled white disk
            cv.ellipse(cx, cy, 2 * s * ratio, 2 * s, ang, paint)
    return _finish(rng, cv.flush())


def _pattern_texture(
    n: int, cross: bool, square: bool, ring_frac: float, border: bool
) -> FloatImage:
    """The deck pattern seen from above on an ``n``-px texture (1.5 m deck, 1 m circle).

    Reflectance 0 (black) / 1 (white); with ``square`` false, the area outside the circle is
    NaN (to be filled with the ground).
    """
    ss = 4
    m = n * ss
    c = (np.arange(m) + 0.5) / m * 1.5 - 0.75
    x, y = np.meshgrid(c, c)
    r = np.hypot(x, y)
    out = np.ones((m, m), np.float32)
    if border:
        out[np.maximum(np.abs(x), np.abs(y)) > 0.65] = 0.0
    out[(r <= 0.5) & (r >= 0.5 * (1 - ring_frac))] = 0.0
    if cross:
        u, v = (x + y) / math.sqrt(2), (y - x) / math.sqrt(2)
        half_w = 0.05 * ring_frac / 0.2
        arms = ((np.abs(u) <= 0.37) & (np.abs(v) <= half_w)) | (
            (np.abs(v) <= 0.37) & (np.abs(u) <= half_w)
        )
        out[arms] = 0.0
    lo = cv2.resize(out, (n, n), interpolation=cv2.INTER_AREA)
    if not square:
        rr = cv2.resize((r > 0.5).astype(np.float32), (n, n), interpolation=cv2.INTER_AREA)
        lo = np.where(rr > 0.5, np.nan, lo).astype(np.float32)
    return np.asarray(lo, dtype=np.float32)


def _place_texture(
    rng: np.random.Generator,
    shape: tuple[int, int],
    tex: FloatImage,
    diameter_px: float,
    bg: FloatImage,
) -> FloatImage:
    """Warp a deck-like texture into the frame: circle of ``diameter_px``, tilt up to ~55 deg."""
    h, w = shape
    n = tex.shape[0]
    white, black = rng.uniform(170, 245), rng.uniform(15, 70)
    # Texture -> image: a mild projective part about the texture's centre, foreshortening of
    # one axis, rotation and scale, then the shift to the frame position.
    s = diameter_px / (n / 1.5)
    phi, tilt = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(0, 55))
    cx = 0.5 * w + rng.uniform(-0.15, 0.15) * w
    cy = 0.5 * h + rng.uniform(-0.15, 0.15) * h
    c, sn = math.cos(phi), math.sin(phi)
    centre = np.array([[1.0, 0.0, -n / 2], [0.0, 1.0, -n / 2], [0.0, 0.0, 1.0]])
    proj = np.eye(3)
    proj[2, :2] = rng.uniform(-0.6, 0.6, 2) * math.sin(tilt) / n
    aff = np.eye(3)
    aff[:2, :2] = np.array([[c, -sn], [sn, c]]) @ np.diag([s, s * math.cos(tilt)])
    aff[:2, 2] = (cx, cy)
    hmat = aff @ proj @ centre
    valid = np.isfinite(tex).astype(np.float32)
    levels = np.where(np.isfinite(tex), black + (white - black) * np.nan_to_num(tex), 0.0)
    warped = cv2.warpPerspective(levels.astype(np.float32), hmat, (w, h), flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(valid, hmat, (w, h), flags=cv2.INTER_LINEAR)
    return np.asarray(warped + bg * (1.0 - mask), dtype=np.float32)


def _scene_no_cross(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    bg = _background(rng, shape, str(rng.choice(["asphalt", "grass", "grey"])))
    tex = _pattern_texture(
        300, False, True, float(rng.choice([0.2, 0.1])), bool(rng.random() < 0.6)
    )
    # Large enough for the cross to be seen: circle 50 px up to most of the frame.
    diameter = rng.uniform(50, 0.6 * min(h, w))
    return _finish(rng, _place_texture(rng, shape, tex, diameter, bg))


def _scene_no_square(rng: np.random.Generator, shape: tuple[int, int]) -> NDArray[np.uint8]:
    h, w = shape
    bg = _background(rng, shape, str(rng.choice(["asphalt", "grass"])))
    tex = _pattern_texture(300, True, False, float(rng.choice([0.2, 0.1])), False)
    diameter = rng.uniform(50, 0.6 * min(h, w))
    return _finish(rng, _place_texture(rng, shape, tex, diameter, bg))


_SCENES: dict[NegativeKind, Callable[[np.random.Generator, tuple[int, int]], NDArray[np.uint8]]] = {
    NegativeKind.OUTLINE: _scene_outline,
    NegativeKind.RING_WIDTH: _scene_ring_width,
    NegativeKind.DOTS: _scene_dots,
    NegativeKind.RING_GRID: _scene_ring_grid,
    NegativeKind.WHEEL: _scene_wheel,
    NegativeKind.MANHOLE: _scene_manhole,
    NegativeKind.ROAD_MARKING: _scene_road_marking,
    NegativeKind.NO_CROSS: _scene_no_cross,
    NegativeKind.NO_SQUARE: _scene_no_square,
}

#: The synthetic kinds (every kind but ``real_masked``).
SYNTHETIC_KINDS: tuple[NegativeKind, ...] = tuple(_SCENES)


def _encode(
    rng: np.random.Generator, gray: NDArray[np.uint8], fmt: ImageFormat
) -> NDArray[np.generic]:
    if fmt is ImageFormat.GRAY8:
        return gray
    if fmt is ImageFormat.GRAY16:
        g16 = gray.astype(np.uint16) * np.uint16(257)
        return np.asarray(g16 + rng.integers(0, 200, gray.shape, dtype=np.uint16), dtype=np.uint16)
    tint = rng.uniform(0.85, 1.15, 3)
    bgr = np.clip(gray[:, :, None].astype(np.float32) * tint[None, None, :], 0, 255)
    return bgr.astype(np.uint8)


def synthetic_negatives(
    seed: int = 0,
    per_kind: int = DEFAULT_PER_KIND,
    kinds: tuple[NegativeKind, ...] = SYNTHETIC_KINDS,
) -> Iterator[NegativeFrame]:
    """The synthetic scenes, ``per_kind`` of each kind, deterministic in ``seed``.

    Args:
        seed: Seed of the set (each scene has its own generator spawned from it).
        per_kind: Scenes per kind (>= 0).
        kinds: Which kinds.

    Raises:
        ValueError: If ``per_kind`` is negative or a kind is ``real_masked``.
    """
    if per_kind < 0:
        raise ValueError(f"per_kind: must be >= 0, got {per_kind}")
    for kind in kinds:
        if kind not in _SCENES:
            raise ValueError(f"kinds: {kind.value} is not a synthetic kind")
        ki = SYNTHETIC_KINDS.index(kind)
        for i, ss in enumerate(np.random.SeedSequence([int(seed), ki]).spawn(per_kind)):
            rng = np.random.default_rng(ss)
            wh = SIZES_PX[int(rng.choice(len(SIZES_PX), p=_SIZE_WEIGHTS))]
            fmt = list(ImageFormat)[int(rng.choice(3, p=_FORMAT_WEIGHTS))]
            gray = _SCENES[kind](rng, (wh[1], wh[0]))
            yield NegativeFrame(kind, f"{kind.value}_{i:04d}.png", _encode(rng, gray, fmt))


def mask_deck(
    rng: np.random.Generator,
    gray: NDArray[np.uint8],
    rect: cv2.typing.RotatedRect,
    grow: float = 2.6,
) -> NDArray[np.uint8]:
    """``gray`` with the deck covered by a road-like texture.

    The labelled outer-circle ellipse grown ``grow`` times (the 1.5 m square around the 1 m
    circle fits within 2.2 times, with room for perspective) is filled with asphalt whose mean
    level matches the frame's median, with a soft 4-px edge.
    """
    h, w = gray.shape
    mask = np.zeros((h, w), np.float32)
    (cx, cy), (aw, ah), ang = rect
    cv2.ellipse(mask, ((cx, cy), (aw * grow, ah * grow), ang), 1.0, -1)
    mask = np.asarray(cv2.GaussianBlur(mask, (0, 0), 2.0), dtype=np.float32)
    road = _background(rng, (h, w), "asphalt")
    road += float(np.median(gray)) - float(np.mean(road))
    out = gray.astype(np.float32) * (1.0 - mask) + road * mask
    masked: NDArray[np.uint8] = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return masked


def real_masked_negatives(
    dataset_dir: Path, seed: int = 0, every: int = 1
) -> Iterator[NegativeFrame]:
    """Dev frames with the deck masked (ellipse labels) and the frames labelled without a deck.

    Frames whose deck has no ellipse label (``HasTarget = 1`` with -1 values) are skipped: the
    deck cannot be masked there.

    Args:
        dataset_dir: The dataset folder (sequence folders with ``ground_truth.txt``).
        seed: Seed of the masking textures.
        every: Take every ``every``-th frame of each sequence (>= 1).

    Raises:
        ValueError: If the folder holds no sequences, ``every`` < 1, or a frame is unreadable.
    """
    if every < 1:
        raise ValueError(f"every: must be >= 1, got {every}")
    for si, seq_dir in enumerate(find_sequences(dataset_dir)):
        rows = read_ground_truth(seq_dir / GROUND_TRUTH_FILE)
        for i, lab in enumerate(rows):
            if i % every or lab.kind is LabelKind.UNLABELLED:
                continue
            img = cv2.imread(str(seq_dir / lab.file), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ValueError(f"dataset_dir: cannot read image {seq_dir / lab.file}")
            gray = np.asarray(img, dtype=np.uint8)
            if lab.kind is LabelKind.ELLIPSE:
                rng = np.random.default_rng([int(seed), si, i])
                gray = mask_deck(rng, gray, (lab.center_px, lab.axes_px, lab.angle_deg))
            stem = Path(lab.file).stem
            yield NegativeFrame(NegativeKind.REAL_MASKED, f"{seq_dir.name}_{stem}.png", gray)


def write_negatives(frames: Iterator[NegativeFrame], out_dir: Path) -> list[ManifestEntry]:
    """Write frames as ``OUT_DIR/<kind>/<name>`` PNGs and ``OUT_DIR/manifest.json``.

    Raises:
        ValueError: If a file cannot be written.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    entries: list[ManifestEntry] = []
    for fr in frames:
        folder = out_dir / fr.kind.value
        folder.mkdir(exist_ok=True)
        path = folder / fr.name
        if not cv2.imwrite(str(path), np.asarray(fr.image)):
            raise ValueError(f"out_dir: cannot write {path}")
        img = fr.image
        fmt = (
            ImageFormat.GRAY16
            if img.dtype == np.uint16
            else (ImageFormat.BGR8 if img.ndim == 3 else ImageFormat.GRAY8)
        )
        entries.append(
            ManifestEntry(
                f"{fr.kind.value}/{fr.name}",
                fr.kind.value,
                int(img.shape[1]),
                int(img.shape[0]),
                fmt.value,
            )
        )
    (out_dir / MANIFEST_FILE).write_text(json.dumps([asdict(e) for e in entries], indent=1) + "\n")
    return entries
