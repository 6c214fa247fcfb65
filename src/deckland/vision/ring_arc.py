"""The deck's ring continued from its visible arc, at close range (issue 11, the last metre).

Below about a metre the deck's outer circle no longer fits in the frame: the contour search
(:mod:`deckland.vision.detector`) fits ellipses to closed or broken rings and loses a ring of
which only an arc or two remain. The tracker still knows the ring's shape from its last
detections; :func:`fit_ring_arc` moves (and, given enough arc, scales) that predicted ellipse
onto the image's edge points of the ring's outer boundary:

* edge points: the image gradient (Sobel) above ``min_gradient``, within a band around the
  predicted ellipse, whose gradient points outward along the ellipse's normal (the ring is
  black inside, the deck white outside: the inner edge of the ring, the cross and most shadow
  edges have the other polarity or the wrong direction);
* robust Gauss-Newton on the points' first-order (Sampson) distances to the ellipse, Huber
  weights, the band narrowed after the first iterations, on the centre and the size, the size
  held to the prediction by a prior (``scale_prior_sigma``: a short arc alone fixes the centre
  only along its normal once the size is free);
* accepted when the inliers cover at least ``min_support`` of the predicted boundary inside
  the image and span at least ``min_arc_deg``, with an RMS distance within ``max_rms_px`` and
  a move within ``max_shift`` of the minor semi-axis.

Pure function of the pixels and the prediction; the prediction comes from the tracker's own
history (no ground truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from deckland.vision.features import Ellipse

__all__ = [
    "EdgePoints",
    "RingArcFit",
    "RingArcParams",
    "band_support",
    "boundary_gap_px",
    "edge_points",
    "extends_beyond_frame",
    "fit_ring_arc",
    "guess_box_px",
]


@dataclass(frozen=True)
class RingArcParams:
    """Parameters of :func:`fit_ring_arc`.

    Attributes:
        band_frac: Initial search band around the predicted ellipse, fraction of its minor
            semi-axis (both sides).
        final_band_px: Band of the last iterations, pixels.
        min_gradient: Smallest Sobel gradient magnitude of an edge point (3x3, 8-bit image).
        min_polarity: Smallest cosine between the gradient and the ellipse's outward normal.
        huber_px: Huber threshold of the robust weights, pixels.
        iterations: Gauss-Newton iterations.
        min_support: Share of the fitted boundary inside the image with an inlier.
        min_arc_deg: Smallest angular span of the inliers around the centre, degrees.
        scale_prior_sigma: Standard deviation of the prediction's size (relative): the size's
            prior in the fit, against distances of unit (pixel) standard deviation.
        max_scale_step: Largest relative change of the size from the prediction.
        max_shift: Largest move of the centre, fraction of the minor semi-axis.
        max_rms_px: Largest RMS distance of the inliers, pixels.
        stride_px: Edge points are taken on this pixel grid (cost).
        converged_px: The iterations stop once the band is final and the centre moves less
            than this (and the size less than 1e-4), pixels.
    """

    band_frac: float = 0.12
    final_band_px: float = 4.0
    min_gradient: float = 60.0
    min_polarity: float = 0.8
    huber_px: float = 1.5
    iterations: int = 8
    min_support: float = 0.7
    min_arc_deg: float = 60.0
    scale_prior_sigma: float = 0.03
    max_scale_step: float = 0.12
    max_shift: float = 0.25
    max_rms_px: float = 2.5
    stride_px: int = 2
    converged_px: float = 0.02


@dataclass(frozen=True)
class RingArcFit:
    """The ring continued from its arc.

    Attributes:
        ellipse: The fitted outer ellipse (OpenCV RotatedRect convention, pixels).
        support: Share of the boundary inside the image with an inlier (2-degree bins).
        arc_deg: Angular span of the inliers around the centre, degrees.
        rms_px: RMS distance of the inliers to the ellipse, pixels.
    """

    ellipse: Ellipse
    support: float
    arc_deg: float
    rms_px: float


def extends_beyond_frame(ell: Ellipse, shape_px: tuple[int, int]) -> bool:
    """Whether part of the ellipse (72 points of its boundary) lies outside the image."""
    h, w = shape_px
    pts = _boundary(ell, 72)
    return bool(
        (pts[:, 0] < 0.0).any() or (pts[:, 0] > w - 1).any()
        or (pts[:, 1] < 0.0).any() or (pts[:, 1] > h - 1).any()
    )


def boundary_gap_px(a: Ellipse, b: Ellipse, n: int = 36) -> float:
    """Largest distance of ``n`` boundary points of ``a`` to ellipse ``b`` (Sampson), pixels.

    Independent of how either ellipse is parameterized (axis order, angle wraps): 0 for the
    same ellipse, about the largest gap between the two curves when they are close.
    """
    pts = _boundary(a, n)
    th = math.radians(b.angle_deg)
    *_, dist = _geometry(pts[:, 0], pts[:, 1], b.center_px[0], b.center_px[1],
                         0.5 * b.axes_px[0], 0.5 * b.axes_px[1], math.cos(th), math.sin(th))
    return float(np.abs(dist).max())


def _boundary(ell: Ellipse, n: int) -> np.ndarray:
    a, b = 0.5 * ell.axes_px[0], 0.5 * ell.axes_px[1]
    th = math.radians(ell.angle_deg)
    c, s = math.cos(th), math.sin(th)
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    x, y = a * np.cos(phi), b * np.sin(phi)
    return np.stack([ell.center_px[0] + c * x - s * y, ell.center_px[1] + s * x + c * y], axis=1)


def _arc_span_deg(angles: np.ndarray) -> float:
    """Angular span of a set of angles (radians): 360 minus the largest gap, degrees."""
    if angles.size < 2:
        return 0.0
    a = np.sort(np.mod(angles, 2.0 * math.pi))
    gaps = np.diff(np.concatenate([a, a[:1] + 2.0 * math.pi]))
    return float(math.degrees(2.0 * math.pi - float(gaps.max())))


def _geometry(px: np.ndarray, py: np.ndarray, cx: float, cy: float, a: float, b: float,
              ct: float, st: float) -> tuple[np.ndarray, ...]:
    """Per point: (ex, ey) in the ellipse's axes, q, grad q in the image, |grad q|, distance."""
    dx, dy = px - cx, py - cy
    ex, ey = ct * dx + st * dy, -st * dx + ct * dy
    q = (ex / a) ** 2 + (ey / b) ** 2
    nx_e, ny_e = ex / (a * a), ey / (b * b)
    gqx, gqy = 2.0 * (ct * nx_e - st * ny_e), 2.0 * (st * nx_e + ct * ny_e)
    gq = np.hypot(gqx, gqy) + 1e-12
    return ex, ey, q, gqx, gqy, gq, (q - 1.0) / gq  # Sampson distance, px (+ outside)


