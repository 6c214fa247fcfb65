"""The truck's body as flat-shaded boxes in painter's order, and the deck's textured top.

:class:`TruckPainter` draws into a :class:`deckland.sim.raster.FrameCanvas`: each visible box
face is one anti-aliased fill of the albedo and the light (Lambert shading per face normal), the
boxes far to near in a separating-axis order (exact for the disjoint boxes of
:func:`deckland.sim.truck.truck_boxes`), memoised per side of every face
(:meth:`TruckPainter.paint_order`). The deck's top is the deck texture warped by the deck plane's
homography; a transparent border composites it over what is drawn with its edge's coverage in
the same pass. Faces the deck's image hides (``cover``, :meth:`deckland.sim.render.Renderer`'s
deck cover) are not drawn; the pixels are the same.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from deckland._validate import FloatArray
from deckland.sim import raster
from deckland.sim.config import SimConfig
from deckland.sim.deck import deck_texture, texture_px_to_deck_m
from deckland.sim.truck import Box, TruckState, truck_boxes

__all__ = ["DECK_PX_PER_M", "TruckPainter"]

#: Deck texture resolution, pixels per metre (1.5 m deck -> 600 px: sharper than the camera
#: needs above 1 m range).
DECK_PX_PER_M = 400.0
#: The same for the deck's warp: rows per band, and pixels warped by the slower transparent path
#: instead of the faster one a merge may cost.
_DECK_BAND_PX = 30
#: Smaller deck images are warped whole with the transparent border (the pieces' overhead
#: outweighs the faster path's gain below about this many pixels, measured), pixels.
_DECK_SPLIT_MIN_PX = 150_000
_DECK_MERGE_WASTE_PX = 8000


class TruckPainter:
    """Draws the truck's boxes and the deck's top into a frame canvas.

    Args:
        config: Simulator configuration (the truck's boxes and deck).
        canvas: The frame's buffers and projection.
    """

    def __init__(self, config: SimConfig, canvas: raster.FrameCanvas) -> None:
        self.config = config
        self.canvas = canvas
        geo = config.truck.deck
        self.deck_texture = deck_texture(geo, DECK_PX_PER_M, white=250, black=30)
        self._A_deck = texture_px_to_deck_m(geo, DECK_PX_PER_M)
        self._deck_ones = np.full_like(self.deck_texture, 255)
        # the deck square inset by one texel (3, 4) homogeneous: inside it, every bilinear
        # sample of the texture falls on it (texel centres run from -h + s/2 to h - s/2)
        hin = 0.5 * geo.side_m - geo.side_m / self.deck_texture.shape[1]
        self._deck_inner_h = np.array([[hin, -hin, -hin, hin], [hin, hin, -hin, -hin],
                                       [1.0, 1.0, 1.0, 1.0]])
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

    def paint_order(self, truck: TruckState, w_t_c: FloatArray) -> list[int]:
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

    def draw(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
             order: list[int], cover: FloatArray | None = None) -> FloatArray | None:
        """Draw the truck boxes in ``order``; returns the deck top's pixel polygon if drawn.

        Faces inside ``cover`` (see :meth:`deckland.sim.render.Renderer._deck_cover_px`) are
        not drawn: the deck's top, drawn after them, overwrites them.
        """
        cam_t = truck.to_truck(w_t_c)
        ch, sh = math.cos(truck.heading_rad), math.sin(truck.heading_rad)
        ax = (ch, sh, 0.0), (-sh, ch, 0.0), (0.0, 0.0, 1.0)
        sw = self.canvas.sun_w
        amb = self.canvas.ambient
        lits = []
        for n in ax:
            d = n[0] * sw[0] + n[1] * sw[1] + n[2] * sw[2]
            lits.append((round(255.0 * (amb + (1.0 - amb) * max(0.0, -d))),
                         round(255.0 * (amb + (1.0 - amb) * max(0.0, d)))))
        # all corners at once: world -> camera -> pixels
        pc = (truck.to_world(self._corners_t) - w_t_c) @ c_R_w.T
        front = pc[:, 2] >= raster.NEAR_M
        uvw = pc @ self.canvas.K.T
        w, h = self.canvas.width_px, self.canvas.height_px
        nb = len(self.boxes)
        fr = front.reshape(nb, 8)
        all_fr = raster.bool_list(fr.all(axis=1))
        any_fr = raster.bool_list(fr.any(axis=1))
        hidden_corner: np.ndarray | None = None
        hidden_box: list[bool] = [False] * nb
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = uvw[:, :2] / uvw[:, 2:3] - 0.5
            uvb = uv.reshape(nb, 8, 2)
            lo = uvb.min(axis=1)
            hi = uvb.max(axis=1)
            out_view = raster.bool_list((hi[:, 0] < -1) | (lo[:, 0] > w + 1)
                                  | (hi[:, 1] < -1) | (lo[:, 1] > h + 1))
            if cover is not None:  # corners the deck's top hides (it is drawn after them)
                hidden_corner = raster.inside_convex(cover, uv, raster.COVER_MARGIN_PX) & front
                hidden_box = raster.bool_list(hidden_corner.reshape(nb, 8).all(axis=1))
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
        """:meth:`draw`'s faces, box by box: also for boxes cut by the near plane.

        Arguments as :meth:`_draw_faces_batched`, with per box whether all (``all_fr``) and
        any (``any_fr``) of its corners lie in front of the camera.
        """
        w, h = self.canvas.width_px, self.canvas.height_px
        deck_poly: FloatArray | None = None
        cam = cam_t.tolist()
        hidden_face: list[bool] | None = None
        if hidden_corner is not None:  # per face (box-major, as self._faces), all at once
            hidden_face = raster.bool_list(hidden_corner[self._face_rows].all(axis=1))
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
                    poly = self.canvas.poly_px(truck.to_world(self._corners_t[rows]), c_R_w, w_t_c)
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
            fixed = dict(zip(quads, raster.fixed_quads(stacked)
                             if len(quads) >= raster.BATCH_MIN_POLYS
                             else raster.fixed_each(stacked), strict=True))
        for j, (poly, albedo, lit, deck_top) in enumerate(faces):
            if deck_top:
                if self._draw_deck_top(truck, c_R_w, w_t_c, poly):
                    raster.fill(self.canvas.light, [poly], lit)
                    deck_poly = poly
                continue
            if j in fixed:
                fq = fixed[j]
                fx = [fq] if fq is not None else []
            else:
                fx = raster.fixed([poly])
            if fx:
                cv2.fillPoly(self.canvas.albedo, fx, albedo, cv2.LINE_AA, raster.SHIFT)
                cv2.fillPoly(self.canvas.light, fx, lit, cv2.LINE_AA, raster.SHIFT)
        return deck_poly

    def _draw_faces_batched(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                            order: list[int], uv: FloatArray, cam_t: FloatArray,
                            lits: list[tuple[int, int]], out_view: list[bool],
                            hidden_box: list[bool], hidden_corner: np.ndarray | None
                            ) -> FloatArray | None:
        """:meth:`draw`'s face selection and fills when every corner is in front.

        The same faces in the same order as its per-face loop (boxes in ``order``, each box's
        faces in :attr:`_faces` order; back faces, boxes outside the view or under the deck,
        faces under the deck and faces wholly off the image dropped), selected with array
        operations; the same polygons (rows of ``uv``) and fixed-point vertices, so the same
        pixels.

        Args:
            truck: Truck truth state.
            c_R_w: (3, 3) world to camera rotation.
            w_t_c: (3,) camera centre in ENU, metres.
            order: Far-to-near box order (see :meth:`paint_order`).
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
        w, h = self.canvas.width_px, self.canvas.height_px
        on = ~((hi[:, 0] < -m) | (lo[:, 0] > w + m) | (hi[:, 1] < -m) | (lo[:, 1] > h + m))
        sel, polys = sel[on], polys[on]
        top = self._face_top[sel]
        top_list = raster.bool_list(top)
        quads = polys[~top]
        fixed_iter = iter(raster.fixed_quads(quads) if len(quads) >= raster.BATCH_MIN_POLYS
                          else raster.fixed_each(quads))
        flat_lits = [v for pair in lits for v in pair]
        deck_poly: FloatArray | None = None
        for k, (f, is_top) in enumerate(zip(sel.tolist(), top_list, strict=True)):
            lit = flat_lits[self._face_lit_index[f]]
            if is_top:
                poly = polys[k]
                if self._draw_deck_top(truck, c_R_w, w_t_c, poly):
                    raster.fill(self.canvas.light, [poly], lit)
                    deck_poly = poly
                continue
            fq = next(fixed_iter)
            if fq is not None:
                cv2.fillPoly(self.canvas.albedo, [fq], self._face_albedo[f], cv2.LINE_AA,
                             raster.SHIFT)
                cv2.fillPoly(self.canvas.light, [fq], lit, cv2.LINE_AA, raster.SHIFT)
        return deck_poly

    def _draw_deck_top(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
                       poly: FloatArray) -> bool:
        w, h = self.canvas.width_px, self.canvas.height_px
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
        H = raster.T_HALF @ self.canvas.plane_homography(c_R_w, w_t_c, w_R_d, w_t_d)
        T_roi = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        M = T_roi @ H @ self._A_deck
        roi_w, roi_h = x1 - x0, y1 - y0
        roi = self.canvas.albedo[y0:y1, x0:x1]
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
        raster.fill(mask, [poly - np.array([x0, y0])], 255)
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
        tex, alb = self.deck_texture, self.canvas.albedo
        inner = (H @ self._deck_inner_h).T
        if (x1 - x0) * (y1 - y0) < _DECK_SPLIT_MIN_PX or not bool((inner[:, 2] > 0.0).all()):
            cv2.warpPerspective(tex, M, (x1 - x0, y1 - y0), dst=alb[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
            return
        inner_px = inner[:, :2] / inner[:, 2:3]
        transparent, replicate = cv2.BORDER_TRANSPARENT, cv2.BORDER_REPLICATE
        for ya, yb, xa, xb in raster.inner_bands(inner_px, x0, y0, x1, y1, _DECK_BAND_PX, 1.0,
                                           raster.MIN_PIECE_PX, _DECK_MERGE_WASTE_PX):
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
