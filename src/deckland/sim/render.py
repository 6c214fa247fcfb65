"""Planar-scene renderer: exact homographies of the ground and deck, shaded truck boxes, effects.

A scene of planes renders exactly by homographies: the ground albedo (one large image, see
:func:`deckland.sim.world.build_ground`) is warped into the camera with ``cv2.warpPerspective``,
the deck texture with a second warp into the deck's region only (a transparent border
composites it over what is drawn with its edge's coverage in the same pass), and the truck body
is drawn as flat-shaded box faces in painter's order (separating-axis ordering, exact for the
disjoint boxes of :func:`deckland.sim.truck.truck_boxes`). From above the deck, what its image
hides (ground, ground shadows, the boxes and faces below it) is not drawn at all
(:meth:`Renderer._deck_cover_px`); the pixels are the same.

Image formation: ``pixel = albedo * light / 255 * exposure * 1.1`` where ``light`` is Lambert
shading (``ambient + (1 - ambient) * max(0, n . sun)``, with the ground in shadow at
``ambient``); shadows of the truck and the UAV are cast onto the ground and deck along the sun;
then an optional specular glare spot on the deck, vignetting, motion blur along the image motion
during the exposure, and sensor noise.

Pixel convention (as :mod:`deckland.camera`): pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``
so its centre is ``(i + 0.5, j + 0.5)``; a world point projects where
:meth:`deckland.camera.PinholeCamera.project` says. Lens distortion is not rendered.

Usage (controller-independent, e.g. in tests)::

    r = Renderer(config, np.random.default_rng(0))
    w_R_c, w_t_c = camera_pose_w(uav_pos, w_R_b, yaw, GimbalAngles(pitch_rad=pi/2), b_t_c)
    image = r.render(w_R_c, w_t_c, truck_state, uav_position_w_m=uav_pos)   # (360, 640) uint8
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import cast

import cv2
import numpy as np

from deckland._validate import FloatArray, as_float_array
from deckland.frames import body_R_camera, rot_z
from deckland.messages import CameraFrame, GimbalAngles
from deckland.sim.config import SimConfig
from deckland.sim.deck import deck_texture, texture_px_to_deck_m
from deckland.sim.truck import Box, TruckState, truck_boxes
from deckland.sim.world import GroundMap, build_ground

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_SCALE = float(1 << _SHIFT)
_NEAR_M = 0.05
_SKY_VALUE = 215
#: Camera response: grey level = albedo * light / 255 * exposure * IMAGE_GAIN (white deck
#: in full sun saturates, as on the real outdoor frames).
IMAGE_GAIN = 1.1
#: Deck texture resolution, pixels per metre (1.5 m deck -> 600 px: sharper than the camera
#: needs above 1 m range).
DECK_PX_PER_M = 400.0

# UAV silhouette for its shadow: body plate and four propeller discs in the body frame (metres).
_UAV_SHADOW_BODY: tuple[FloatArray, ...] = (
    np.array([[0.15, 0.15], [-0.15, 0.15], [-0.15, -0.15], [0.15, -0.15]]),
    *(
        np.column_stack([0.23 * sx + 0.18 * np.cos(a), 0.23 * sy + 0.18 * np.sin(a)])
        for sx in (-1, 1) for sy in (-1, 1)
        for a in [np.linspace(0.0, 2 * np.pi, 10, endpoint=False)]
    ),
    np.array([[0.33, 0.02], [-0.33, 0.02], [-0.33, -0.02], [0.33, -0.02]]),
)
_UAV_SHADOW_ALL: FloatArray = np.vstack(_UAV_SHADOW_BODY)
_UAV_SHADOW_SPANS: tuple[tuple[int, int], ...] = tuple(
    (int(a), int(a) + len(sh)) for a, sh in zip(
        np.cumsum([0] + [len(sh) for sh in _UAV_SHADOW_BODY])[:-1], _UAV_SHADOW_BODY, strict=True)
)

def _inset_miters(shapes: tuple[FloatArray, ...]) -> FloatArray:
    """(N, 2) per vertex of convex polygons: ``v + d * miter`` insets each polygon by ``d``."""
    out = []
    for sh in shapes:
        e = np.roll(sh, -1, axis=0) - sh
        area2 = float(np.sum(sh[:, 0] * np.roll(sh[:, 1], -1) - np.roll(sh[:, 0], -1) * sh[:, 1]))
        sgn = 1.0 if area2 > 0 else -1.0
        n = sgn * np.column_stack([-e[:, 1], e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
        n_prev = np.roll(n, 1, axis=0)  # edge i-1 ends at vertex i
        out.append((n_prev + n) / (1.0 + np.sum(n_prev * n, axis=1))[:, None])
    return np.vstack(out)


#: Inset directions of the shadow's vertices (see :func:`_inset_miters`): the polygons are
#: inset by :data:`_AA_BLOAT_PX` (converted to metres at the shadow's range) before filling.
_UAV_SHADOW_MITERS: FloatArray = _inset_miters(_UAV_SHADOW_BODY)

#: Index arrays (K, N) of the shadow's parts with N vertices each, for batched fills.
_UAV_SHADOW_GROUPS: tuple[np.ndarray, ...] = tuple(
    np.array([list(range(a, b)) for a, b in _UAV_SHADOW_SPANS if b - a == n])
    for n in sorted({b - a for a, b in _UAV_SHADOW_SPANS})
)


def camera_pose_w(
    uav_position_w_m: FloatArray,
    w_R_b: FloatArray,
    yaw_rad: float,
    gimbal: GimbalAngles,
    b_t_c_m: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Camera pose in the world from the UAV pose and the gimbal angles.

    Args:
        uav_position_w_m: (3,) body origin, ENU metres.
        w_R_b: (3, 3) body attitude (FLU in ENU).
        yaw_rad: Body yaw (the heading frame ``H`` is ``Rz(yaw)``).
        gimbal: Camera angles relative to ``H`` (positive pitch looks down).
        b_t_c_m: (3,) optical centre in the body frame, metres.

    Returns:
        ``(w_R_c, w_t_c_m)``: optical-frame orientation and centre in the world.
    """
    w_R_c = rot_z(yaw_rad) @ body_R_camera(gimbal.roll_rad, gimbal.pitch_rad, gimbal.yaw_rad)
    w_t_c = np.asarray(uav_position_w_m, dtype=np.float64) + w_R_b @ np.asarray(b_t_c_m, float)
    return w_R_c, w_t_c


def sun_direction_w(elevation_rad: float, azimuth_rad: float) -> FloatArray:
    """(3,) unit vector from the scene towards the sun (ENU)."""
    ce = math.cos(elevation_rad)
    return np.array([ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad),
                     math.sin(elevation_rad)])


#: OpenCV's anti-aliased polygon fill covers about 0.65 px beyond each edge; polygons are
#: shrunk by this much first so that filled areas match the true polygon (to ~0.1 px).
_AA_BLOAT_PX = 0.65


def _shrink_convex(poly: FloatArray, d: float = _AA_BLOAT_PX) -> list[tuple[float, float]] | None:
    """Offset a convex polygon (N, 2) inward by ``d``; None if it vanishes (plain Python: tiny)."""
    pts = np.asarray(poly, dtype=np.float64).tolist()  # Python floats, the same values
    clean = [pts[0]]
    for q in pts[1:]:
        if abs(q[0] - clean[-1][0]) + abs(q[1] - clean[-1][1]) > 1e-6:
            clean.append(q)
    if len(clean) > 1 and abs(clean[0][0] - clean[-1][0]) + abs(clean[0][1] - clean[-1][1]) <= 1e-6:
        clean.pop()
    n = len(clean)
    if n < 3:
        return None
    area2 = 0.0
    for i in range(n):
        x0, y0 = clean[i]
        x1, y1 = clean[(i + 1) % n]
        area2 += x0 * y1 - x1 * y0
    if abs(area2) < 1e-9:
        return None
    sgn = 1.0 if area2 > 0 else -1.0
    lines = []  # (point on offset edge, unit direction)
    for i in range(n):
        x0, y0 = clean[i]
        x1, y1 = clean[(i + 1) % n]
        ln = math.hypot(x1 - x0, y1 - y0)
        dx, dy = (x1 - x0) / ln, (y1 - y0) / ln
        nx, ny = -sgn * dy, sgn * dx
        lines.append((x0 + d * nx, y0 + d * ny, dx, dy))
    out = []
    for i in range(n):
        ox, oy, ux, uy = lines[i - 1]
        px, py, vx, vy = lines[i]
        cross = ux * vy - uy * vx
        if abs(cross) < 1e-9:
            out.append((px, py))
            continue
        t = ((px - ox) * vy - (py - oy) * vx) / cross
        out.append((ox + t * ux, oy + t * uy))
    a2 = 0.0
    for i in range(n):
        x0, y0 = out[i]
        x1, y1 = out[(i + 1) % n]
        a2 += x0 * y1 - x1 * y0
    if a2 * sgn <= 0:
        return None
    return out


def _fixed(polys: list[FloatArray]) -> list[np.ndarray]:
    """Shrink (see :data:`_AA_BLOAT_PX`) and convert to cv2 fixed-point int32 (N, 1, 2)."""
    return [f for f in _fixed_each(polys) if f is not None]


def _fixed_each(polys: list[FloatArray] | FloatArray) -> list[np.ndarray | None]:
    """:func:`_fixed` per polygon: the (N, 1, 2) int32 polygon, or None where it vanishes.

    The rounding is Python's ``round`` of each ``coordinate * 16`` (half to even, as
    ``np.round``: the same integers).
    """
    out: list[np.ndarray | None] = []
    for poly in polys:
        q = _shrink_convex(poly)
        out.append(None if q is None else np.array(
            [[(round(x * _SCALE), round(y * _SCALE))] for x, y in q], dtype=np.int32))
    return out


#: Below this many polygons :func:`_fixed_each` (plain Python) is faster than the batched
#: :func:`_fixed_quads` (whose numpy calls cost about as much as 8 polygons' Python), measured.
_BATCH_MIN_POLYS = 8