def _outer_edge(ux: np.ndarray, uy: np.ndarray, gqx: np.ndarray, gqy: np.ndarray,
                gq: np.ndarray, dist: np.ndarray, band_px: float, min_polarity: float
                ) -> np.ndarray:
    """Points within ``band_px`` of the ellipse whose gradient points outward along its normal."""
    polarity = (ux * gqx + uy * gqy) / gq
    mask: np.ndarray = (np.abs(dist) <= band_px) & (polarity >= min_polarity)
    return mask


def _solve_sym3(sxx: float, sxy: float, sxs: float, syy: float, sys_: float, sss: float,
                rhs: tuple[float, float, float]) -> tuple[float, float, float] | None:
    """The solution of a symmetric 3x3 system (Cramer's rule), or None if it is singular."""
    c00 = syy * sss - sys_ * sys_
    c01 = sxs * sys_ - sxy * sss
    c02 = sxy * sys_ - sxs * syy
    det = sxx * c00 + sxy * c01 + sxs * c02
    if not math.isfinite(det) or abs(det) < 1e-300:
        return None
    c11 = sxx * sss - sxs * sxs
    c12 = sxy * sxs - sxx * sys_
    c22 = sxx * syy - sxy * sxy
    r0, r1, r2 = rhs
    return ((c00 * r0 + c01 * r1 + c02 * r2) / det, (c01 * r0 + c11 * r1 + c12 * r2) / det,
            (c02 * r0 + c12 * r1 + c22 * r2) / det)


