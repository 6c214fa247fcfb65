"""Anti-aliased polygon rasterisation, and the frame canvas the renderer's painters share.

The renderer (:mod:`deckland.sim.render`) draws into two 8-bit buffers, the albedo and the
light, with OpenCV's anti-aliased fixed-point polygon fills (:func:`fill`): polygons are shrunk
by the fill's bloat first (:data:`AA_BLOAT_PX`), so that filled areas match the true polygons.
:class:`FrameCanvas` holds the buffers with the camera's projection and the sun, for the painters
(:mod:`deckland.sim.truck_painter`, :mod:`deckland.sim.shadows`) and the renderer itself. The
rest are the geometry helpers of the pieces in which the ground and the deck are warped
(:func:`uncovered_pieces`, :func:`inner_bands`).

Pixel convention (as :mod:`deckland.camera`): "dst index coordinates" put pixel ``(i, j)``'s
centre at ``(i, j)``, i.e. the camera's pixel coordinates minus 0.5.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import cast

import cv2
import numpy as np

from deckland._validate import FloatArray
from deckland.camera import PinholeCamera

SHIFT = 4  # sub-pixel bits for cv2 drawing
SCALE = float(1 << SHIFT)
NEAR_M = 0.05
#: Camera pixel coordinates -> dst index coordinates (the pixel centre at ``(i, j)``).
T_HALF: FloatArray = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])

#: Pixels this far inside the deck's image count as hidden by it (its edge is anti-aliased
#: over about one pixel), pixels.
COVER_MARGIN_PX = 2.0
#: Height of the row bands the ground is warped in around the deck, pixels.
_BAND_PX = 20
#: Narrower uncovered pieces are widened to the band (fewer, larger warps), pixels.
MIN_PIECE_PX = 24
#: Bands are merged while a merge warps at most this many more pixels (a warp call costs about
#: as much as warping 3000 pixels; a merge saves two), pixels.
_MERGE_WASTE_PX = 6000


#: OpenCV's anti-aliased polygon fill covers about 0.65 px beyond each edge; polygons are
#: shrunk by this much first so that filled areas match the true polygon (to ~0.1 px).
AA_BLOAT_PX = 0.65


def shrink_convex(poly: FloatArray, d: float = AA_BLOAT_PX) -> list[tuple[float, float]] | None:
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


def fixed(polys: list[FloatArray]) -> list[np.ndarray]:
    """Shrink (see :data:`AA_BLOAT_PX`) and convert to cv2 fixed-point int32 (N, 1, 2)."""
    return [f for f in fixed_each(polys) if f is not None]


def fixed_each(polys: list[FloatArray] | FloatArray) -> list[np.ndarray | None]:
    """:func:`fixed` per polygon: the (N, 1, 2) int32 polygon, or None where it vanishes.

    The rounding is Python's ``round`` of each ``coordinate * 16`` (half to even, as
    ``np.round``: the same integers).
    """
    out: list[np.ndarray | None] = []
    for poly in polys:
        q = shrink_convex(poly)
        out.append(None if q is None else np.array(
            [[(round(x * SCALE), round(y * SCALE))] for x, y in q], dtype=np.int32))
    return out


#: Below this many polygons :func:`fixed_each` (plain Python) is faster than the batched
#: :func:`fixed_quads` (whose numpy calls cost about as much as 8 polygons' Python), measured.
BATCH_MIN_POLYS = 8


@lru_cache(maxsize=16)
def _cyclic(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays of the next and the previous vertex of an n-gon (``np.roll`` by -1 / +1)."""
    i = np.arange(n)
    return (i + 1) % n, (i - 1) % n