@lru_cache(maxsize=16)
def _cyclic(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of the next and the previous vertex of an n-gon (``np.roll`` by -1 / +1)."""
    i = np.arange(n)
    return (i + 1) % n, (i - 1) % n


def _fixed_quads(quads: FloatArray) -> list[np.ndarray | None]:
    """:func:`_fixed` of many convex polygons (K, N, 2) at once, with the same arithmetic.

    Every operation is the elementwise IEEE one :func:`_shrink_convex` does in Python floats (in
    the same order; edge lengths by ``math.hypot`` as there), so the fixed-point vertices are
    identical; polygons that need its special cases (repeated vertices, degenerate area or
    corners) go through :func:`_shrink_convex` itself.

    Returns:
        Per polygon the (N, 1, 2) int32 fixed-point polygon, or None where it vanishes.
    """
    k, n = quads.shape[0], quads.shape[1]
    x, y = quads[:, :, 0], quads[:, :, 1]
    nxt, prv = _cyclic(n)
    x1, y1 = x[:, nxt], y[:, nxt]
    ex, ey = x1 - x, y1 - y
    odd = (np.abs(ex) + np.abs(ey) <= 1e-6).any(axis=1)
    t = x * y1 - x1 * y
    area2 = t[:, 0] + t[:, 1]
    for j in range(2, n):  # summed in _shrink_convex's order
        area2 = area2 + t[:, j]
    odd |= np.abs(area2) < 1e-9
    sgn = np.where(area2 > 0, 1.0, -1.0)[:, None]
    ln = np.array([math.hypot(a, b) for a, b in zip(ex.ravel().tolist(), ey.ravel().tolist(),
                                                     strict=True)]).reshape(k, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        dx, dy = ex / ln, ey / ln
        ox = x + _AA_BLOAT_PX * (-sgn * dy)
        oy = y + _AA_BLOAT_PX * (sgn * dx)
        # corner i joins offset edge i-1 (o*, u*) and offset edge i (p*, v*)
        pox, poy = ox[:, prv], oy[:, prv]
        ux, uy = dx[:, prv], dy[:, prv]
        cross = ux * dy - uy * dx
        odd |= (np.abs(cross) < 1e-9).any(axis=1)
        tt = ((ox - pox) * dy - (oy - poy) * dx) / cross
        cx, cy = pox + tt * ux, poy + tt * uy
        c1x, c1y = cx[:, nxt], cy[:, nxt]
        a = cx * c1y - c1x * cy
        a2 = a[:, 0] + a[:, 1]
        for j in range(2, n):
            a2 = a2 + a[:, j]
        gone = a2 * sgn[:, 0] <= 0
        xy = np.stack([np.where(odd[:, None], 0.0, cx), np.where(odd[:, None], 0.0, cy)], axis=2)
    fixed = np.round(xy * _SCALE).astype(np.int32).reshape(k, n, 1, 2)
    out: list[np.ndarray | None] = []
    for i in range(k):
        if odd[i]:
            f = _fixed([quads[i]])
            out.append(f[0] if f else None)
        else:
            out.append(None if gone[i] else fixed[i])
    return out


def _fill_union(img: np.ndarray, fixed: list[np.ndarray], value: int) -> None:
    """Anti-aliased fill of the union of fixed-point polygons (as :func:`_fixed` makes them).

    One ``cv2.fillPoly`` per polygon: given several contours at once it fills by the even-odd
    rule, so where two of them overlap (the parts of a shadow) it would leave a hole.
    """
    for f in fixed:
        cv2.fillPoly(img, [f], int(value), cv2.LINE_AA, _SHIFT)


def _fill(img: np.ndarray, polys: list[FloatArray], value: int) -> None:
    """Anti-aliased fill of the union of convex polygons given in dst-index coordinates."""
    _fill_union(img, _fixed(polys), value)


def _clip_near(points_c: FloatArray, near: float = _NEAR_M) -> FloatArray:
    """Sutherland-Hodgman clip of a closed polygon (N, 3) in the camera frame to z >= near."""
    out: list[FloatArray] = []
    n = points_c.shape[0]
    for i in range(n):
        a, b = points_c[i], points_c[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


@dataclass(frozen=True)
class FrameJob:
    """One frame to draw: its camera pose and scene, with its random draws already made.

    Made by :meth:`Renderer.prepare`, drawn by :meth:`Renderer.draw`.

    Attributes:
        w_R_c: (3, 3) optical-frame orientation in ENU.
        w_t_c_m: (3,) optical centre in ENU, metres.
        truck: Truck truth state (None: no truck).
        uav_position_w_m: (3,) UAV body position for its shadow, or None.
        uav_yaw_rad: UAV yaw for the shadow.
        blur_px: Image motion during the exposure, pixels.
        effects: False for the clean image.
        gain: Exposure gain of this frame (with its random variation).
        noise_offset_px: ``(row, col)`` offset into the noise pattern, or None (no noise).
        paint_order: Far-to-near order of the truck's boxes (None: the truck is not in view).
    """

    w_R_c: FloatArray
    w_t_c_m: FloatArray
    truck: TruckState | None
    uav_position_w_m: FloatArray | None
    uav_yaw_rad: float
    blur_px: tuple[float, float]
    effects: bool
    gain: float
    noise_offset_px: tuple[int, int] | None
    paint_order: list[int] | None = None


class DeferredFrame(CameraFrame):
    """A :class:`~deckland.messages.CameraFrame` whose pixels are drawn when first read.

    The simulator hands these to controllers: a frame the mission skips (the detector runs on
    every third frame while waiting for the vehicle) is never drawn, and one that is read gets
    exactly the pixels an eager render would have given (its random draws were made in
    :meth:`Renderer.prepare`, in order).

    Args:
        draw: Makes the image, e.g. ``functools.partial(renderer.draw, job)``; called once.
        t_s: Exposure time stamp, seconds.
        gimbal: Gimbal angles at the exposure.
        seq: Frame counter.
    """

    def __init__(self, draw: Callable[[], np.ndarray], t_s: float, gimbal: GimbalAngles,
                 seq: int = 0) -> None:
        object.__setattr__(self, "_draw", draw)
        object.__setattr__(self, "_pixels", None)
        object.__setattr__(self, "t_s", t_s)
        object.__setattr__(self, "gimbal", gimbal)
        object.__setattr__(self, "seq", seq)

    @property
    def image(self) -> np.ndarray:
        """(H, W) uint8 image, drawn on first access."""
        img: np.ndarray | None = self.__dict__["_pixels"]
        if img is None:
            img = self.__dict__["_draw"]()
            object.__setattr__(self, "_pixels", img)
            object.__setattr__(self, "_draw", None)
        return img

    @property
    def drawn(self) -> bool:
        """Whether the pixels have been drawn."""
        return self.__dict__["_pixels"] is not None


class Renderer:
    """Renders grayscale camera frames of the arena, the truck and the deck.

    Args:
        config: Simulator configuration (world, truck, camera intrinsics, imaging).
        rng: Random generator for per-frame noise, exposure variation and the per-trial glare
            decision.
        ground: Ground albedo map; default :func:`build_ground` of ``config.world`` (cached).
    """

    def __init__(
        self, config: SimConfig, rng: np.random.Generator, ground: GroundMap | None = None
    ) -> None:
        self.config = config
        self._rng = rng
        cam = config.camera.camera
        self.camera = cam
        self.width_px, self.height_px = cam.width_px, cam.height_px
        self.K = cam.K
        self.K_inv = np.linalg.inv(self.K)
        self.ground = ground if ground is not None else build_ground(config.world)
        self._A_ground = self.ground.texture_px_to_world_m()
        geo = config.truck.deck
        self.deck_texture = deck_texture(geo, DECK_PX_PER_M, white=250, black=30)
        self._A_deck = texture_px_to_deck_m(geo, DECK_PX_PER_M)
        self._deck_ones = np.full_like(self.deck_texture, 255)
        # the deck square inset by one texel (3, 4) homogeneous: inside it, every bilinear
        # sample of the texture falls on it (texel centres run from -h + s/2 to h - s/2)
        hin = 0.5 * geo.side_m - geo.side_m / self.deck_texture.shape[1]
        self._deck_inner_h = np.array([[hin, -hin, -hin, hin], [hin, hin, -hin, -hin],
                                       [1.0, 1.0, 1.0, 1.0]])
        g = np.arange(-48, 49, dtype=np.float32) / 16.0  # +-3 sigma in 97 samples
        gauss = np.exp(-0.5 * (g[:, None] ** 2 + g[None, :] ** 2))
        self._glare_template = np.clip(
            np.rint(config.imaging.glare_strength * gauss), 0, 255).astype(np.uint8)
        self.boxes: tuple[Box, ...] = truck_boxes(config.truck)
        self._corners_t = np.vstack([b.corners() for b in self.boxes])
        self._bounds = sorted({(k, v) for b in self.boxes for k in range(3)
                               for v in (b.lo_t_m[k], b.hi_t_m[k])})
        self._bound_axes = np.array([k for k, _ in self._bounds], dtype=np.intp)
        self._bound_values = np.array([v for _, v in self._bounds])
        self._order_cache: dict[tuple[bytes, int], list[int]] = {}
        self._faces = _box_faces(self.boxes)
        self._face_rows = np.array([f[3] for faces in self._faces for f in faces])  # (6 N, 4)
        # the faces' fields as arrays (box-major, as self._faces), for the batched selection
        flat = [f for faces in self._faces for f in faces]
        self._face_axis = np.array([f[0] for f in flat], dtype=np.intp)
        self._face_side = np.array([f[1] for f in flat], dtype=bool)
        self._face_bound = np.array([f[2] for f in flat])
        self._face_top = np.array([f[4] for f in flat], dtype=bool)
        self._face_lit_index = [2 * f[0] + int(f[1]) for f in flat]
        self._face_albedo = [b.albedo for b in self.boxes for _ in range(6)]
        self._face_box = np.repeat(np.arange(len(self.boxes)), 6)
        self._deck_index = next(i for i, b in enumerate(self.boxes) if b.name == "deck")
        self._shadow_corners_t = np.vstack([b.corners() for b in self.boxes
                                            if b.name in ("chassis", "cab", "deck")])
        self._glare_spots: dict[int, np.ndarray] = {}
        hs = 0.5 * config.truck.deck.side_m
        dc, dz = config.truck.deck_center_x_m, config.truck.deck.height_m
        self._deck_top_t = np.array([[dc + hs, hs, dz], [dc - hs, hs, dz],
                                     [dc - hs, -hs, dz], [dc + hs, -hs, dz]])
        self._deck_square_f32 = np.array([[hs, hs], [-hs, hs], [-hs, -hs], [hs, -hs]],
                                         np.float32)
        im = config.imaging
        self.sun_w = sun_direction_w(im.sun_elevation_rad, im.sun_azimuth_rad)
        self._ambient = im.ambient_fraction
        self._T_half = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
        h, w = self.height_px, self.width_px
        self._albedo = np.empty((h, w), np.uint8)
        self._light = np.empty((h, w), np.uint8)
        self._mask = np.zeros((h, w), np.uint8)  # the deck's coverage (see _deck_mask)
        self._deck_mask_box: tuple[int, int, int, int] | None = None
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx + 0.5 - cam.cx_px) ** 2 + (yy + 0.5 - cam.cy_px) ** 2) / (
            cam.cx_px**2 + cam.cy_px**2
        )
        self._vignette = np.clip(255.0 * (1.0 - im.vignetting * r2), 0, 255).astype(np.uint8)
        self._noise_pad = 32
        if im.noise_sigma > 0:
            nz = rng.normal(0.0, im.noise_sigma, size=(h + self._noise_pad, w + self._noise_pad))
            nz = np.rint(nz)
            self._noise_pos = np.clip(nz, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-nz, 0, 255).astype(np.uint8)
        self.glare_active = bool(rng.random() < im.glare_probability)
        self._exposure_x = 0.0
        self._ground_light = self._lambert(np.array([0.0, 0.0, 1.0]))
        fr = np.array([[cam.fx_px, 0.0, cam.cx_px], [-cam.fx_px, 0.0, cam.width_px - cam.cx_px],
                       [0.0, cam.fy_px, cam.cy_px], [0.0, -cam.fy_px, cam.height_px - cam.cy_px]])
        self._frustum_normals = fr / np.linalg.norm(fr, axis=1, keepdims=True)
        # bounding sphere of the truck and its shadow: body half-diagonal plus shadow length
        tc = config.truck
        top = tc.deck.height_m
        shadow_len = top / max(math.tan(im.sun_elevation_rad), 0.05)
        self._shadow_shift = 0.5 * shadow_len * np.array([self.sun_w[0], self.sun_w[1], 0.0]) / (
            max(1e-9, math.hypot(self.sun_w[0], self.sun_w[1])))
        self._truck_radius = (math.sqrt((0.5 * tc.length_m + abs(tc.deck_center_x_m)) ** 2
                                        + (0.5 * max(tc.width_m, tc.deck.side_m)) ** 2
                                        + (0.5 * top + 0.1) ** 2) + 0.5 * shadow_len + 0.2)

    # ------------------------------------------------------------------ helpers
    def _lambert(self, normal_w: FloatArray) -> int:
        a = self._ambient
        return round(255.0 * (a + (1.0 - a) * max(0.0, float(normal_w @ self.sun_w))))

    def project_w(self, points_w_m: FloatArray, c_R_w: FloatArray, w_t_c: FloatArray
                  ) -> FloatArray:
        """(N, 3) world points to (N, 2) pixel coordinates (camera.py convention), no clipping."""
        pc = (np.asarray(points_w_m, dtype=np.float64) - w_t_c) @ c_R_w.T
        uv = pc @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def _poly_px(self, points_w: FloatArray, c_R_w: FloatArray, w_t_c: FloatArray
                 ) -> FloatArray | None:
        """Clip a world polygon to the near plane; (N, 2) float dst-index coordinates."""
        pc = (points_w - w_t_c) @ c_R_w.T
        if (pc[:, 2] < _NEAR_M).all():
            return None
        if (pc[:, 2] < _NEAR_M).any():
            pc = _clip_near(pc)
            if pc.shape[0] < 3:
                return None
        uv = pc @ self.K.T
        px = uv[:, :2] / uv[:, 2:3] - 0.5
        np.clip(px, -1e5, 1e5, out=px)
        out: FloatArray = px
        return out

    def _plane_homography(self, c_R_w: FloatArray, w_t_c: FloatArray, w_R_p: FloatArray,
                          w_t_p: FloatArray) -> FloatArray:
        """Plane (x, y, 1) in plane frame p -> camera pixel (camera.py convention)."""
        cols = np.column_stack([c_R_w @ w_R_p[:, 0], c_R_w @ w_R_p[:, 1],
                                c_R_w @ (w_t_p - w_t_c)])
        return self.K @ cols

    def motion_blur_px(self, w_R_c0: FloatArray, w_t_c0: FloatArray, w_R_c1: FloatArray,
                       w_t_c1: FloatArray) -> tuple[float, float]:
        """Image motion (du, dv) of the ground point under the principal point between poses.

        Pass the camera pose at the start and end of the exposure.
        """
        ray = w_R_c1 @ np.array([0.0, 0.0, 1.0])
        if ray[2] > -1e-3:
            dist = 50.0
        else:
            dist = min(200.0, -w_t_c1[2] / ray[2])
        p = w_t_c1 + dist * ray
        uv0 = self.project_w(p[np.newaxis], w_R_c0.T, w_t_c0)[0]
        uv1 = self.project_w(p[np.newaxis], w_R_c1.T, w_t_c1)[0]
        d = uv1 - uv0
        if not np.all(np.isfinite(d)):
            return 0.0, 0.0
        return float(d[0]), float(d[1])

    def _truck_sphere_centre(self, truck: TruckState) -> FloatArray:
        c: FloatArray = truck.position_w_m + np.array([0.0, 0.0, 0.75]) - self._shadow_shift
        return c

    def _sphere_visible(self, centre_w: FloatArray, radius_m: float, c_R_w: FloatArray,
                        w_t_c: FloatArray) -> bool:
        """Whether a sphere may intersect the view frustum (conservative)."""
        pc = c_R_w @ (np.asarray(centre_w, float) - w_t_c)
        if pc[2] < -radius_m:
            return False
        return bool((self._frustum_normals @ pc >= -radius_m).all())

    # ------------------------------------------------------------------ rendering
    def render_view(
        self,
        uav_position_w_m: FloatArray,
        w_R_b: FloatArray,
        yaw_rad: float,
        gimbal: GimbalAngles,
        truck: TruckState | None,
        **kwargs: object,
    ) -> np.ndarray:
        """Render from a UAV pose and gimbal angles (composes :func:`camera_pose_w`).

        Args:
            uav_position_w_m: (3,) body origin, ENU metres.
            w_R_b: (3, 3) body attitude.
            yaw_rad: Body yaw (heading frame), radians.
            gimbal: Camera angles relative to the heading frame.
            truck: Truck truth state or None.
            **kwargs: Passed to :meth:`render` (``blur_px``, ``effects``).

        Returns:
            (height, width) uint8 image; the UAV's own shadow is included.
        """
        w_R_c, w_t_c = camera_pose_w(uav_position_w_m, w_R_b, yaw_rad, gimbal,
                                     np.asarray(self.config.camera.b_t_c_m, dtype=np.float64))
        return self.render(w_R_c, w_t_c, truck, uav_position_w_m=uav_position_w_m,
                           uav_yaw_rad=yaw_rad, **kwargs)  # type: ignore[arg-type]

    def deck_outer_ellipse_px(
        self, w_R_c: FloatArray, w_t_c_m: FloatArray, truck: TruckState
    ) -> tuple[FloatArray, FloatArray, float] | None:
        """Image ellipse of the deck's outer black circle (the dataset's label), exact.

        Returns:
            ``(center_px (2,), axes_px (2,) full lengths, angle_deg)`` in OpenCV RotatedRect
            convention, in :mod:`deckland.camera` pixel coordinates (pixel centres at
            ``i + 0.5``; subtract 0.5 for ``cv2.ellipse``'s integer-centre convention), or None
            if part of the circle is behind the camera.
        """
        cfg = self.config.truck
        a = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
        rad = cfg.deck.circle_outer_radius_m
        pts_t = np.column_stack([cfg.deck_center_x_m + rad * np.cos(a), rad * np.sin(a),
                                 np.full(a.shape, cfg.deck.height_m)])
        pc = (truck.to_world(pts_t) - np.asarray(w_t_c_m, float)) @ np.asarray(w_R_c, float)
        if np.any(pc[:, 2] <= _NEAR_M):
            return None
        uv = self.project_w(truck.to_world(pts_t), np.asarray(w_R_c, float).T,
                            np.asarray(w_t_c_m, float))
        # the projection of a circle is an ellipse: fit exact points (cv2's RotatedRect
        # convention, as the dataset labels), centred for float32 precision
        m = uv.mean(axis=0)
        (cx, cy), (ax, ay), ang = cv2.fitEllipse((uv - m).astype(np.float32))
        return np.array([cx + m[0], cy + m[1]]), np.array([ax, ay]), float(ang)

    def render(
        self,
        w_R_c: FloatArray,
        w_t_c_m: FloatArray,
        truck: TruckState | None,
        *,
        uav_position_w_m: FloatArray | None = None,
        uav_yaw_rad: float = 0.0,
        blur_px: tuple[float, float] = (0.0, 0.0),
        effects: bool = True,
    ) -> np.ndarray:
        """Render one grayscale frame.

        Args:
            w_R_c: (3, 3) optical-frame orientation in ENU.
            w_t_c_m: (3,) optical centre in ENU, metres.
            truck: Truck truth state (None: no truck in the scene).
            uav_position_w_m: (3,) UAV body position for its shadow (None: no UAV shadow).
            uav_yaw_rad: UAV yaw for the shadow's orientation.
            blur_px: Image motion during the exposure, pixels (see :meth:`motion_blur_px`).
            effects: False renders the clean image: no noise, vignetting, blur, glare or
                exposure variation (geometry tests).

        Returns:
            (height, width) uint8 image (a new array).
        """
        return self.draw(self.prepare(w_R_c, w_t_c_m, truck, uav_position_w_m=uav_position_w_m,
                                      uav_yaw_rad=uav_yaw_rad, blur_px=blur_px,
                                      effects=effects))

    def prepare(
        self,
        w_R_c: FloatArray,
        w_t_c_m: FloatArray,
        truck: TruckState | None,
        *,
        uav_position_w_m: FloatArray | None = None,
        uav_yaw_rad: float = 0.0,
        blur_px: tuple[float, float] = (0.0, 0.0),
        effects: bool = True,
    ) -> FrameJob:
        """The first half of :meth:`render`: check the pose and make the frame's random draws.

        Everything random about a frame (exposure variation, the noise pattern's offset) is
        drawn here, in the order :meth:`render` draws it, so that :meth:`draw` can make the
        pixels later, or never, without changing any other frame (see :class:`DeferredFrame`).
        Arguments as :meth:`render`; the arrays are copied.
        """
        R = np.array(w_R_c, dtype=np.float64)
        t = np.array(w_t_c_m, dtype=np.float64)
        if R.shape != (3, 3) or t.shape != (3,) or not math.isfinite(
                float(R.sum()) + float(t.sum())):  # (a NaN or inf anywhere makes the sum so)
            as_float_array(R, "w_R_c", (3, 3))  # raises with the precise message
            as_float_array(t, "w_t_c_m", (3,))
        im = self.config.imaging
        gain = IMAGE_GAIN * im.exposure
        if effects and im.exposure_variation_frac > 0:
            self._exposure_x = 0.97 * self._exposure_x + math.sqrt(1 - 0.97**2) * float(
                self._rng.standard_normal())
            gain *= 1.0 + im.exposure_variation_frac * self._exposure_x
        noise: tuple[int, int] | None = None
        if effects and im.noise_sigma > 0:
            oy, ox = self._rng.integers(0, self._noise_pad, size=2)
            noise = (int(oy), int(ox))
        uav_p = None if uav_position_w_m is None else np.array(uav_position_w_m, np.float64)
        order = None
        if truck is not None and self._sphere_visible(
                self._truck_sphere_centre(truck), self._truck_radius, R.T, t):
            order = self._paint_order_for(truck, t)
        return FrameJob(R, t, truck, uav_p, float(uav_yaw_rad),
                        (float(blur_px[0]), float(blur_px[1])), bool(effects), gain, noise,
                        order)

    def draw(self, job: FrameJob) -> np.ndarray:
        """The second half of :meth:`render`: the pixels of a prepared frame (a new array)."""
        R, t, truck = job.w_R_c, job.w_t_c_m, job.truck
        uav_position_w_m, uav_yaw_rad = job.uav_position_w_m, job.uav_yaw_rad
        blur_px, effects = job.blur_px, job.effects
        c_R_w = R.T
        w, h = self.width_px, self.height_px
        im = self.config.imaging
        alb, light = self._albedo, self._light
        # ground plane z = 0: texture index -> ground (x, y) -> pixel -> dst index
        order = job.paint_order
        if order is None:  # not in view (decided in prepare)
            truck = None
        # the deck's top, where it hides everything below it (None: it hides nothing)
        cover = None if truck is None else self._deck_cover_px(truck, c_R_w, t)
        self._deck_mask_box = None  # the deck's anti-aliased mask, drawn when first needed
        H = self._T_half @ self._plane_homography(c_R_w, t, np.eye(3), np.zeros(3))
        self._warp_ground(H @ self._A_ground, cover)
        light.fill(self._ground_light)
        # sky: pixels whose ray does not descend
        self._fill_sky(R, t)
        # shadows on the ground (skip what cannot be in view)
        if truck is not None:
            self._truck_shadows(truck, c_R_w, t, cover)
        deck_plane = truck is not None and self._uav_shadow_on_deck(uav_position_w_m, truck)
        if uav_position_w_m is not None and not deck_plane and uav_position_w_m[2] > 0.0:
            s_w = self.sun_w
            centre = np.asarray(uav_position_w_m, float) - (uav_position_w_m[2] / s_w[2]) * s_w
            if self._sphere_visible(centre, 0.8, c_R_w, t):
                self._uav_shadow(uav_position_w_m, uav_yaw_rad, 0.0, c_R_w, t, None)
        deck_quad: np.ndarray | None = None
        if truck is not None:
            deck_quad = self._draw_truck(truck, c_R_w, t, order or [], cover)
            if uav_position_w_m is not None and deck_plane and deck_quad is not None:
                self._uav_shadow(uav_position_w_m, uav_yaw_rad, self.config.truck.deck.height_m,
                                 c_R_w, t, truck, cover)
        out = cv2.multiply(alb, light, scale=job.gain / 255.0)  # a new array, returned
        if not effects:
            return out
        if self.glare_active and truck is not None and deck_quad is not None:
            self._glare(truck, c_R_w, t, out, cover)
        if im.vignetting > 0:
            cv2.multiply(out, self._vignette, dst=out, scale=1.0 / 255.0)
        if im.motion_blur:
            bl = math.hypot(blur_px[0], blur_px[1])
            if bl >= 1.5:
                out = self._blur(out, blur_px)
        if job.noise_offset_px is not None:
            oy, ox = job.noise_offset_px
            cv2.add(out, self._noise_pos[oy:oy + h, ox:ox + w], dst=out)
            cv2.subtract(out, self._noise_neg[oy:oy + h, ox:ox + w], dst=out)
        return out

    def _deck_cover_px(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray
                       ) -> FloatArray | None:
        """The deck top's pixel quad (dst index coordinates) when it hides what is below it.

        From above the deck's plane, the deck plate is the truck's topmost box and drawn last
        (painter's order), so its top face overwrites every pixel inside its image (the deck
        texture's warp writes each pixel whose bilinear footprint lies on the texture); the
        ground, the ground shadows and the lower boxes need not be drawn there.

        Returns:
            (4, 2) convex quad, or None (camera at or below the deck's plane, or a corner
            behind the camera).
        """
        cfg = self.config.truck
        cam_t = truck.to_truck(w_t_c)
        if cam_t[2] <= cfg.deck.height_m + 1e-3:
            return None
        pc = (truck.to_world(self._deck_top_t) - w_t_c) @ c_R_w.T
        if not bool((pc[:, 2] >= _NEAR_M).all()):
            return None
        uvw = pc @ self.K.T
        quad: FloatArray = uvw[:, :2] / uvw[:, 2:3] - 0.5
        return quad

    def _warp_ground(self, M: FloatArray, cover: FloatArray | None) -> None:
        """Warp the ground albedo into ``self._albedo``, except where ``cover`` hides it.

        The image is cut into bands of rows; in each band the pixels whose centres lie inside
        the convex ``cover`` (by :data:`_COVER_MARGIN_PX`) on every row of the band are skipped,
        the rest warped band by band (the same homography, translated to each piece).
        """
        w, h = self.width_px, self.height_px
        img, alb, mean = self.ground.image, self._albedo, self.ground.mean_value
        border = cv2.BORDER_WRAP if self.ground.wrap else cv2.BORDER_CONSTANT  # endless roads
        pieces = _uncovered_pieces(cover, w, h) if cover is not None else [(0, 0, w, h)]
        for x0, y0, x1, y1 in pieces:
            Mp = M if x0 == 0 and y0 == 0 else np.array(
                [[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ M
            cv2.warpPerspective(img, Mp, (x1 - x0, y1 - y0), dst=alb[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderMode=border, borderValue=mean)

    def _fill_sky(self, w_R_c: FloatArray, w_t_c: FloatArray) -> None:
        # d_z(u, v) = row 2 of (w_R_c @ K^-1) . (u, v, 1), with u = i + 0.5
        a, b, c = (w_R_c @ self.K_inv)[2]
        c = c + 0.5 * a + 0.5 * b  # in dst index coordinates
        w, h = self.width_px, self.height_px
        corners = np.array([[-1.0, -1.0], [w + 1.0, -1.0], [w + 1.0, h + 1.0], [-1.0, h + 1.0]])

        def f(p: FloatArray) -> float:
            return float(a * p[0] + b * p[1] + c)

        vals = [f(p) for p in corners]
        if all(v < 0 for v in vals):
            return
        poly: list[FloatArray] = []
        for i in range(4):
            p, q = corners[i], corners[(i + 1) % 4]
            fp, fq = vals[i], vals[(i + 1) % 4]
            if fp >= 0:
                poly.append(p)
            if (fp >= 0) != (fq >= 0):
                s = fp / (fp - fq)
                poly.append(p + s * (q - p))
        if len(poly) < 3:
            return
        fx = _fixed([np.array(poly)])
        if fx:
            cv2.fillPoly(self._albedo, fx, _SKY_VALUE, cv2.LINE_AA, _SHIFT)
            cv2.fillPoly(self._light, fx, 255, cv2.LINE_AA, _SHIFT)

    def _truck_shadows(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                       cover: FloatArray | None = None) -> None:
        """The truck's shadow on the ground (in ``self._light``); none where ``cover`` hides it."""
        s = self.sun_w
        shade = round(255.0 * self._ambient)
        polys = []
        # wheels and posts are inside the chassis shadow or too thin to matter: the chassis,
        # cab and deck corners, all at once (elementwise, as per box)
        cw = truck.to_world(self._shadow_corners_t)
        ground = (cw[:, :2] - (cw[:, 2:3] / s[2]) * s[np.newaxis, :2]).astype(np.float32)
        hidden = [False] * (ground.shape[0] // 8)
        g3 = np.column_stack([ground.astype(np.float64), np.zeros(ground.shape[0])])
        pc = (g3 - w_t_c) @ c_R_w.T
        if bool((pc[:, 2] >= _NEAR_M).all()):
            # every corner's shadow in front of the camera: project them all once; the hull of
            # a box's shadow in the image is the image of its hull on the ground
            uvw = pc @ self.K.T
            uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
            if cover is not None:  # a box's shadow wholly under the deck's image is not drawn
                hidden = _bool_list(_inside_convex(cover, uv, _COVER_MARGIN_PX
                                                   ).reshape(-1, 8).all(axis=1))
                if all(hidden):
                    return
            uv32 = uv.astype(np.float32)
            np.clip(uv, -1e5, 1e5, out=uv)
            for k, hid in enumerate(hidden):
                if not hid:
                    idx = cv2.convexHull(uv32[8 * k:8 * k + 8], returnPoints=False).ravel()
                    polys.append(uv[8 * k + idx])
            _fill(self._light, polys, shade)
            return
        for i in range(0, ground.shape[0], 8):
            if hidden[i // 8]:
                continue
            hull = cv2.convexHull(ground[i:i + 8]).reshape(-1, 2).astype(np.float64)
            p = self._poly_px(np.column_stack([hull, np.zeros(hull.shape[0])]), c_R_w, w_t_c)
            if p is not None:
                polys.append(p)
        _fill(self._light, polys, shade)

    def _uav_shadow_on_deck(self, uav_p: FloatArray | None, truck: TruckState) -> bool:
        if uav_p is None:
            return False
        hgt = self.config.truck.deck.height_m
        if uav_p[2] <= hgt:
            return False
        s = self.sun_w
        q = np.asarray(uav_p, float) - ((uav_p[2] - hgt) / s[2]) * s
        qt = truck.to_truck(q)
        return self.config.truck.deck.contains_d(qt[0] - self.config.truck.deck_center_x_m,
                                                 qt[1], -0.3)

    def _deck_mask(self, cover: FloatArray) -> tuple[np.ndarray, int, int, int, int]:
        """The deck top's anti-aliased coverage (255 inside) over its bounding box, once a frame.

        Returns:
            ``(mask, x0, y0, x1, y1)``: ``mask`` is the (H, W) buffer, valid (and zero outside
            the deck) on ``[y0:y1, x0:x1]``, an empty box if the deck is not in the image.
        """
        box = self._deck_mask_box
        if box is None:
            w, h = self.width_px, self.height_px
            lo, hi = cover.min(axis=0), cover.max(axis=0)
            x0, y0 = max(0, math.floor(lo[0]) - 2), max(0, math.floor(lo[1]) - 2)
            x1, y1 = min(w, math.ceil(hi[0]) + 3), min(h, math.ceil(hi[1]) + 3)
            x1, y1 = max(x0, x1), max(y0, y1)
            roi = self._mask[y0:y1, x0:x1]
            roi.fill(0)
            if x1 > x0 and y1 > y0:
                _fill(roi, [cover - np.array([x0, y0])], 255)
            box = self._deck_mask_box = (x0, y0, x1, y1)
        return (self._mask, *box)

    def _uav_shadow_masked(self, uv: FloatArray, cover: FloatArray, shade: int,
                           on_deck: bool) -> bool:
        """The UAV's shadow on the deck from its parts' pixel vertices, clipped by image masks.

        The parts (:data:`_UAV_SHADOW_SPANS` of ``uv``, dst index coordinates) are filled as a
        union; unless they lie wholly on the deck (``on_deck``), that coverage is multiplied by
        the deck top's (``cover``, anti-aliased) and the light darkened toward ``shade`` by it,
        which is the clip of the parts to the deck's square done on pixels.

        Returns:
            True when drawn (always, except for degenerate input: then the caller clips).
        """
        fx = np.round(uv * _SCALE).astype(np.int32)  # already inset (see _uav_shadow)
        fixed = [fx[a:b].reshape(-1, 1, 2) for a, b in _UAV_SHADOW_SPANS]
        if on_deck:
            _fill_union(self._light, fixed, shade)
            return True
        w, h = self.width_px, self.height_px
        # the shadow's bounding box in the image: its coverage is zero beyond it
        (ux0, uy0), (ux1, uy1) = uv.min(axis=0).tolist(), uv.max(axis=0).tolist()
        x0, y0 = max(0, math.floor(ux0) - 2), max(0, math.floor(uy0) - 2)
        x1, y1 = min(w, math.ceil(ux1) + 3), min(h, math.ceil(uy1) + 3)
        if x1 <= x0 or y1 <= y0:
            return True  # not in the image
        shift = np.array([x0 << _SHIFT, y0 << _SHIFT], dtype=np.int32)
        m_shadow = np.zeros((y1 - y0, x1 - x0), np.uint8)
        _fill_union(m_shadow, [f - shift for f in fixed], 255)
        m_deck = np.zeros_like(m_shadow)
        _fill(m_deck, [cover - np.array([x0, y0])], 255)
        cov = cv2.multiply(m_shadow, m_deck, scale=1.0 / 255.0)
        roi = self._light[y0:y1, x0:x1]
        # light -> light - (light - shade) * coverage (no brightening where already darker)
        dark = cv2.multiply(cv2.subtract(roi, np.full_like(roi, shade)), cov, scale=1.0 / 255.0)
        cv2.subtract(roi, dark, dst=roi)
        return True

    def _uav_shadow(self, uav_p: FloatArray, yaw: float, plane_z: float, c_R_w: FloatArray,
                    w_t_c: FloatArray, truck: TruckState | None,
                    cover: FloatArray | None = None) -> None:
        """The UAV's shadow on the plane ``z = plane_z`` (the ground, or the deck: ``truck``).

        ``cover``: the deck top's pixel quad (see :meth:`_deck_cover_px`), for clipping the
        shadow to the deck in the image.
        """
        s = self.sun_w
        if uav_p[2] <= plane_z:
            return
        cy, sy = math.cos(yaw), math.sin(yaw)
        shade = round(255.0 * self._ambient)
        # the parts inset by the anti-aliased fill's bloat (0.65 px at the shadow's range)
        centre = np.asarray(uav_p, float) - ((uav_p[2] - plane_z) / s[2]) * s
        depth = float((c_R_w @ (centre - w_t_c))[2])
        inset_m = _AA_BLOAT_PX * max(depth, _NEAR_M) / self.camera.fx_px
        allp = _UAV_SHADOW_ALL + inset_m * _UAV_SHADOW_MITERS
        if truck is None:  # fast path on the ground: one batch projection, one fill
            xy = np.column_stack([cy * allp[:, 0] - sy * allp[:, 1],
                                  sy * allp[:, 0] + cy * allp[:, 1]]) + uav_p[:2]
            xy -= ((uav_p[2] - plane_z) / s[2]) * s[np.newaxis, :2]
            pc = (np.column_stack([xy, np.full(len(xy), plane_z)]) - w_t_c) @ c_R_w.T
            if (pc[:, 2] > _NEAR_M).all():
                uvw = pc @ self.K.T
                uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
                np.clip(uv, -1e5, 1e5, out=uv)
                fx = np.round(uv * _SCALE).astype(np.int32)
                _fill_union(self._light, [fx[a:b].reshape(-1, 1, 2)
                                          for a, b in _UAV_SHADOW_SPANS], shade)
                return
        polys = []
        if truck is not None:  # on the deck: every part at once, then clipped to the square
            xy = np.column_stack([cy * allp[:, 0] - sy * allp[:, 1],
                                  sy * allp[:, 0] + cy * allp[:, 1]])
            pts = np.column_stack([xy + uav_p[:2], np.full(len(xy), uav_p[2])])
            pts = pts - ((pts[:, 2:3] - plane_z) / s[2]) * s[np.newaxis, :]
            pt = truck.to_truck(pts)
            pt[:, 0] -= self.config.truck.deck_center_x_m
            hs = float(self._deck_square_f32[0, 0])
            pc = (pts - w_t_c) @ c_R_w.T
            a_xy = np.abs(pt[:, :2])
            inside = np.maximum(a_xy[:, 0], a_xy[:, 1]) < hs - 1e-3
            if bool((pc[:, 2] >= _NEAR_M).all()):
                uvw = pc @ self.K.T
                uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
                np.clip(uv, -1e5, 1e5, out=uv)
                if cover is not None and self._uav_shadow_masked(uv, cover, shade,
                                                                 bool(inside.all())):
                    return
                # parts wholly on the deck (the clip changes nothing): one projection, batched
                ins_part = inside.tolist()
                fixed = []
                for group in _UAV_SHADOW_GROUPS:
                    keep = [row for row in group if all(ins_part[j] for j in row)]
                    if keep:
                        fixed += [f for f in _fixed_quads(uv[np.array(keep)]) if f is not None]
                _fill_union(self._light, fixed, shade)
                spans = [(a, b) for a, b in _UAV_SHADOW_SPANS if not bool(np.all(inside[a:b]))]
            else:
                spans = list(_UAV_SHADOW_SPANS)
            pt32 = pt[:, :2].astype(np.float32)
            for a, b in spans:  # the parts crossing the deck's edge, clipped to its square
                if bool(np.any(np.all(pt[a:b, :2] > hs, axis=0))) or bool(
                        np.any(np.all(pt[a:b, :2] < -hs, axis=0))):
                    continue  # wholly off the deck
                area, inter = cv2.intersectConvexConvex(cv2.convexHull(pt32[a:b]),
                                                        self._deck_square_f32)
                if area <= 0 or inter is None:
                    continue
                ipts: FloatArray = inter.reshape(-1, 2).astype(np.float64)
                ipts[:, 0] += self.config.truck.deck_center_x_m
                p = self._poly_px(truck.to_world(
                    np.column_stack([ipts, np.full(len(ipts), plane_z)])), c_R_w, w_t_c)
                if p is not None:
                    polys.append(p)
            _fill(self._light, polys, shade)
            return
        for shape in _UAV_SHADOW_BODY:
            xy = np.column_stack([cy * shape[:, 0] - sy * shape[:, 1],
                                  sy * shape[:, 0] + cy * shape[:, 1]])
            pts = np.column_stack([xy + uav_p[:2], np.full(len(xy), uav_p[2])])
            pts = pts - ((pts[:, 2:3] - plane_z) / s[2]) * s[np.newaxis, :]
            p = self._poly_px(pts, c_R_w, w_t_c)
            if p is not None:
                polys.append(p)
        _fill(self._light, polys, shade)

    def _paint_order_for(self, truck: TruckState, w_t_c: FloatArray) -> list[int]:
        """Far-to-near box order for a camera at ``w_t_c``, memoised per side of every face.

        The memo keeps the order of the first camera position seen on each side of every box
        face (where boxes form a painter's cycle, the order depends on the distances at that
        position), so it is filled in frame order by :meth:`prepare` for every frame, drawn or
        not, as rendering every frame would fill it.
        """
        cam_t = truck.to_truck(w_t_c)
        # the order depends on the distance too (a memo per side only, filled far away, hid the
        # deck top under lower boxes seen from ahead close in): 0.25 m steps within 12 m
        dist = float(np.linalg.norm(cam_t))
        ring = round(4.0 * dist) if dist < 12.0 else 100 + int(4.0 * math.log2(dist))
        key = ((cam_t[self._bound_axes] > self._bound_values).tobytes(), ring)
        order = self._order_cache.get(key)
        if order is None:
            order = _paint_order(self.boxes, cam_t)
            if len(self._order_cache) < 4096:
                self._order_cache[key] = order
        return order

    def _draw_truck(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                    order: list[int], cover: FloatArray | None = None) -> FloatArray | None:
        """Draw the truck boxes in ``order``; returns the deck top's pixel polygon if drawn.

        Faces inside ``cover`` (see :meth:`_deck_cover_px`) are not drawn: the deck's top,
        drawn after them, overwrites them.
        """
        cam_t = truck.to_truck(w_t_c)
        ch, sh = math.cos(truck.heading_rad), math.sin(truck.heading_rad)
        ax = (ch, sh, 0.0), (-sh, ch, 0.0), (0.0, 0.0, 1.0)
        sw = self.sun_w
        amb = self._ambient
        lits = []
        for n in ax:
            d = n[0] * sw[0] + n[1] * sw[1] + n[2] * sw[2]
            lits.append((round(255.0 * (amb + (1.0 - amb) * max(0.0, -d))),
                         round(255.0 * (amb + (1.0 - amb) * max(0.0, d)))))
        # all corners at once: world -> camera -> pixels
        pc = (truck.to_world(self._corners_t) - w_t_c) @ c_R_w.T
        front = pc[:, 2] >= _NEAR_M
        uvw = pc @ self.K.T
        w, h = self.width_px, self.height_px
        nb = len(self.boxes)
        fr = front.reshape(nb, 8)
        all_fr = _bool_list(fr.all(axis=1))
        any_fr = _bool_list(fr.any(axis=1))
        hidden_corner: np.ndarray | None = None
        hidden_box: list[bool] = [False] * nb
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
            uvb = uv.reshape(nb, 8, 2)
            lo = uvb.min(axis=1)
            hi = uvb.max(axis=1)
            out_view = _bool_list((hi[:, 0] < -1) | (lo[:, 0] > w + 1)
                                  | (hi[:, 1] < -1) | (lo[:, 1] > h + 1))
            if cover is not None:  # corners the deck's top hides (it is drawn after them)
                hidden_corner = _inside_convex(cover, uv, _COVER_MARGIN_PX) & front
                hidden_box = _bool_list(hidden_corner.reshape(nb, 8).all(axis=1))
                hidden_box[self._deck_index] = False
        if all(all_fr):  # every corner in front of the camera: select the faces in one batch
            return self._draw_faces_batched(truck, c_R_w, w_t_c, order, uv, cam_t, lits,
                                            out_view, hidden_box, hidden_corner)
        return self._draw_faces_loop(truck, c_R_w, w_t_c, order, uv, cam_t, lits, all_fr,
                                     any_fr, out_view, hidden_box, hidden_corner)

    def _draw_faces_loop(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                         order: list[int], uv: FloatArray, cam_t: FloatArray,
                         lits: list[tuple[int, int]], all_fr: list[bool], any_fr: list[bool],
                         out_view: list[bool], hidden_box: list[bool],
                         hidden_corner: np.ndarray | None) -> FloatArray | None:
        """:meth:`_draw_truck`'s faces, box by box: also for boxes cut by the near plane.

        Arguments as :meth:`_draw_faces_batched`, with per box whether all (``all_fr``) and
        any (``any_fr``) of its corners lie in front of the camera.
        """
        w, h = self.width_px, self.height_px
        deck_poly: FloatArray | None = None
        cam = cam_t.tolist()
        hidden_face: list[bool] | None = None
        if hidden_corner is not None:  # per face (box-major, as self._faces), all at once
            hidden_face = _bool_list(hidden_corner[self._face_rows].all(axis=1))
        # visible faces in painter's order: (polygon, albedo, light, is the deck top)
        faces: list[tuple[FloatArray, int, int, bool]] = []
        for i in order:
            box = self.boxes[i]
            all_front = all_fr[i]
            if all_front:
                if out_view[i] or hidden_box[i]:
                    continue  # outside the view, or under the deck
            elif not any_fr[i]:
                continue
            for f, (axis, side, bound, rows, deck_top) in enumerate(self._faces[i]):
                if (cam[axis] > bound) != side:
                    continue  # back face
                if (hidden_face is not None and all_front and not deck_top
                        and hidden_face[6 * i + f]):
                    continue  # under the deck
                if all_front:
                    poly: FloatArray | None = uv[rows]
                else:
                    poly = self._poly_px(truck.to_world(self._corners_t[rows]), c_R_w, w_t_c)
                if poly is None:
                    continue
                faces.append((poly, box.albedo, lits[axis][side], deck_top))
        # faces that fall wholly outside the image draw nothing (an anti-aliased fill reaches
        # about one pixel beyond its polygon): skip them before any work
        if faces:
            m = _OFFSCREEN_MARGIN_PX
            counts = [f[0].shape[0] for f in faces]
            pts = np.vstack([f[0] for f in faces])
            starts = np.cumsum([0, *counts[:-1]])
            lo = np.minimum.reduceat(pts, starts, axis=0)
            hi = np.maximum.reduceat(pts, starts, axis=0)
            off_view = ((hi[:, 0] < -m) | (lo[:, 0] > w + m) | (hi[:, 1] < -m)
                        | (lo[:, 1] > h + m))
            off = off_view.tolist()
            faces = [f for f, o in zip(faces, off, strict=True) if not o]
        quads = [j for j, f in enumerate(faces) if not f[3] and f[0].shape[0] == 4]
        fixed: dict[int, np.ndarray | None] = {}
        if quads:
            stacked = np.stack([faces[j][0] for j in quads])
            fixed = dict(zip(quads, _fixed_quads(stacked) if len(quads) >= _BATCH_MIN_POLYS
                             else _fixed_each(stacked), strict=True))
        for j, (poly, albedo, lit, deck_top) in enumerate(faces):
            if deck_top:
                if self._draw_deck_top(truck, c_R_w, w_t_c, poly):
                    _fill(self._light, [poly], lit)
                    deck_poly = poly
                continue
            if j in fixed:
                fq = fixed[j]
                fx = [fq] if fq is not None else []
            else:
                fx = _fixed([poly])
            if fx:
                cv2.fillPoly(self._albedo, fx, albedo, cv2.LINE_AA, _SHIFT)
                cv2.fillPoly(self._light, fx, lit, cv2.LINE_AA, _SHIFT)
        return deck_poly

    def _draw_faces_batched(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                            order: list[int], uv: FloatArray, cam_t: FloatArray,
                            lits: list[tuple[int, int]], out_view: list[bool],
                            hidden_box: list[bool], hidden_corner: np.ndarray | None
                            ) -> FloatArray | None:
        """:meth:`_draw_truck`'s face selection and fills when every corner is in front.

        The same faces in the same order as its per-face loop (boxes in ``order``, each box's
        faces in :attr:`_faces` order; back faces, boxes outside the view or under the deck,
        faces under the deck and faces wholly off the image dropped), selected with array
        operations; the same polygons (rows of ``uv``) and fixed-point vertices, so the same
        pixels.

        Args:
            truck: Truck truth state.
            c_R_w: (3, 3) world to camera rotation.
            w_t_c: (3,) camera centre in ENU, metres.
            order: Far-to-near box order (see :meth:`_paint_order_for`).
            uv: (8 N, 2) every box corner in dst index coordinates.
            cam_t: (3,) camera centre in the truck frame, metres.
            lits: Per axis the light of its ``(lo, hi)`` faces.
            out_view: Per box whether it lies outside the view.
            hidden_box: Per box whether the deck's top hides it (False for the deck).
            hidden_corner: (8 N,) corners the deck's top hides, or None (no cover).

        Returns:
            The deck top's pixel polygon if drawn, else None.
        """
        if not order:
            return None
        ok = (cam_t[self._face_axis] > self._face_bound) == self._face_side  # front faces
        box_ok = ~(np.array(out_view) | np.array(hidden_box))
        ok &= box_ok[self._face_box]
        if hidden_corner is not None:
            ok &= ~(hidden_corner[self._face_rows].all(axis=1) & ~self._face_top)
        idx = (np.array(order, dtype=np.intp)[:, None] * 6 + np.arange(6)).ravel()
        sel = idx[ok[idx]]
        if sel.size == 0:
            return None
        polys = uv[self._face_rows[sel]]  # (K, 4, 2)
        lo, hi = polys.min(axis=1), polys.max(axis=1)
        m = _OFFSCREEN_MARGIN_PX
        w, h = self.width_px, self.height_px
        on = ~((hi[:, 0] < -m) | (lo[:, 0] > w + m) | (hi[:, 1] < -m) | (lo[:, 1] > h + m))
        sel, polys = sel[on], polys[on]
        top = self._face_top[sel]
        top_list = _bool_list(top)
        quads = polys[~top]
        fixed_iter = iter(_fixed_quads(quads) if len(quads) >= _BATCH_MIN_POLYS
                          else _fixed_each(quads))
        flat_lits = [v for pair in lits for v in pair]
        deck_poly: FloatArray | None = None
        for k, (f, is_top) in enumerate(zip(sel.tolist(), top_list, strict=True)):
            lit = flat_lits[self._face_lit_index[f]]
            if is_top:
                poly = polys[k]
                if self._draw_deck_top(truck, c_R_w, w_t_c, poly):
                    _fill(self._light, [poly], lit)
                    deck_poly = poly
                continue
            fq = next(fixed_iter)
            if fq is not None:
                cv2.fillPoly(self._albedo, [fq], self._face_albedo[f], cv2.LINE_AA, _SHIFT)
                cv2.fillPoly(self._light, [fq], lit, cv2.LINE_AA, _SHIFT)
        return deck_poly

    def _draw_deck_top(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                       poly: FloatArray) -> bool:
        w, h = self.width_px, self.height_px
        pts = poly
        x0 = max(0, math.floor(pts[:, 0].min()) - 1)
        y0 = max(0, math.floor(pts[:, 1].min()) - 1)
        x1 = min(w, math.ceil(pts[:, 0].max()) + 2)
        y1 = min(h, math.ceil(pts[:, 1].max()) + 2)
        if x1 <= x0 or y1 <= y0:
            return False
        cfg = self.config.truck
        w_R_d = truck.w_R_t()
        w_t_d = truck.to_world(np.array([cfg.deck_center_x_m, 0.0, cfg.deck.height_m]))
        H = self._T_half @ self._plane_homography(c_R_w, w_t_c, w_R_d, w_t_d)
        T_roi = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        M = T_roi @ H @ self._A_deck
        roi_w, roi_h = x1 - x0, y1 - y0
        roi = self._albedo[y0:y1, x0:x1]
        if poly.shape[0] == 4:
            # one warp composites the texture over what is drawn: with a transparent border,
            # OpenCV's bilinear sampling takes the destination's own pixel for the samples that
            # fall off the texture, i.e. ``dst * (1 - coverage) + texture``, the premultiplied
            # compositing with the deck edge's coverage at 50 % exactly on the edge
            self._warp_deck_pieces(H, M, x0, y0, x1, y1)
            return True
        # clipped by the near plane: the texture and its coverage warped with a zero border,
        # the mirrored samples behind the camera dropped by the polygon's mask
        tex = cv2.warpPerspective(self.deck_texture, M, (roi_w, roi_h), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        alpha = cv2.warpPerspective(self._deck_ones, M, (roi_w, roi_h), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        mask = np.zeros((roi_h, roi_w), np.uint8)
        _fill(mask, [poly - np.array([x0, y0])], 255)
        cv2.multiply(alpha, mask, dst=alpha, scale=1.0 / 255.0)
        cv2.multiply(roi, cv2.bitwise_not(alpha), dst=roi, scale=1.0 / 255.0)
        cv2.add(roi, tex, dst=roi)
        return True

    def _warp_deck_pieces(self, H: FloatArray, M: FloatArray, x0: int, y0: int, x1: int,
                          y1: int) -> None:
        """The deck texture's transparent-border warp into ``albedo[y0:y1, x0:x1]``, in pieces.

        Where every bilinear sample falls on the texture the border mode changes nothing, and
        OpenCV's non-transparent path is about 1.5x faster: for a large deck image (at least
        :data:`_DECK_SPLIT_MIN_PX`, else one warp), in each band of rows the pixels
        well inside the deck's image (the square :attr:`_deck_inner_h`, inset by a texel) are
        warped with ``BORDER_REPLICATE``, the rest with the transparent border. Each piece
        warps with the homography translated to its origin (the same up to the last bits).

        Args:
            H: (3, 3) deck plane ``(x, y, 1)`` -> dst index coordinates.
            M: (3, 3) texture index -> ROI index coordinates (the ROI's origin at ``(x0, y0)``).
            x0: The ROI's first column, dst index coordinates.
            y0: Its first row.
            x1: One past its last column.
            y1: One past its last row.
        """
        tex, alb = self.deck_texture, self._albedo
        inner = (H @ self._deck_inner_h).T
        if (x1 - x0) * (y1 - y0) < _DECK_SPLIT_MIN_PX or not bool((inner[:, 2] > 0.0).all()):
            cv2.warpPerspective(tex, M, (x1 - x0, y1 - y0), dst=alb[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
            return
        inner_px = inner[:, :2] / inner[:, 2:3]
        transparent, replicate = cv2.BORDER_TRANSPARENT, cv2.BORDER_REPLICATE
        for ya, yb, xa, xb in _inner_bands(inner_px, x0, y0, x1, y1, _DECK_BAND_PX, 1.0,
                                           _MIN_PIECE_PX, _DECK_MERGE_WASTE_PX):
            if xa == xb:
                pieces: tuple[tuple[int, int, int], ...] = ((x0, x1, transparent),)
            else:
                pieces = ((x0, xa, transparent), (xa, xb, replicate), (xb, x1, transparent))
            for pa, pb, border in pieces:
                if pb <= pa:
                    continue
                Mp = M if pa == x0 and ya == y0 else np.array(
                    [[1.0, 0.0, x0 - pa], [0.0, 1.0, y0 - ya], [0.0, 0.0, 1.0]]) @ M
                cv2.warpPerspective(tex, Mp, (pb - pa, yb - ya), dst=alb[ya:yb, pa:pb],
                                    flags=cv2.INTER_LINEAR, borderMode=border)

    def _glare(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
               out: np.ndarray, cover: FloatArray | None = None) -> None:
        """Specular sun reflection on the deck (Gaussian spot, saturating).

        ``cover``: the deck top's pixel quad if known (see :meth:`_deck_cover_px`).
        """
        cfg = self.config.truck
        hgt = cfg.deck.height_m
        s = self.sun_w
        if w_t_c[2] <= hgt:
            return
        tpar = (w_t_c[2] - hgt) / s[2]
        p = np.array([w_t_c[0] + tpar * s[0], w_t_c[1] + tpar * s[1], hgt])
        pt = truck.to_truck(p)
        rad = self.config.imaging.glare_radius_m
        if not cfg.deck.contains_d(pt[0] - cfg.deck_center_x_m, pt[1], -2.0 * rad):
            return
        pc = c_R_w @ (p - w_t_c)
        if pc[2] < _NEAR_M:
            return
        uv = self.K @ pc
        u, v = uv[0] / uv[2] - 0.5, uv[1] / uv[2] - 0.5
        sig = max(1.0, rad * self.camera.fx_px / pc[2])
        r = int(3 * sig) + 1
        w, h = self.width_px, self.height_px
        x0, x1 = max(0, int(u) - r), min(w, int(u) + r + 1)
        y0, y1 = max(0, int(v) - r), min(h, int(v) + r + 1)
        if x1 <= x0 or y1 <= y0:
            return
        # Gaussian spot: the precomputed template (3 sigma wide) resized and placed
        size = 2 * r + 1
        spot = self._glare_spots.get(size)
        if spot is None:  # the resized template, memoised per size (a pure function of it)
            spot = cv2.resize(self._glare_template, (size, size), interpolation=cv2.INTER_LINEAR)
            if len(self._glare_spots) >= 8:
                self._glare_spots.pop(next(iter(self._glare_spots)))
            self._glare_spots[size] = spot
        sx0, sy0 = x0 - (int(u) - r), y0 - (int(v) - r)
        if cover is not None:
            box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64) - 0.5
            if bool(_inside_convex(cover, box, _COVER_MARGIN_PX).all()):
                roi = out[y0:y1, x0:x1]  # the spot's square lies on the deck: no mask needed
                cv2.add(roi, spot[sy0:sy0 + (y1 - y0), sx0:sx0 + (x1 - x0)], dst=roi)
                return
            poly = cover
        else:
            wall = cfg.deck.corners_d_m() + np.array([cfg.deck_center_x_m, 0.0, hgt])
            clipped = self._poly_px(truck.to_world(wall), c_R_w, w_t_c)
            if clipped is None:
                return
            poly = clipped
            self._deck_mask_box = None  # (a polygon clipped by the near plane: not cached)
        # only on the deck: its coverage as a mask (zero outside its bounding box)
        mask, mx0, my0, mx1, my1 = self._deck_mask(poly)
        if cover is None:
            self._deck_mask_box = None
        ox0, oy0 = x0, y0
        x0, y0, x1, y1 = max(x0, mx0), max(y0, my0), min(x1, mx1), min(y1, my1)
        if x1 <= x0 or y1 <= y0:
            return
        sx0, sy0 = sx0 + x0 - ox0, sy0 + y0 - oy0
        blob = spot[sy0:sy0 + (y1 - y0), sx0:sx0 + (x1 - x0)]
        roi = out[y0:y1, x0:x1]
        add = cv2.multiply(blob, mask[y0:y1, x0:x1], scale=1.0 / 255.0)
        cv2.add(roi, add, dst=roi)

    def _blur(self, img: np.ndarray, blur_px: tuple[float, float]) -> np.ndarray:
        du, dv = blur_px
        ln = math.hypot(du, dv)
        k = int(min(31.0, math.ceil(ln))) | 1
        kern = np.zeros((k, k), np.float32)
        c = k // 2
        ex, ey = du / ln, dv / ln
        n = max(2, math.ceil(min(ln, 31.0) * 2))
        for i in range(n):
            f = (i / (n - 1) - 0.5) * min(ln, 31.0)
            x, y = c + f * ex, c + f * ey
            ix, iy = round(x), round(y)
            if 0 <= ix < k and 0 <= iy < k:
                kern[iy, ix] += 1.0
        kern /= kern.sum()
        return np.asarray(cv2.filter2D(img, -1, kern, borderType=cv2.BORDER_REPLICATE))


#: Pixels this far inside the deck's image count as hidden by it (its edge is anti-aliased
#: over about one pixel), pixels.
_COVER_MARGIN_PX = 2.0
#: Height of the row bands the ground is warped in around the deck, pixels.
_BAND_PX = 20
#: Narrower uncovered pieces are widened to the band (fewer, larger warps), pixels.
_MIN_PIECE_PX = 24
#: Bands are merged while a merge warps at most this many more pixels (a warp call costs about
#: as much as warping 3000 pixels; a merge saves two), pixels.
_MERGE_WASTE_PX = 6000
#: The same for the deck's warp: rows per band, and pixels warped by the slower transparent path
#: instead of the faster one a merge may cost.
_DECK_BAND_PX = 30
#: Smaller deck images are warped whole with the transparent border (the pieces' overhead
#: outweighs the faster path's gain below about this many pixels, measured), pixels.
_DECK_SPLIT_MIN_PX = 150_000
_DECK_MERGE_WASTE_PX = 8000


def _bool_list(a: np.ndarray | np.bool_) -> list[bool]:
    """A 1-D bool array as a list of Python bools (``tolist``, typed)."""
    return cast(list[bool], np.asarray(a).tolist())


def _inside_convex(poly: FloatArray, pts: FloatArray, margin: float) -> np.ndarray:
    """(M,) bool: points (M, 2) at least ``margin`` inside a convex polygon (N, 2), any winding."""
    a = poly
    b = poly[_cyclic(poly.shape[0])[0]]
    e = b - a
    ln = np.hypot(e[:, 0], e[:, 1])
    area2 = float((a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]).sum())
    if not (ln > 1e-9).all() or abs(area2) < 1e-9:
        return np.zeros(pts.shape[0], dtype=bool)
    sgn = 1.0 if area2 > 0 else -1.0
    # signed distance of each point to each edge's line, positive inside
    d = sgn * (e[None, :, 0] * (pts[:, None, 1] - a[None, :, 1])
               - e[None, :, 1] * (pts[:, None, 0] - a[None, :, 0])) / ln[None, :]
    out: np.ndarray = (d >= margin).all(axis=1)
    return out


def _row_span(poly: FloatArray | list[list[float]], y: float) -> tuple[float, float]:
    """``(x_min, x_max)`` of a convex polygon (N, 2) on the row ``y`` (empty: min > max)."""
    lo, hi = math.inf, -math.inf
    pts = poly.tolist() if isinstance(poly, np.ndarray) else poly
    xb, yb = pts[-1]
    for xa, ya in pts:  # edges (previous vertex, this vertex)
        if (ya - y) * (yb - y) <= 0.0 and ya != yb:
            x = xa + (y - ya) * (xb - xa) / (yb - ya)
            if x < lo:
                lo = x
            if x > hi:
                hi = x
        xb, yb = xa, ya
    return lo, hi


def _inner_bands(quad: FloatArray, x0: int, y0: int, x1: int, y1: int, band_px: int,
                 margin_px: float, min_width_px: int, max_waste_px: int
                 ) -> list[tuple[int, int, int, int]]:
    """Row bands of the rectangle ``[x0, x1) x [y0, y1)`` with their columns inside ``quad``.

    ``quad`` is convex, in dst index coordinates (pixel ``(i, j)``'s centre at ``(i, j)``). The
    rows are cut into bands of ``band_px``; in each, the columns ``[xa, xb)`` whose pixel
    centres lie at least ``margin_px`` inside ``quad`` on every row of the band (a convex
    polygon's row span over a band is the intersection of its spans on the band's first and
    last rows; taken ``margin_px`` beyond them and shrunk by it, the square of half-side
    ``margin_px`` around each such centre lies inside). Spans narrower than ``min_width_px`` are
    none (``xa == xb``). Consecutive bands are merged while the merged band's span (the
    intersection of theirs) leaves out at most ``max_waste_px`` more pixels per merge (fewer,
    larger pieces for the callers' warps); bands without a span merge with each other.

    Returns:
        ``(ya, yb, xa, xb)`` per merged band, top to bottom; ``xa == xb`` where none.
    """
    m = margin_px
    starts = np.arange(y0, y1, band_px)
    ends = np.minimum(starts + band_px, y1)
    lo2, hi2 = _row_spans(quad, np.concatenate([starts - m, ends - 1 + m]))
    k = starts.shape[0]
    lo = np.maximum(lo2[:k], lo2[k:]) + m
    hi = np.minimum(hi2[:k], hi2[k:]) - m
    ok = hi - lo >= min_width_px
    with np.errstate(invalid="ignore"):
        xa_f = np.maximum(np.ceil(np.where(ok, lo, 0.0)), x0)
        xb_f = np.minimum(np.floor(np.where(ok, hi, 0.0)) + 1, x1)
    ok &= xb_f - xa_f >= min_width_px
    out: list[tuple[int, int, int, int]] = []
    for ya, yb, xa, xb, good in zip(starts.tolist(), ends.tolist(), xa_f.astype(int).tolist(),
                                    xb_f.astype(int).tolist(), ok.tolist(), strict=True):
        if not good:
            xa = xb = 0
        if out:
            pa, pb, pxa, pxb = out[-1]
            if xa == xb and pxa == pxb:
                out[-1] = (pa, yb, 0, 0)
                continue
            if xa != xb and pxa != pxb:
                gxa, gxb = max(pxa, xa), min(pxb, xb)
                if gxb - gxa >= min_width_px:
                    waste = ((gxa - pxa + pxb - gxb) * (pb - pa)
                             + (gxa - xa + xb - gxb) * (yb - ya))
                    if waste <= max_waste_px:
                        out[-1] = (pa, yb, gxa, gxb)
                        continue
        out.append((ya, yb, xa, xb))
    return out


def _row_spans(poly: FloatArray, ys: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """:func:`_row_span` on many rows ``ys`` (R,) at once: ``(x_min, x_max)``, each (R,)."""
    xa, ya = poly[:, 0], poly[:, 1]
    nxt = _cyclic(poly.shape[0])[0]
    xb, yb = xa[nxt], ya[nxt]
    y = np.asarray(ys, dtype=np.float64)[:, None]
    cross = ((ya - y) * (yb - y) <= 0.0) & (ya != yb)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = xa + (y - ya) * (xb - xa) / (yb - ya)
    lo: FloatArray = np.where(cross, x, np.inf).min(axis=1)
    hi: FloatArray = np.where(cross, x, -np.inf).max(axis=1)
    return lo, hi


def _uncovered_pieces(cover: FloatArray, w: int, h: int) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(x0, y0, x1, y1)`` covering every pixel not well inside a convex ``cover``.

    ``cover`` is in dst index coordinates (pixel ``(i, j)``'s centre at ``(i, j)``). A pixel is
    left out only if the points :data:`_COVER_MARGIN_PX` around its centre lie inside ``cover``
    (see :func:`_inner_bands`, with the bands :data:`_BAND_PX` high, merged while that saves
    warps). The rectangles do not overlap.
    """
    out: list[tuple[int, int, int, int]] = []
    for ya, yb, xa, xb in _inner_bands(cover, 0, 0, w, h, _BAND_PX, _COVER_MARGIN_PX,
                                       _MIN_PIECE_PX, _MERGE_WASTE_PX):
        if xa == xb:
            out.append((0, ya, w, yb))
            continue
        if xa > 0:
            out.append((0, ya, xa, yb))
        if xb < w:
            out.append((xb, ya, w, yb))
    return out


# corner indices of each box face, bits (x, y, z) = (1, 2, 4); faces ordered as a loop
_FACE_IDX: tuple[tuple[tuple[int, int, int, int], tuple[int, int, int, int]], ...] = (
    ((0, 2, 6, 4), (1, 3, 7, 5)),  # x = lo, x = hi
    ((0, 1, 5, 4), (2, 3, 7, 6)),  # y = lo, y = hi
    ((0, 1, 3, 2), (4, 5, 7, 6)),  # z = lo, z = hi
)


#: A face whose polygon lies this far outside the image on one side draws nothing, pixels.
_OFFSCREEN_MARGIN_PX = 3.0

_Face = tuple[int, bool, float, "np.ndarray", bool]


def _box_faces(boxes: tuple[Box, ...]) -> tuple[tuple[_Face, ...], ...]:
    """Per box its six faces: ``(axis, side, plane coordinate, corner rows, is the deck top)``.

    ``corner rows`` index the stacked corners of all boxes (8 per box), in face-loop order.
    """
    out = []
    for i, box in enumerate(boxes):
        faces = []
        for axis in range(3):
            for side in (0, 1):
                bound = box.hi_t_m[axis] if side else box.lo_t_m[axis]
                rows = 8 * i + np.array(_FACE_IDX[axis][side])
                faces.append((axis, bool(side), float(bound), rows,
                              box.name == "deck" and axis == 2 and side == 1))
        out.append(tuple(faces))
    return tuple(out)


def _paint_order(boxes: tuple[Box, ...], cam_t: FloatArray) -> list[int]:
    """Far-to-near drawing order: topological sort of the pairwise separating-plane order.

    Ties and (impossible for disjoint boxes, but guarded) cycles fall back to the farthest box
    by centre distance.
    """
    n = len(boxes)
    before: list[set[int]] = [set() for _ in range(n)]  # before[j]: boxes drawn before j
    for i in range(n):
        for j in range(i + 1, n):
            o = _box_order(boxes[i], boxes[j], cam_t)
            if o < 0:
                before[j].add(i)
            elif o > 0:
                before[i].add(j)
    dist = [float(np.sum((0.5 * (np.array(b.lo_t_m) + np.array(b.hi_t_m)) - cam_t) ** 2))
            for b in boxes]
    done: list[int] = []
    left = set(range(n))
    while left:
        ready = [i for i in left if not (before[i] & left)]
        pick = max(ready or left, key=lambda i: dist[i])
        done.append(pick)
        left.discard(pick)
    return done


def _box_order(a: Box, b: Box, cam_t: FloatArray) -> int:
    """-1 if ``a`` must be drawn before ``b`` (``a`` is farther), +1 if after, 0 if unordered."""
    for k in range(3):
        if a.hi_t_m[k] <= b.lo_t_m[k] + 1e-9:  # a below b along k
            return -1 if cam_t[k] > a.hi_t_m[k] else 1
        if b.hi_t_m[k] <= a.lo_t_m[k] + 1e-9:
            return 1 if cam_t[k] > b.hi_t_m[k] else -1
    ca = 0.5 * (np.array(a.lo_t_m) + np.array(a.hi_t_m))
    cb = 0.5 * (np.array(b.lo_t_m) + np.array(b.hi_t_m))
    da, db = float(np.sum((ca - cam_t) ** 2)), float(np.sum((cb - cam_t) ** 2))
    return -1 if da > db else (1 if da < db else 0)