@dataclass(frozen=True)
class EdgePoints:
    """Image edge points on a pixel grid: positions and unit gradient directions.

    Attributes:
        x_px: (N,) column of each point, pixels.
        y_px: (N,) row, pixels.
        ux: (N,) gradient direction's x component (toward the brighter side).
        uy: (N,) its y component.
    """

    x_px: np.ndarray
    y_px: np.ndarray
    ux: np.ndarray
    uy: np.ndarray


def edge_points(gray: np.ndarray, box_px: tuple[int, int, int, int],
                params: RingArcParams | None = None) -> EdgePoints:
    """Edge points (Sobel magnitude at least ``min_gradient``) of ``gray[y0:y1, x0:x1]``.

    Args:
        gray: (H, W) uint8 grayscale frame.
        box_px: (x0, y0, x1, y1) window, pixels (clipped to the image less a 1-pixel rim).
        params: Parameters (``min_gradient``, ``stride_px``).
    """
    p = params if params is not None else RingArcParams()
    hgt, wid = gray.shape
    x0, y0 = max(1, int(box_px[0])), max(1, int(box_px[1]))
    x1, y1 = min(wid - 1, int(box_px[2])), min(hgt - 1, int(box_px[3]))
    if x1 - x0 < 8 or y1 - y0 < 8:
        e = np.zeros(0)
        return EdgePoints(e, e, e, e)
    roi = gray[y0 - 1:y1 + 1, x0 - 1:x1 + 1]
    gx16, gy16 = cv2.spatialGradient(roi, ksize=3)  # 3x3 Sobel, both directions in one pass
    k = max(1, int(p.stride_px))
    gx, gy = gx16[1:-1:k, 1:-1:k], gy16[1:-1:k, 1:-1:k]
    # the magnitude threshold in float32 is exact: the squared integer gradients are exact in
    # float32 and the square root correctly rounded
    mag = cv2.magnitude(gx.astype(np.float32), gy.astype(np.float32))
    iy, ix = np.nonzero(mag >= p.min_gradient)
    gxs, gys = gx[iy, ix].astype(np.float32), gy[iy, ix].astype(np.float32)
    m = np.hypot(gxs, gys)
    return EdgePoints((x0 + ix * k).astype(np.float64), (y0 + iy * k).astype(np.float64),
                      (gxs / m).astype(np.float64), (gys / m).astype(np.float64))


def guess_box_px(guess: Ellipse, params: RingArcParams | None = None
                 ) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) window holding the band around ``guess`` (unclipped), pixels."""
    p = params if params is not None else RingArcParams()
    reach = 0.5 * max(guess.axes_px) * (1.0 + p.band_frac) + 2.0
    cx, cy = guess.center_px
    return int(cx - reach), int(cy - reach), int(cx + reach) + 1, int(cy + reach) + 1


def _near_guess(pts: EdgePoints, guess: Ellipse, reach: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The edge points within ``reach`` of ``guess``'s boundary in normalized radius.

    Returns:
        Their x, y, ux, uy and normalized radius (1 on ``guess``).
    """
    a0, b0 = 0.5 * guess.axes_px[0], 0.5 * guess.axes_px[1]
    th = math.radians(guess.angle_deg)
    ct, st = math.cos(th), math.sin(th)
    dx, dy = pts.x_px - guess.center_px[0], pts.y_px - guess.center_px[1]
    rho = np.sqrt(((ct * dx + st * dy) / a0) ** 2 + ((-st * dx + ct * dy) / b0) ** 2)
    near = np.abs(rho - 1.0) <= reach
    return pts.x_px[near], pts.y_px[near], pts.ux[near], pts.uy[near], rho[near]