def fixed_quads(quads: FloatArray) -> list[np.ndarray | None]:
    """:func:`fixed` of many convex polygons (K, N, 2) at once, with the same arithmetic.

    Every operation is the elementwise IEEE one :func:`shrink_convex` does in Python floats (in
    the same order; edge lengths by ``math.hypot`` as there), so the fixed-point vertices are
    identical; polygons that need its special cases (repeated vertices, degenerate area or
    corners) go through :func:`shrink_convex` itself.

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
    for j in range(2, n):  # summed in shrink_convex's order
        area2 = area2 + t[:, j]
    odd |= np.abs(area2) < 1e-9
    sgn = np.where(area2 > 0, 1.0, -1.0)[:, None]
    ln = np.array([math.hypot(a, b) for a, b in zip(ex.ravel().tolist(), ey.ravel().tolist(),
                                                     strict=True)]).reshape(k, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        dx, dy = ex / ln, ey / ln
        ox = x + AA_BLOAT_PX * (-sgn * dy)
        oy = y + AA_BLOAT_PX * (sgn * dx)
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
    fixed_xy = np.round(xy * SCALE).astype(np.int32).reshape(k, n, 1, 2)
    out: list[np.ndarray | None] = []
    for i in range(k):
        if odd[i]:
            f = fixed([quads[i]])
            out.append(f[0] if f else None)
        else:
            out.append(None if gone[i] else fixed_xy[i])
    return out


def fill_union(img: np.ndarray, fixed: list[np.ndarray], value: int) -> None:
    """Anti-aliased fill of the union of fixed-point polygons (as :func:`fixed` makes them).

    One ``cv2.fillPoly`` per polygon: given several contours at once it fills by the even-odd
    rule, so where two of them overlap (the parts of a shadow) it would leave a hole.
    """
    for f in fixed:
        cv2.fillPoly(img, [f], int(value), cv2.LINE_AA, SHIFT)


def fill(img: np.ndarray, polys: list[FloatArray], value: int) -> None:
    """Anti-aliased fill of the union of convex polygons given in dst-index coordinates."""
    fill_union(img, fixed(polys), value)


def clip_near(points_c: FloatArray, near: float = NEAR_M) -> FloatArray:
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


def bool_list(a: np.ndarray | np.bool_) -> list[bool]:
    """A 1-D bool array as a list of Python bools (``tolist``, typed)."""
    return cast(list[bool], np.asarray(a).tolist())


def inside_convex(poly: FloatArray, pts: FloatArray, margin: float) -> np.ndarray:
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


def row_span(poly: FloatArray | list[list[float]], y: float) -> tuple[float, float]:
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


def inner_bands(quad: FloatArray, x0: int, y0: int, x1: int, y1: int, band_px: int,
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
    lo2, hi2 = row_spans(quad, np.concatenate([starts - m, ends - 1 + m]))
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


def row_spans(poly: FloatArray, ys: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """:func:`row_span` on many rows ``ys`` (R,) at once: ``(x_min, x_max)``, each (R,)."""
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


def uncovered_pieces(cover: FloatArray, w: int, h: int) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(x0, y0, x1, y1)`` covering every pixel not well inside a convex ``cover``.

    ``cover`` is in dst index coordinates (pixel ``(i, j)``'s centre at ``(i, j)``). A pixel is
    left out only if the points :data:`COVER_MARGIN_PX` around its centre lie inside ``cover``
    (see :func:`inner_bands`, with the bands :data:`BAND_PX` high, merged while that saves
    warps). The rectangles do not overlap.
    """
    out: list[tuple[int, int, int, int]] = []
    for ya, yb, xa, xb in inner_bands(cover, 0, 0, w, h, _BAND_PX, COVER_MARGIN_PX,
                                       MIN_PIECE_PX, _MERGE_WASTE_PX):
        if xa == xb:
            out.append((0, ya, w, yb))
            continue
        if xa > 0:
            out.append((0, ya, xa, yb))
        if xb < w:
            out.append((xb, ya, w, yb))
    return out


class FrameCanvas:
    """A frame's two buffers with the camera's projection and the sun's light.

    Args:
        camera: The camera's intrinsics (the buffers' size).
        sun_w: (3,) unit vector toward the sun, ENU.
        ambient: Light of a surface facing away from the sun (0-1).

    Attributes:
        albedo: (H, W) uint8 surface albedo, drawn into by every painter.
        light: (H, W) uint8 light (Lambert shading, shadows).
    """

    def __init__(self, camera: PinholeCamera, sun_w: FloatArray, ambient: float) -> None:
        self.camera = camera
        self.K = camera.K
        self.width_px, self.height_px = camera.width_px, camera.height_px
        self.sun_w = sun_w
        self.ambient = ambient
        self.albedo = np.empty((self.height_px, self.width_px), np.uint8)
        self.light = np.empty((self.height_px, self.width_px), np.uint8)

    def lambert(self, normal_w: FloatArray) -> int:
        """Grey level of the light on a surface of normal ``normal_w`` (ENU)."""
        a = self.ambient
        return round(255.0 * (a + (1.0 - a) * max(0.0, float(normal_w @ self.sun_w))))

    def poly_px(self, points_w: FloatArray, c_R_w: FloatArray, w_t_c: FloatArray
                ) -> FloatArray | None:
        """Clip a world polygon to the near plane; (N, 2) float dst-index coordinates."""
        pc = (points_w - w_t_c) @ c_R_w.T
        if (pc[:, 2] < NEAR_M).all():
            return None
        if (pc[:, 2] < NEAR_M).any():
            pc = clip_near(pc)
            if pc.shape[0] < 3:
                return None
        return self.pixels_px(pc)

    def pixels_px(self, points_c: FloatArray) -> FloatArray:
        """(N, 3) camera-frame points in front of the camera -> (N, 2) dst-index pixels.

        Clipped to +-1e5 px (a point just past the near plane far off axis stays finite for
        the fixed-point fills).
        """
        uvw = points_c @ self.K.T
        px: FloatArray = uvw[:, :2] / uvw[:, 2:3] - 0.5
        np.clip(px, -1e5, 1e5, out=px)
        return px

    def plane_homography(self, c_R_w: FloatArray, w_t_c: FloatArray, w_R_p: FloatArray,
                         w_t_p: FloatArray) -> FloatArray:
        """Plane (x, y, 1) in plane frame p -> camera pixel (camera.py convention)."""
        cols = np.column_stack([c_R_w @ w_R_p[:, 0], c_R_w @ w_R_p[:, 1],
                                c_R_w @ (w_t_p - w_t_c)])
        return self.K @ cols
