"""Shadows cast along the sun: the truck's on the ground, the UAV's on the ground or the deck.

:class:`ShadowPainter` darkens a :class:`deckland.sim.raster.FrameCanvas`'s light to the
ambient level inside each shadow (anti-aliased fills): the truck's boxes' shadows on the ground
(the convex hull of each box's corners projected along the sun), and the UAV's silhouette (body
plate, four propeller discs, the arms) on the ground or, clipped to the deck's square, on the
deck.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from deckland._validate import FloatArray
from deckland.sim import raster
from deckland.sim.config import SimConfig
from deckland.sim.truck import Box, TruckState

__all__ = ["ShadowPainter"]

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
#: inset by :data:`deckland.sim.raster.AA_BLOAT_PX` (converted to metres at the shadow's range)
#: before filling.
_UAV_SHADOW_MITERS: FloatArray = _inset_miters(_UAV_SHADOW_BODY)

#: Index arrays (K, N) of the shadow's parts with N vertices each, for batched fills.
_UAV_SHADOW_GROUPS: tuple[np.ndarray, ...] = tuple(
    np.array([list(range(a, b)) for a, b in _UAV_SHADOW_SPANS if b - a == n])
    for n in sorted({b - a for a, b in _UAV_SHADOW_SPANS})
)


class ShadowPainter:
    """Draws the truck's and the UAV's shadows into a frame canvas's light.

    Args:
        config: Simulator configuration (the truck's deck).
        canvas: The frame's buffers and projection.
        boxes: The truck's boxes (the chassis, cab and deck cast the shadow).
    """

    def __init__(self, config: SimConfig, canvas: raster.FrameCanvas,
                 boxes: tuple[Box, ...]) -> None:
        self.config = config
        self.canvas = canvas
        self._shadow_corners_t = np.vstack([b.corners() for b in boxes
                                            if b.name in ("chassis", "cab", "deck")])
        hs = 0.5 * config.truck.deck.side_m
        self._deck_square_f32 = np.array([[hs, hs], [-hs, hs], [-hs, -hs], [hs, -hs]],
                                         np.float32)

    def truck_shadows(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                      cover: FloatArray | None = None) -> None:
        """The truck's shadow on the ground (in the light); none where ``cover`` hides it."""
        s = self.canvas.sun_w
        shade = round(255.0 * self.canvas.ambient)
        polys = []
        # wheels and posts are inside the chassis shadow or too thin to matter: the chassis,
        # cab and deck corners, all at once (elementwise, as per box)
        cw = truck.to_world(self._shadow_corners_t)
        ground = (cw[:, :2] - (cw[:, 2:3] / s[2]) * s[np.newaxis, :2]).astype(np.float32)
        hidden = [False] * (ground.shape[0] // 8)
        g3 = np.column_stack([ground.astype(np.float64), np.zeros(ground.shape[0])])
        pc = (g3 - w_t_c) @ c_R_w.T
        if bool((pc[:, 2] >= raster.NEAR_M).all()):
            # every corner's shadow in front of the camera: project them all once; the hull of
            # a box's shadow in the image is the image of its hull on the ground
            uvw = pc @ self.canvas.K.T
            uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
            if cover is not None:  # a box's shadow wholly under the deck's image is not drawn
                hidden = raster.bool_list(raster.inside_convex(cover, uv, raster.COVER_MARGIN_PX
                                                   ).reshape(-1, 8).all(axis=1))
                if all(hidden):
                    return
            uv32 = uv.astype(np.float32)
            np.clip(uv, -1e5, 1e5, out=uv)  # (the hull from the unclipped points)
            for k, hid in enumerate(hidden):
                if not hid:
                    idx = cv2.convexHull(uv32[8 * k:8 * k + 8], returnPoints=False).ravel()
                    polys.append(uv[8 * k + idx])
            raster.fill(self.canvas.light, polys, shade)
            return
        for i in range(0, ground.shape[0], 8):
            if hidden[i // 8]:
                continue
            hull = cv2.convexHull(ground[i:i + 8]).reshape(-1, 2).astype(np.float64)
            p = self.canvas.poly_px(np.column_stack([hull, np.zeros(hull.shape[0])]), c_R_w, w_t_c)
            if p is not None:
                polys.append(p)
        raster.fill(self.canvas.light, polys, shade)

    def uav_shadow_on_deck(self, uav_p: FloatArray | None, truck: TruckState) -> bool:
        """Whether the UAV at ``uav_p`` casts its shadow on the deck (its centre on it)."""
        if uav_p is None:
            return False
        hgt = self.config.truck.deck.height_m
        if uav_p[2] <= hgt:
            return False
        s = self.canvas.sun_w
        q = np.asarray(uav_p, float) - ((uav_p[2] - hgt) / s[2]) * s
        qt = truck.to_truck(q)
        return self.config.truck.deck.contains_d(qt[0] - self.config.truck.deck_center_x_m,
                                                 qt[1], -0.3)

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
        fx = np.round(uv * raster.SCALE).astype(np.int32)  # already inset (see _uav_shadow)
        fixed = [fx[a:b].reshape(-1, 1, 2) for a, b in _UAV_SHADOW_SPANS]
        if on_deck:
            raster.fill_union(self.canvas.light, fixed, shade)
            return True
        w, h = self.canvas.width_px, self.canvas.height_px
        # the shadow's bounding box in the image: its coverage is zero beyond it
        (ux0, uy0), (ux1, uy1) = uv.min(axis=0).tolist(), uv.max(axis=0).tolist()
        x0, y0 = max(0, math.floor(ux0) - 2), max(0, math.floor(uy0) - 2)
        x1, y1 = min(w, math.ceil(ux1) + 3), min(h, math.ceil(uy1) + 3)
        if x1 <= x0 or y1 <= y0:
            return True  # not in the image
        shift = np.array([x0 << raster.SHIFT, y0 << raster.SHIFT], dtype=np.int32)
        m_shadow = np.zeros((y1 - y0, x1 - x0), np.uint8)
        raster.fill_union(m_shadow, [f - shift for f in fixed], 255)
        m_deck = np.zeros_like(m_shadow)
        raster.fill(m_deck, [cover - np.array([x0, y0])], 255)
        cov = cv2.multiply(m_shadow, m_deck, scale=1.0 / 255.0)
        roi = self.canvas.light[y0:y1, x0:x1]
        # light -> light - (light - shade) * coverage (no brightening where already darker)
        dark = cv2.multiply(cv2.subtract(roi, np.full_like(roi, shade)), cov, scale=1.0 / 255.0)
        cv2.subtract(roi, dark, dst=roi)
        return True

    def uav_shadow(self, uav_p: FloatArray, yaw: float, plane_z: float, c_R_w: FloatArray,
                   w_t_c: FloatArray, truck: TruckState | None,
                   cover: FloatArray | None = None) -> None:
        """The UAV's shadow on the plane ``z = plane_z`` (the ground, or the deck: ``truck``).

        ``cover``: the deck top's pixel quad (see
        :meth:`deckland.sim.render.Renderer._deck_cover_px`), for clipping the shadow to the deck
        in the image.
        """
        s = self.canvas.sun_w
        if uav_p[2] <= plane_z:
            return
        cy, sy = math.cos(yaw), math.sin(yaw)
        shade = round(255.0 * self.canvas.ambient)
        # the parts inset by the anti-aliased fill's bloat (0.65 px at the shadow's range)
        centre = np.asarray(uav_p, float) - ((uav_p[2] - plane_z) / s[2]) * s
        depth = float((c_R_w @ (centre - w_t_c))[2])
        inset_m = raster.AA_BLOAT_PX * max(depth, raster.NEAR_M) / self.canvas.camera.fx_px
        allp = _UAV_SHADOW_ALL + inset_m * _UAV_SHADOW_MITERS
        if truck is None:  # fast path on the ground: one batch projection, one fill
            xy = np.column_stack([cy * allp[:, 0] - sy * allp[:, 1],
                                  sy * allp[:, 0] + cy * allp[:, 1]]) + uav_p[:2]
            xy -= ((uav_p[2] - plane_z) / s[2]) * s[np.newaxis, :2]
            pc = (np.column_stack([xy, np.full(len(xy), plane_z)]) - w_t_c) @ c_R_w.T
            if (pc[:, 2] > raster.NEAR_M).all():
                uv = self.canvas.pixels_px(pc)
                fx = np.round(uv * raster.SCALE).astype(np.int32)
                raster.fill_union(self.canvas.light, [fx[a:b].reshape(-1, 1, 2)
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
            if bool((pc[:, 2] >= raster.NEAR_M).all()):
                uv = self.canvas.pixels_px(pc)
                if cover is not None and self._uav_shadow_masked(uv, cover, shade,
                                                                 bool(inside.all())):
                    return
                # parts wholly on the deck (the clip changes nothing): one projection, batched
                ins_part = inside.tolist()
                fixed = []
                for group in _UAV_SHADOW_GROUPS:
                    keep = [row for row in group if all(ins_part[j] for j in row)]
                    if keep:
                        fixed += [f for f in raster.fixed_quads(uv[np.array(keep)])
                                  if f is not None]
                raster.fill_union(self.canvas.light, fixed, shade)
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
                p = self.canvas.poly_px(truck.to_world(
                    np.column_stack([ipts, np.full(len(ipts), plane_z)])), c_R_w, w_t_c)
                if p is not None:
                    polys.append(p)
            raster.fill(self.canvas.light, polys, shade)
            return
        for shape in _UAV_SHADOW_BODY:
            xy = np.column_stack([cy * shape[:, 0] - sy * shape[:, 1],
                                  sy * shape[:, 0] + cy * shape[:, 1]])
            pts = np.column_stack([xy + uav_p[:2], np.full(len(xy), uav_p[2])])
            pts = pts - ((pts[:, 2:3] - plane_z) / s[2]) * s[np.newaxis, :]
            p = self.canvas.poly_px(pts, c_R_w, w_t_c)
            if p is not None:
                polys.append(p)
        raster.fill(self.canvas.light, polys, shade)