def _band_reach(band_px: float, shift_px: float, minor_px: float) -> float:
    """Bound on ``|rho0 - s|`` of the points within ``band_px`` of the guess moved and scaled.

    ``rho0`` is a point's normalized radius for the guess (minor semi-axis ``minor_px``),
    ``s`` the scale and ``shift_px`` the centre's move. A point at normalized radius rho of an
    ellipse has a Sampson distance of at least ``|rho - 1| * minor / 2``
    (``|rho - 1| * minor`` inside), so one within the band has
    ``|rho - 1| <= 2 * band / (s * minor)``; and ``|s * rho - rho0| <= shift / minor``.
    The bound holds with a relative margin of 1e-6 (the distances' 1e-12 regularization).
    """
    return (2.0 * band_px + shift_px) / minor_px * (1.0 + 1e-6) + 1e-9


def band_support(points: EdgePoints, guess: Ellipse, params: RingArcParams | None = None
                 ) -> int:
    """Edge points in the initial band around ``guess`` with the outer edge's polarity.

    A cheap score to rank hypotheses before fitting (the count the fit's first iteration
    selects).
    """
    p = params if params is not None else RingArcParams()
    a0, b0 = 0.5 * guess.axes_px[0], 0.5 * guess.axes_px[1]
    if min(a0, b0) < 8.0:
        return 0
    th = math.radians(guess.angle_deg)
    px, py, ux, uy, _ = _near_guess(points, guess, _band_reach(p.band_frac * min(a0, b0), 0.0,
                                                           min(a0, b0)))
    _, _, _, gqx, gqy, gq, dist = _geometry(px, py, guess.center_px[0], guess.center_px[1],
                                            a0, b0, math.cos(th), math.sin(th))
    return int(_outer_edge(ux, uy, gqx, gqy, gq, dist, p.band_frac * min(a0, b0),
                           p.min_polarity).sum())


def fit_ring_arc(gray: np.ndarray, guess: Ellipse, params: RingArcParams | None = None,
                 points: EdgePoints | None = None) -> RingArcFit | None:
    """Move (and scale) the predicted outer ellipse ``guess`` onto the ring's visible arc.

    Args:
        gray: (H, W) uint8 grayscale frame.
        guess: The predicted outer ellipse of the ring (pixels).
        params: Fit parameters (default :class:`RingArcParams`).
        points: The frame's edge points around ``guess`` (:func:`edge_points`), if already
            computed (several guesses on one frame).

    Returns:
        The fit, or None when the edges do not support it (module docstring).
    """
    p = params if params is not None else RingArcParams()
    hgt, wid = gray.shape
    a0, b0 = 0.5 * guess.axes_px[0], 0.5 * guess.axes_px[1]
    minor = min(a0, b0)
    if minor < 8.0:
        return None
    th = math.radians(guess.angle_deg)
    ct, st = math.cos(th), math.sin(th)
    cx0, cy0 = guess.center_px
    pts = points if points is not None else edge_points(gray, guess_box_px(guess, p), p)
    if pts.x_px.size < 16:
        return None
    # the centre moves at most max_shift of the minor semi-axis and the size max_scale_step:
    # a point farther than their sum and the initial band (in normalized radius, with a 1.5x
    # margin) is never selected
    px_n, py_n, ux_n, uy_n, rho_n = _near_guess(
        pts, guess, 1.5 * (p.band_frac + p.max_shift + p.max_scale_step) * max(a0, b0) / minor)
    if px_n.size < 16:
        return None

    def working_set(band_px: float) -> tuple[np.ndarray, ...]:
        # the points that can lie within band_px of the ellipse now (_band_reach): cost only
        reach = _band_reach(band_px, math.hypot(cx - cx0, cy - cy0), minor)
        w = np.abs(rho_n - scale) <= reach
        return px_n[w], py_n[w], ux_n[w], uy_n[w]

    cx, cy, scale = float(cx0), float(cy0), 1.0
    band = p.band_frac * minor
    prior = 1.0 / p.scale_prior_sigma ** 2
    for it in range(max(1, p.iterations)):
        a, b = a0 * scale, b0 * scale
        px, py, ux, uy = working_set(band)
        ex, ey, q, gqx, gqy, gq, dist = _geometry(px, py, cx, cy, a, b, ct, st)
        sel = _outer_edge(ux, uy, gqx, gqy, gq, dist, band, p.min_polarity)
        if int(sel.sum()) < 12:
            return None
        d, g = dist[sel], gq[sel]
        ad = np.abs(d)
        w_in = np.where(ad <= p.huber_px, 1.0, p.huber_px / np.maximum(ad, 1e-12))
        # Jacobian of the distance: d(dist)/d(c) = -grad_q / |grad_q|; d(dist)/d(s) = -2q/(s|gq|)
        # the size: fitted always, held near the prediction by its prior (a short arc fixes
        # the centre only along its normal once the size is free); weighted least squares by
        # its 3x3 normal equations (the prior keeps them well conditioned)
        jx, jy, js = gqx[sel] / g, gqy[sel] / g, 2.0 * q[sel] / (scale * g)  # -d(dist)
        wx, wy, ws = w_in * jx, w_in * jy, w_in * js
        step = _solve_sym3(
            float(wx @ jx), float(wx @ jy), float(wx @ js), float(wy @ jy), float(wy @ js),
            float(ws @ js) + prior,
            (float(wx @ d), float(wy @ d), float(ws @ d) - (scale - 1.0) * prior))
        if step is None:
            return None
        cx += step[0]
        cy += step[1]
        scale = min(max(scale + step[2], 1.0 - p.max_scale_step), 1.0 + p.max_scale_step)
        converged = (band <= p.final_band_px and math.hypot(step[0], step[1]) < p.converged_px
                     and abs(step[2]) < 1e-4)
        if it >= 1:
            band = max(p.final_band_px, 0.5 * band)
        if math.hypot(cx - cx0, cy - cy0) > p.max_shift * minor:
            return None
        if converged:
            break
    a, b = a0 * scale, b0 * scale
    fitted = Ellipse((cx, cy), (2.0 * a, 2.0 * b), float(guess.angle_deg))
    px, py, ux, uy = working_set(p.final_band_px)
    ex, ey, q, gqx, gqy, gq, dist = _geometry(px, py, cx, cy, a, b, ct, st)
    inl = _outer_edge(ux, uy, gqx, gqy, gq, dist, p.final_band_px, p.min_polarity)
    if int(inl.sum()) < 12:
        return None
    rms = float(np.sqrt(np.mean(dist[inl] ** 2)))
    ang = np.arctan2(ey[inl] / b, ex[inl] / a)
    arc = _arc_span_deg(ang)
    # support: the share of the boundary inside the image (in 2-degree bins of the ellipse's
    # parameter) with an inlier
    n_bins = 180
    rim = _boundary(fitted, n_bins)
    inside = (rim[:, 0] >= 0) & (rim[:, 0] <= wid - 1) & (rim[:, 1] >= 0) & (rim[:, 1] <= hgt - 1)
    if not inside.any():
        return None
    bins = np.floor(np.mod(ang, 2.0 * math.pi) / (2.0 * math.pi) * n_bins).astype(int) % n_bins
    hit = np.zeros(n_bins, bool)
    hit[bins] = True
    support = float((hit & inside).sum()) / float(inside.sum())
    if support < p.min_support or arc < p.min_arc_deg or rms > p.max_rms_px:
        return None
    return RingArcFit(fitted, support, arc, rms)
