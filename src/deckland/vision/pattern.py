"""The deck pattern check: is a candidate ellipse the deck's outer ring, and how sure is that?

The MBZIRC deck is a white square (1.5 m, often with a dark border band), a black ring (outer
diameter 1 m, width 0.1 m; a thinner version has 0.05 m), the white disk inside it and a black
cross (arms 0.1 m or 0.05 m wide, 0.74 m tip to tip). A candidate ellipse (the ring's outer edge)
is resampled on a polar grid of its normalised frame (the affine map taking the unit circle to
the ellipse; it sends the deck's perpendicular cross arms to perpendicular directions), and:

1. **Base checks** (as before this module existed): enough of the ellipse in the image, a
   white-to-black contrast, a dark ring just inside on most rays, a white disk inside as white
   as the band outside; with the shadow and occlusion paths of the detector's docstring.
2. **Verification** of each part *where it can be seen* (:func:`visible_parts`):

   * the **white square**: just outside the ring (1.06-1.16 of its radius) the visible rays
     must be white (nearly as white as the disk: the same paint; a shadow's grey on the
     shadow path), on
     :attr:`~deckland.vision.detector.DetectorParams.verify_min_square_rays` of the rays;
     checked when most of that band is in the image;
   * the **ring's width**: the dark run inside the outer edge must be 6-34 % of the radius
     (the pattern's is 20 %, or 10 % on the thinner version; a single-line outline is a few
     pixels); checked when the thinner version's ring would be at least
     :attr:`~deckland.vision.detector.DetectorParams.verify_ring_min_px` wide;
   * the **cross**: a four-fold angular pattern in the disk and a dark crossing near the
     centre; checked when the disk is in the image and the deck is large enough for its arms
     to be resolved (:attr:`~deckland.vision.detector.DetectorParams.verify_cross_min_px`).
     This rejects plain rings, dots and calibration boards of rings.

3. **Glare-aware tests**, run only where a plain test fails, on large candidates of high
   contrast (a deck in the sun): a glare spot (the sun's reflection) adds light that falls
   off smoothly and saturates, lifting the black ring, the crossing and the arms under it
   toward the white. The ring is then tested on each ray against that ray's own levels (a
   dip below both of its sides, a saturated run not held against it when the rays on both
   sides are seen lifted), the crossing against the arms next to it, and the arms counted
   against the levels around each angle (:func:`_glare_ring_rays`,
   :func:`_glare_crossing_ok`, :func:`_arm_count`); :attr:`PatternScore.glare` tells that
   they accepted the candidate.

   A part that can be seen and is wrong rejects the candidate (:class:`PatternCheck` names
   which). A candidate whose every part was seen and right is *verified*; one whose cross or
   square could not be seen (a small deck, a deck cut by the image border) passes *unverified*,
   with its confidence capped at
   :attr:`~deckland.vision.detector.DetectorParams.unverified_max_confidence`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from deckland.vision._ellipse_math import ellipse_frame as _frame
from deckland.vision._ellipse_math import median_1d as _median
from deckland.vision._ellipse_math import row_median as _row_median

if TYPE_CHECKING:
    from deckland.vision.detector import DetectorParams

GrayImage = NDArray[np.uint8]
RotatedRect = tuple[tuple[float, float], tuple[float, float], float]


class PatternCheck(enum.Enum):
    """Outcome of the pattern check of one candidate ellipse."""

    VERIFIED = "verified"  # every part of the pattern seen and right
    UNVERIFIED = "unverified"  # right where seen; the cross or the square could not be seen
    NOT_VISIBLE = "not_visible"  # too little of the ellipse inside the image
    LOW_CONTRAST = "low_contrast"  # no white-to-black contrast across the edge
    NO_RING = "no_ring"  # no dark ring just inside the edge on enough rays
    NO_DISK = "no_disk"  # no white disk inside the ring (a dot, a dark lid)
    THIN_RING = "thin_ring"  # the dark band is far narrower than the ring (an outline)
    WIDE_RING = "wide_ring"  # the dark band is far wider than the ring (a tyre)
    NO_SQUARE = "no_square"  # the band outside the ring is not white (no square around it)
    NO_CROSS = "no_cross"  # the disk holds no cross

    @property
    def passed(self) -> bool:
        """Whether the candidate is accepted (verified or unverified)."""
        return self in (PatternCheck.VERIFIED, PatternCheck.UNVERIFIED)

    @property
    def failed_verification(self) -> bool:
        """Whether the base checks passed but a part of the pattern that was seen is wrong."""
        return self in _VERIFICATION_FAILURES


_VERIFICATION_FAILURES = frozenset(
    {PatternCheck.THIN_RING, PatternCheck.WIDE_RING, PatternCheck.NO_SQUARE, PatternCheck.NO_CROSS}
)


@dataclass(frozen=True)
class PatternScore:
    """Measurements of the deck pattern around one ellipse.

    Grey levels are raw; ratios are relative to ``contrast = white_out - black_ring``.

    Attributes:
        visible: Share of rays whose ring and outer band are inside the image.
        white_out: Median brightness of the band just outside the ellipse (white square).
        black_ring: Median over rays of the darkest value just inside the ellipse (black ring).
        ring_rays: Share of visible rays where outside minus ring exceeds half the contrast.
        disk_white: (brightest value inside the ring - black_ring) / contrast, median over
            rays: ~1 when the disk inside the ring is as white as the square outside.
        disk_fraction: Share of the disk's samples brighter than mid-grey (the rest is cross).
        centre_dark: (white_out - centre) / contrast: ~1 when the centre (cross) is black.
        cross: Amplitude of the four-fold angular harmonic of the disk / contrast (the arms).
        confidence: Combined score in [0, 1]; 0 when the candidate is rejected.
        ring_width: Median over visible rays of the dark run inside the outer edge, as a
            fraction of the radius (NaN when not measured).
        square_rays: Share of visible rays whose band just outside is white (NaN if not
            measured).
        crossing_dark: (disk white - darkest value within 0.14 of the radius from the centre)
            / (disk white - ring black): ~1 when the cross's crossing is there.
        check: The outcome (:class:`PatternCheck`).
        base_confidence: The confidence the base checks alone give (also when the
            verification failed; 0 when a base check failed).
        ring_score: Share of the visible rays that show the ring on the path that accepted
            it (plain, occluded, glare-aware or shadowed; 0 when a base check failed).
        glare: Whether the ring was accepted through the glare-aware ray test.
    """

    visible: float
    white_out: float = 0.0
    black_ring: float = 0.0
    ring_rays: float = 0.0
    disk_white: float = 0.0
    disk_fraction: float = 0.0
    centre_dark: float = 0.0
    cross: float = 0.0
    confidence: float = 0.0
    ring_width: float = math.nan
    square_rays: float = math.nan
    crossing_dark: float = math.nan
    check: PatternCheck = PatternCheck.NOT_VISIBLE
    base_confidence: float = 0.0
    ring_score: float = 0.0
    glare: bool = False

    @property
    def contrast(self) -> float:
        """White square minus black ring, grey levels."""
        return self.white_out - self.black_ring

    @property
    def verified(self) -> bool:
        """Whether every part of the pattern was seen and right."""
        return self.check is PatternCheck.VERIFIED


_N_THETA = 48
_RADII = np.linspace(0.0, 1.2, 61)
_THETA = np.linspace(0.0, 2.0 * math.pi, _N_THETA, endpoint=False)
_HARMONIC4 = np.exp(-4j * _THETA)


_U = _RADII[None, :] * np.cos(_THETA)[:, None]  # (theta, radius) grid, normalised frame
_V = _RADII[None, :] * np.sin(_THETA)[:, None]


def _arm_count(
    prof: np.ndarray, disk_level: float, black_level: float, glare_dip: float | None = None
) -> int:
    """How many dark arms cross the circles of the disk between 0.3 and 0.6 of the radius.

    Args:
        prof: Polar profile, (theta, radius) grey levels on the normalised ellipse grid.
        disk_level: Grey level of the white disk.
        black_level: Grey level of the black ring.

        glare_dip: With a value (grey levels), glare-aware: the black level around each angle
            is the darkest within +-45 deg (which always holds an arm: a glare spot lifts
            the arms under it), and an angle counts as dark only where that local black lies
            this far below the local white.

    Returns:
        The number of circular runs of angles whose mean level over the band is darker than
        the midpoint between the black level and the disk's local white (a shadow greys part
        of the disk).
    """
    ang = prof[:, _B_ARM_COUNT].mean(axis=1)
    # The white level around each angle (a shadow greys part of the disk): the brightest
    # within +-45 deg, which always holds disk between two arms 90 deg apart.
    around = ang[_ARM_WINDOW]
    white = np.minimum(around.max(axis=1), disk_level)
    if glare_dip is None:
        dark = ang < 0.5 * (white + black_level)
    else:
        black = around.min(axis=1)
        dark = (ang < 0.5 * (white + black)) & (white - black >= glare_dip)
    if dark.all():
        return 0
    return int(np.count_nonzero(dark & ~dark[_PREV_THETA]))


#: Index of the previous angle of each angle (``np.roll(x, 1) == x[_PREV_THETA]``).
_PREV_THETA = (np.arange(_N_THETA) - 1) % _N_THETA
#: Angle indices within +-45 deg of each angle (rows), for :func:`_arm_count`.
_ARM_WINDOW = (
    np.arange(_N_THETA)[:, None] + np.arange(-(_N_THETA // 8), _N_THETA // 8 + 1)[None, :]
) % _N_THETA


def _band(lo: float, hi: float) -> slice:
    idx = np.flatnonzero((_RADII >= lo - 1e-9) & (_RADII <= hi + 1e-9))
    return slice(int(idx[0]), int(idx[-1]) + 1)


#: Radial bands (fractions of the outer radius) of the polar resampling, as index slices.
_B_OUT = _band(1.06, 1.16)  # white square just outside the ring
_B_RING = _band(0.74, 0.98)  # black ring (any thickness down to ~3 % of the radius)
_B_DISK = _band(0.3, 0.9)  # white disk with the cross
_B_CROSS = _band(0.2, 0.6)  # where the cross arms cover a large share of each circle
_B_CENTRE = _band(0.0, 0.06)  # the cross's crossing
_B_SQUARE = _band(1.04, 1.18)  # the white square's band checked by the verification
_B_ARM_COUNT = _band(0.3, 0.6)  # circles on which the four arms are counted
_B_ARMS = _band(0.3, 0.7)  # where every ray from near the centre crosses the arms' ends
_B_CROSSING = _band(0.0, 0.14)  # where the crossing lies, with room for perspective's shift
_B_NEAR_WHITE = _band(0.14, 0.4)  # the disk's white around the crossing (between the arms)
_B_NEAR_ARMS = _band(0.14, 0.3)  # the arms next to the crossing
#: Radii (index range) of the ring-width measurement: the dark run from 0.96 inward to 0.5.
_I_RING_START = int(np.flatnonzero(_RADII <= 0.96 + 1e-9)[-1])
_I_RING_STOP = int(np.flatnonzero(_RADII >= 0.5 - 1e-9)[0])
_DR = float(_RADII[1] - _RADII[0])


@dataclass(frozen=True)
class VisibleParts:
    """Which parts of the pattern a candidate is large enough and inside enough to show.

    Attributes:
        square: The band just outside the ring is (mostly) inside the image.
        ring_width: The thinner version's ring would be wide enough to measure.
        cross: The disk is inside the image and the cross's arms would be resolved.
    """

    square: bool
    ring_width: bool
    cross: bool


def visible_parts(
    rect: RotatedRect, shape_px: tuple[int, int], params: DetectorParams
) -> VisibleParts:
    """Which pattern parts an ellipse (the ring's outer edge) shows in a frame of ``shape_px``.

    Pure geometry of the ellipse and the frame (no pixels): used by the pattern check and by the
    tracker (a tracked ellipse that shows every part but is not verified fails the check).

    Args:
        rect: The ellipse, full-resolution RotatedRect.
        shape_px: (height, width) of the frame, pixels.
        params: Detector parameters (``verify_*``).
    """
    hgt, wid = shape_px
    cx, cy, a, b, c, s = _frame(rect)
    mx = cx + a * _U * c - b * _V * s
    my = cy + a * _U * s + b * _V * c
    inside = (mx >= 0) & (mx <= wid - 1) & (my >= 0) & (my <= hgt - 1)
    return _parts(inside, min(a, b), params)


def _parts(inside: NDArray[np.bool_], semi_minor: float, params: DetectorParams) -> VisibleParts:
    """:func:`visible_parts` from the polar grid's inside-the-image mask."""
    vis = np.asarray(inside[:, _B_OUT].all(axis=1) & inside[:, _B_RING].all(axis=1))
    return _parts_of(vis, inside, semi_minor, params)


def _parts_of(
    vis: NDArray[np.bool_],
    inside: NDArray[np.bool_],
    semi_minor: float,
    params: DetectorParams,
) -> VisibleParts:
    """:func:`_parts` given the rays whose ring and outer band are inside (``vis``)."""
    square_in = np.count_nonzero(vis) / vis.shape[0]
    cross_in = np.count_nonzero(inside[:, : _B_DISK.stop].all(axis=1)) / inside.shape[0]
    return VisibleParts(
        square=square_in >= params.verify_min_visible,
        ring_width=semi_minor >= params.verify_ring_min_px
        and square_in >= params.verify_min_visible,
        cross=semi_minor >= params.verify_cross_min_px and cross_in >= 0.95,
    )


def _ring_width(
    prof: NDArray[np.float32], vis: NDArray[np.bool_], dark_level: NDArray[np.float32]
) -> float:
    """Median over visible rays of the dark run inward from 0.96 of the radius (fraction)."""
    run = prof[vis, _I_RING_STOP : _I_RING_START + 1][:, ::-1] < dark_level[vis, None]
    # Length of the leading run of dark samples on each ray (0 when the first is bright).
    lead = np.where(run.all(axis=1), run.shape[1], np.argmin(run, axis=1))
    # The run starts at 0.96; the edge itself is at 1.0.
    return _median((lead * _DR + 0.04).astype(np.float64))


_CROSS_R = np.linspace(0.2, 0.6, 11)
_CROSS_DU = _CROSS_R[None, :] * np.cos(_THETA)[:, None]
_CROSS_DV = _CROSS_R[None, :] * np.sin(_THETA)[:, None]
#: Shifts of the cross's centre along the ellipse's minor axis tried, fraction of the radius.
_CROSS_SHIFTS = (-0.15, -0.1, -0.05, 0.05, 0.1, 0.15)


def _shifted_cross(gray: GrayImage, rect: RotatedRect, contrast: float) -> float:
    """Largest four-fold harmonic of the disk around centres shifted along the minor axis."""
    cx, cy, a, b, c, s = _frame(rect)
    best = 0.0
    for d in _CROSS_SHIFTS:
        u0, v0 = (0.0, d) if b < a else (d, 0.0)
        u, v = u0 + _CROSS_DU, v0 + _CROSS_DV
        mx = (cx + a * u * c - b * v * s).astype(np.float32)
        my = (cy + a * u * s + b * v * c).astype(np.float32)
        prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ang = prof.astype(np.float32).mean(axis=1)
        best = max(best, float(2.0 * np.abs(np.mean(ang * _HARMONIC4)) / contrast))
    return best


#: Centres tried by :func:`_cross_at_best_centre`: shifts of up to 0.2 of the radius along
#: both axes of the normalised frame (seen close and oblique, the circle's centre lies up to
#: about a fifth of the radius off the ellipse's centre).
_CENTRE_SHIFTS = np.array([(du, dv) for du in (-0.15, 0.0, 0.15) for dv in (-0.15, 0.0, 0.15)])
#: Angles and radii sampled around each tried centre: 24 angles resolve the four-fold harmonic
#: (its period is 6 of them); the circles of 0.2-0.6 of the radius, then the disc of 0.06.
_SHIFT_THETA = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
_SHIFT_CROSS_R = np.array([0.25, 0.4, 0.55])
_SHIFT_R = np.concatenate((_SHIFT_CROSS_R, [0.0, 0.05]))
#: (centre, theta, radius) sample grid of the tried centres, normalised frame.
_SHIFT_DU = _CENTRE_SHIFTS[:, 0, None, None] + (_SHIFT_R[None, :] * np.cos(_SHIFT_THETA)[:, None])
_SHIFT_DV = _CENTRE_SHIFTS[:, 1, None, None] + (_SHIFT_R[None, :] * np.sin(_SHIFT_THETA)[:, None])
#: Design matrix (theta, 3) of the four-fold harmonic fit (1, cos 4t, sin 4t) and the flattened
#: outer products (theta, 9) of its rows, whose weighted sums are the normal equations.
_HARMONIC_BASIS = np.stack(
    (np.ones_like(_SHIFT_THETA), np.cos(4.0 * _SHIFT_THETA), np.sin(4.0 * _SHIFT_THETA)), axis=1
)
_HARMONIC_OUTER = (_HARMONIC_BASIS[:, :, None] * _HARMONIC_BASIS[:, None, :]).reshape(-1, 9)


def _cross_at_best_centre(
    gray: GrayImage, rect: RotatedRect, white: float, contrast: float
) -> tuple[float, float]:
    """The cross's four-fold harmonic and centre darkness about the centre that shows it best.

    Seen close and oblique, the deck's centre (where the arms cross) lies off the ellipse's
    centre by up to about a fifth of the radius, and a deck cut by the image border shows only
    part of each circle of the disk: both lower the centred measures of :func:`pattern_score`
    though the cross is plainly there. Around each centre of :data:`_CENTRE_SHIFTS` the circles
    of 0.2-0.6 of the radius are sampled; the four-fold harmonic is fitted by least squares
    (``a + b cos 4t + c sin 4t``) on the angles whose whole stretch is inside the image (at
    least half of them: the fit is then well conditioned; on a full circle it equals the
    discrete Fourier coefficient of the centred measure), and the centre darkness is that of
    the disc of 0.06 of the radius around the same centre.

    Args:
        gray: (H, W) uint8 full-resolution image.
        rect: The candidate ellipse (full resolution).
        white: White level of the square, grey levels.
        contrast: White minus black, grey levels.

    Returns:
        ``(harmonic, centre_dark)`` as fractions of ``contrast`` (the amplitude ``hypot(b, c)``
        and ``(white - disc mean) / contrast`` at the centre of the largest amplitude), or
        ``(0.0, 0.0)`` when no centre keeps half of its angles inside the image.
    """
    hgt, wid = gray.shape
    cx, cy, a, b, c, s = _frame(rect)
    n_c, n_t, n_r = _CENTRE_SHIFTS.shape[0], _SHIFT_THETA.shape[0], _SHIFT_CROSS_R.shape[0]
    mx = (cx + a * _SHIFT_DU * c - b * _SHIFT_DV * s).astype(np.float32)
    my = (cy + a * _SHIFT_DU * s + b * _SHIFT_DV * c).astype(np.float32)
    inside = (mx >= 0) & (mx <= wid - 1) & (my >= 0) & (my <= hgt - 1)
    prof = cv2.remap(
        gray,
        mx.reshape(n_c * n_t, -1),
        my.reshape(n_c * n_t, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64).reshape(n_c, n_t, -1)
    w = inside[:, :, :n_r].all(axis=2).astype(np.float64)  # (centre, theta) angles inside
    ok = w.sum(axis=1) >= 0.5 * n_t
    if not ok.any():
        return 0.0, 0.0
    y = prof[:, :, :n_r].mean(axis=2)
    normal = (w @ _HARMONIC_OUTER).reshape(n_c, 3, 3)
    rhs = (w * y) @ _HARMONIC_BASIS
    normal[~ok] = np.eye(3)  # centres left out: any invertible system
    coef = np.linalg.solve(normal, rhs[:, :, None])[:, :, 0]
    amp = np.where(ok, np.hypot(coef[:, 1], coef[:, 2]), -1.0)
    k = int(np.argmax(amp))
    disc_in = inside[k, :, n_r:]
    if not disc_in.any():
        return float(amp[k]) / contrast, 0.0
    disc = float(prof[k, :, n_r:][disc_in].mean())
    return float(amp[k]) / contrast, (white - disc) / contrast


def _glare_ring_rays(
    out_ray: NDArray[np.float32],
    ring_ray: NDArray[np.float32],
    disk_ray: NDArray[np.float32],
    vis: NDArray[np.bool_],
    levels: tuple[float, float],
    params: DetectorParams,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The rays that show the ring, glare-aware, and those a glare spot washed out.

    A ray shows the ring plainly when the band outside is brighter than the ring by half the
    global contrast. Under a glare spot (light added, the white saturating) the ring is lifted
    toward the white. A ray still shows it when the band outside is not darkened (no shadow:
    within ``glare_white_drop`` of the contrast of the global white) and the ring is a dip of
    at least ``glare_min_dip`` of the contrast below the darker of its two sides, the band
    outside and the disk's brightest sample on that ray (a ray along a cross arm keeps the
    white beyond the arm's end), on two neighbouring rays at least (a spot's fall-off spans
    several; a lone such ray is the blurred edge of a gap or an occluder). Where the spot
    saturates the ring too, no test can see it: a run of such rays (outside bright, ring
    lifted by half the contrast, no dip) is *washed out*, and not held against the ring, when
    the rays on both sides of the run show the ring lifted but seen, as a glare spot's smooth
    fall-off makes them (a ring broken open, or covered by a bright object, is dark right up
    to the gap).

    Args:
        out_ray: (n_theta,) median of the band just outside the ring per ray, grey levels.
        ring_ray: (n_theta,) darkest sample of the ring band per ray, grey levels.
        disk_ray: (n_theta,) brightest disk sample per ray (-1 where out of the image).
        vis: (n_theta,) rays whose ring and outer band are in the image.
        levels: Global (white, black) grey levels.
        params: Detector parameters (``glare_*``).

    Returns:
        ``(seen, washed)``, (n_theta,) masks, both False on rays not in ``vis``.
    """
    white, black = levels
    contrast = white - black
    bright_out = out_ray >= white - params.glare_white_drop * contrast
    plain = (out_ray - ring_ray) > 0.5 * contrast
    dip = np.minimum(out_ray, disk_ray) - ring_ray >= params.glare_min_dip * contrast
    lifted_dip = vis & bright_out & dip & ~plain
    # A glare spot's fall-off lifts the ring over several neighbouring rays; a lone one is the
    # blurred edge of a gap or of an occluder.
    lifted_dip &= np.roll(lifted_dip, 1) | np.roll(lifted_dip, -1)
    seen = (vis & plain) | lifted_dip
    washed = vis & bright_out & ~seen & (ring_ray > black + 0.5 * contrast)
    if washed.any():
        lifted = seen & (ring_ray > black + params.glare_lift * contrast)
        n = washed.shape[0]
        excused = np.zeros(n, dtype=bool)
        start = 0
        while start < n:  # each run of washed rays, circularly (a few rays, rarely run)
            if not washed[start] or washed[start - 1]:
                start += 1
                continue
            stop = start
            while washed[(stop + 1) % n] and (stop + 1) % n != start:
                stop += 1
            if lifted[start - 1] and lifted[(stop + 1) % n]:
                excused[np.arange(start, stop + 1) % n] = True
            start = stop + 1
        washed = excused
    return seen, washed


def _glare_ring_share(
    seen: NDArray[np.bool_], washed: NDArray[np.bool_], n_vis: int, params: DetectorParams
) -> float:
    """Share of the visible rays, less the washed-out ones, that show the ring (glare-aware).

    0 when the washed-out rays cover more than ``glare_max_washed`` of the visible rays (a
    spot that large hides too much of the ring to excuse it).
    """
    n_washed = int(np.count_nonzero(washed))
    if n_washed > params.glare_max_washed * n_vis:
        return 0.0
    return int(np.count_nonzero(seen)) / (n_vis - n_washed)


def _ring_share_any(
    out_ray: NDArray[np.float32],
    ring_ray: NDArray[np.float32],
    disk_ray: NDArray[np.float32],
    vis: NDArray[np.bool_],
    levels: tuple[float, float],
    glare_able: bool,
    params: DetectorParams,
) -> float:
    """Share of the visible rays on which any ring test sees the ring (for the confidence).

    A ray shows the ring plainly (outside brighter than the ring by half the contrast), under
    a shadow (the ring within ``shadow_level`` of the contrast of the black, the outside
    brighter by as much: a shadow greys the white and leaves the black) or, on a candidate
    where the glare-aware tests apply, under a glare spot (:func:`_glare_ring_rays`; the
    washed-out rays are then left out of the count, as there).

    Args: as :func:`_glare_ring_rays`, and ``glare_able``: whether the glare test applies.
    """
    white, black = levels
    contrast = white - black
    lvl = params.shadow_level * contrast
    seen = vis & (
        ((out_ray - ring_ray) > 0.5 * contrast)
        | (((out_ray - ring_ray) > lvl) & (ring_ray < black + lvl))
    )
    n_vis = int(np.count_nonzero(vis))
    if not glare_able:
        return int(np.count_nonzero(seen)) / n_vis
    g_seen, washed = _glare_ring_rays(out_ray, ring_ray, disk_ray, vis, levels, params)
    return _glare_ring_share(seen | g_seen, washed & ~seen, n_vis, params)


def _glare_crossing_ok(
    prof: NDArray[np.float32], black: float, contrast: float, params: DetectorParams
) -> bool:
    """Whether the cross's crossing is there under a glare spot that lifts it (see below).

    Glare adds light that falls off smoothly, so the crossing and the arms next to it are
    lifted alike, the white beside them saturating: the crossing (darkest sample within 0.14
    of the radius) must be lifted (by ``glare_lift`` of the contrast above the ring's black),
    a dip of at least a quarter of the contrast below the white near the centre (median over
    rays of the brightest sample within 0.14-0.4), and at least ``glare_crossing_arms`` as far
    below it as the arms next to it are (median over rays of the darkest sample within
    0.14-0.3, most rays there crossing an arm). Four arms that do not meet, a dot or a plain
    disk leave the centre white.

    Args:
        prof: (n_theta, n_radii) polar profile of the candidate, grey levels.
        black: Global black of the ring, grey levels.
        contrast: Global white minus black, grey levels.
        params: Detector parameters (``glare_*``).
    """
    crossing = float(prof[:, _B_CROSSING].min())
    if crossing <= black + params.glare_lift * contrast:
        return False  # not lifted: the plain test's verdict stands
    white_near = _median(prof[:, _B_NEAR_WHITE].max(axis=1))
    arms_near = _median(prof[:, _B_NEAR_ARMS].min(axis=1))
    dip = white_near - crossing
    arm_dip = white_near - arms_near
    return bool(
        dip >= 0.25 * contrast
        and arm_dip >= params.glare_min_dip * contrast
        and dip >= params.glare_crossing_arms * arm_dip
    )


def _clip01(x: float) -> float:
    """``float(np.clip(x, 0, 1))`` of a finite number (same value, less overhead)."""
    return float(min(max(float(x), 0.0), 1.0))


def pattern_score(gray: GrayImage, rect: RotatedRect, params: DetectorParams) -> PatternScore:
    """Check the deck pattern around ``rect`` on a polar resampling of ``gray``.

    Base checks (confidence 0 when failed): enough of the ellipse visible, contrast above
    :attr:`~deckland.vision.detector.DetectorParams.min_contrast`, a dark ring on at least
    ``min_ring_rays`` of the rays, a disk inside as white as the square outside (within
    ``max_white_mismatch``), and at least ``min_disk_fraction`` of the disk white. Then the
    verification of the module docstring: the square, the ring's width and the cross where
    they can be seen.

    Args:
        gray: (H, W) uint8 full-resolution image.
        rect: Candidate outer-ring ellipse (full resolution).
        params: Detector parameters.
    """
    hgt, wid = gray.shape
    cx, cy, a, b, c, s = _frame(rect)
    u, v = _U, _V
    mx = (cx + a * u * c - b * v * s).astype(np.float32)
    my = (cy + a * u * s + b * v * c).astype(np.float32)
    inside = (mx >= 0) & (mx <= wid - 1) & (my >= 0) & (my <= hgt - 1)
    vis = inside[:, _B_OUT].all(axis=1) & inside[:, _B_RING].all(axis=1)
    visible = int(np.count_nonzero(vis)) / _N_THETA
    if visible < params.min_visible_fraction:
        return PatternScore(visible, check=PatternCheck.NOT_VISIBLE)
    prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(
        np.float32
    )
    out_ray = _row_median(prof[:, _B_OUT])
    ring_ray = prof[:, _B_RING].min(axis=1)
    white_out = _median(out_ray[vis])
    black_ring = _median(ring_ray[vis])
    contrast = white_out - black_ring
    if contrast < params.min_contrast:
        return PatternScore(visible, white_out, black_ring, check=PatternCheck.LOW_CONTRAST)
    n_vis = int(np.count_nonzero(vis))
    ring_rays = int(np.count_nonzero((out_ray - ring_ray)[vis] > 0.5 * contrast)) / n_vis
    # The disk may be cut by the border: use its samples inside the image, on the rays that
    # keep at least a quarter of their disk stretch.
    disk_in = inside[:, _B_DISK]
    disk_rays = disk_in.sum(axis=1) >= max(3, disk_in.shape[1] // 4)
    if np.count_nonzero(disk_rays) < 3:
        return PatternScore(visible, white_out, black_ring, ring_rays, check=PatternCheck.NO_DISK)
    # Per-ray white and black levels (global ones where the ray's ring is out of the image), so
    # that a shadow across the deck darkens the disk and its reference levels together.
    ray_white = np.where(vis, out_ray, white_out)[disk_rays]
    ray_black = np.where(vis, ring_ray, black_ring)[disk_rays]
    ray_contrast = np.maximum(ray_white - ray_black, 0.25 * contrast)
    disk = np.where(disk_in, prof[:, _B_DISK], -1.0)[disk_rays]
    disk_max = disk.max(axis=1)
    disk_white = _median((disk_max - ray_black) / ray_contrast)
    n_disk = np.count_nonzero(disk_in[disk_rays])
    disk_fraction = float(
        np.count_nonzero(disk > (ray_black + 0.5 * ray_contrast)[:, None]) / n_disk
    )
    # Shadowed white: grey, clearly above the black of the ring and cross.
    lit_fraction = float(
        np.count_nonzero(disk > (ray_black + params.shadow_level * ray_contrast)[:, None]) / n_disk
    )
    cen_in = inside[:, _B_CENTRE]
    centre_dark = (
        (white_out - float(prof[:, _B_CENTRE][cen_in].mean())) / contrast if cen_in.any() else 0.0
    )
    cross_vis = inside[:, _B_CROSS].all(axis=1)
    cross = 0.0
    n_cross_vis = int(np.count_nonzero(cross_vis))
    if n_cross_vis >= 0.75 * _N_THETA:
        ang = prof[:, _B_CROSS].mean(axis=1)
        if n_cross_vis < _N_THETA:
            ang = np.where(cross_vis, ang, float(np.mean(ang[cross_vis])))
        cross = float(2.0 * np.abs(np.mean(ang * _HARMONIC4)) / contrast)
    ring_score = ring_rays
    glared = False
    # The glare-aware tests (only where the plain ones fail): on a deck in the sun, large
    # enough for the levels of each ray to be resolved.
    glare_able = contrast >= params.glare_min_contrast and min(a, b) >= params.glare_min_px
    glare_ok: NDArray[np.bool_] | None = None
    disk_ray = np.where(disk_in, prof[:, _B_DISK], -1.0).max(axis=1)
    if (
        params.glare_min_plain_ring_rays <= ring_rays < params.min_ring_rays and glare_able
    ):
        # A glare spot over part of the ring (the sun's reflection adds light and saturates):
        # there the ring is lifted toward the white around it but stays a dip below both of
        # its sides, measured on each ray against that ray's own levels.
        seen, washed = _glare_ring_rays(
            out_ray, ring_ray, disk_ray, vis, (white_out, black_ring), params
        )
        glare_ok = seen[vis]
        glare_rays = _glare_ring_share(seen, washed, n_vis, params)
        if glare_rays >= params.min_ring_rays:
            glared = True
            ring_score = glare_rays
    # An occluder (a foot, a leg) hides part of the ring: accept fewer ring rays when the
    # cross and its dark centre are plainly there.
    crossed = cross >= params.occluded_min_cross and centre_dark >= 0.5
    white_ok = abs(disk_white - 1.0) <= params.max_white_mismatch
    hard_ok = (
        (
            ring_rays >= params.min_ring_rays
            or glared
            or (crossed and ring_rays >= params.occluded_min_ring_rays)
        )
        and white_ok
        and disk_fraction >= params.min_disk_fraction
    )
    shadowed = False
    if (
        (crossed or visible < 0.95)
        and white_ok
        and (ring_rays < params.min_ring_rays or disk_fraction < params.min_disk_fraction)
    ):
        # A shadow across the deck (the UAV's own, a person's, a leg's): the ring stays
        # black where the square outside turns grey, and the disk turns grey but not black.
        # Required: the cross plainly seen, unless the deck is cut by the image border (the
        # cross's harmonic is then not measurable, the ring and disk checks still hold).
        lvl = params.shadow_level * contrast
        shadow = ((out_ray - ring_ray) > lvl)[vis] & (ring_ray[vis] < black_ring + lvl)
        if glare_ok is not None:  # a shadow on one side of the deck, glare on the other
            shadow |= glare_ok
        shadow_ring_rays = int(np.count_nonzero(shadow)) / n_vis
        shadowed = (
            shadow_ring_rays >= params.min_ring_rays
            and lit_fraction >= params.min_disk_fraction
            and disk_fraction >= params.shadow_min_white_fraction
        )
        if shadowed:
            ring_score = max(ring_score, shadow_ring_rays)
    if not (hard_ok or shadowed):
        failed = PatternCheck.NO_RING if ring_score < params.min_ring_rays else PatternCheck.NO_DISK
        return PatternScore(
            visible, white_out, black_ring, ring_rays, disk_white, disk_fraction, centre_dark,
            cross, check=failed,
        )
    # ---- verification of the parts that can be seen
    parts = _parts_of(vis, inside, min(a, b), params)
    disk_level = _median(disk_max)
    span = max(disk_level - black_ring, 0.25 * contrast)
    ring_width = math.nan
    square_rays = math.nan
    crossing_dark = math.nan
    check = PatternCheck.VERIFIED
    if parts.ring_width:
        dark = np.where(vis, ring_ray + 0.5 * (out_ray - ring_ray), black_ring + 0.5 * contrast)
        ring_width = _ring_width(prof, vis, dark.astype(np.float32))
        if ring_width < params.verify_ring_width[0]:
            check = PatternCheck.THIN_RING
        elif ring_width > params.verify_ring_width[1]:
            check = PatternCheck.WIDE_RING
    if check is PatternCheck.VERIFIED and parts.square:
        # The square is as white as the disk (the same paint), a shadow's grey at least.
        # A small deck's band lies within a pixel or two of the ring's blurred edge: ask less.
        k = params.verify_square_white * min(1.0, 0.3 + min(a, b) / 30.0)
        k = params.shadow_level if shadowed else k
        # Per ray, against that ray's own disk and ring (a shadow darkens them together).
        ray_disk = disk_ray[vis]
        ray_span = np.maximum(ray_disk - ring_ray[vis], 0.25 * contrast)
        square_rays = int(np.count_nonzero(out_ray[vis] >= ring_ray[vis] + k * ray_span)) / n_vis
        if square_rays < params.verify_min_square_rays:
            check = PatternCheck.NO_SQUARE
    if check is PatternCheck.VERIFIED and parts.cross:
        crossing_dark = (disk_level - float(prof[:, _B_CROSSING].min())) / span
        cross_v = cross
        if cross_v < params.verify_min_cross:
            # Seen close and steep, the cross's crossing lies off the ellipse's centre (toward
            # the near side, along the minor axis): look for the arms around shifted centres
            # (for the check only: the confidence keeps the centred harmonic).
            cross_v = max(cross_v, _shifted_cross(gray, rect, contrast))
        crossing_ok = crossing_dark >= params.verify_min_crossing_dark
        if (
            not crossing_ok
            and cross_v >= params.verify_min_cross
            and glare_able
        ):
            # A glare spot near the centre lifts the crossing (and the arms around it) toward
            # the white: it must then be as dark as the arms next to it.
            crossing_ok = _glare_crossing_ok(prof, black_ring, contrast, params)
            glared = glared or crossing_ok
        if cross_v < params.verify_min_cross or not crossing_ok:
            check = PatternCheck.NO_CROSS
        elif not shadowed:
            # Seen whole, the cross meets every circle of the disk in four arms:
            # a three- or five-spoke wheel, a Y or a star is not the deck.
            arms = _arm_count(prof, disk_level, black_ring)
            if arms != 4 and glare_able:
                # A glare spot lifts the arms under it above the global midpoint: count them
                # against the levels around each angle, when an arm is seen lifted.
                arm_black = prof[:, _B_ARM_COUNT].mean(axis=1)[_ARM_WINDOW].min(axis=1)
                if float(arm_black.max()) > black_ring + params.glare_lift * contrast:
                    arms = _arm_count(
                        prof, disk_level, black_ring, params.glare_min_dip * contrast
                    )
                    glared = glared or arms == 4
            if arms != 4:
                check = PatternCheck.NO_CROSS
    cross_seen = parts.cross
    small = min(a, b) < params.verify_cross_min_px
    if check is PatternCheck.VERIFIED and not parts.cross and not small:
        # Cut by the border: the cross cannot be checked whole, but any 150 deg of the disk
        # hold a part of at least one arm (a ray from near the centre meets it), and 180 deg
        # two arms: with two seen, the visible part of the pattern is verified.
        arms_in = inside[:, _B_ARMS].all(axis=1)
        if np.count_nonzero(arms_in) / _N_THETA >= 150.0 / 360.0:
            mid = ring_ray + 0.5 * (out_ray - ring_ray)
            arm_lvl = np.where(vis, mid, black_ring + 0.5 * contrast)
            is_arm = np.zeros(_N_THETA, dtype=bool)
            is_arm[arms_in] = prof[arms_in, _B_ARMS].min(axis=1) < arm_lvl[arms_in]
            if not is_arm.any():
                check = PatternCheck.NO_CROSS
            else:
                runs = int(np.count_nonzero(is_arm & ~is_arm[_PREV_THETA]))
                cross_seen = runs >= 2
    if check is PatternCheck.VERIFIED and not (parts.square and cross_seen):
        check = PatternCheck.UNVERIFIED
    if check.passed and ring_score < 1.0:
        # Accepted with a few rays short of the ring (a glare spot lifting part of it, a
        # shadow greying the square beside it): for the confidence, a ray shows the ring
        # where any of the ring tests sees it.
        ring_score = max(
            ring_score,
            _ring_share_any(out_ray, ring_ray, disk_ray, vis, (white_out, black_ring),
                            glare_able, params),
        )
    t_ring = (ring_score - params.min_ring_rays) / max(1e-6, 1.0 - params.min_ring_rays)
    t_white = 1.0 - abs(disk_white - 1.0) / params.max_white_mismatch
    t_centre = _clip01(centre_dark)
    t_cross = _clip01(cross / 0.3)
    if (
        check.passed
        and min(a, b) >= params.glare_min_px
        and (t_cross < 1.0 or t_centre < 1.0)
        and (n_cross_vis < _N_THETA or centre_dark < 0.5 or cross < params.verify_min_cross)
    ):
        # The centred measures miss a cross cut by the border or seen off the ellipse's
        # centre (close and oblique: the centre then is not dark, or the arms' harmonic is
        # weak): score the cross about the centre that shows it best. Only on a deck close
        # enough for that shift to matter (the glare-aware tests' size: a small deck's
        # centre lies within a pixel or two of the ellipse's).
        best_cross, best_centre = _cross_at_best_centre(gray, rect, white_out, contrast)
        t_cross = max(t_cross, _clip01(best_cross / 0.3))
        t_centre = max(t_centre, _clip01(best_centre))
    t_contrast = _clip01(contrast / (3.0 * params.min_contrast))
    base_conf = _clip01(
        (0.5 + 0.5 * t_ring)
        * (0.5 + 0.5 * t_white)
        * (0.6 + 0.4 * t_contrast)
        * (0.55 + 0.25 * t_cross + 0.2 * t_centre)
        * (0.7 + 0.3 * visible)  # a deck cut by the border is fitted on an arc only
        * (0.8 if shadowed else 1.0)  # the shadow path's checks are looser
    )
    conf = 0.0
    if check is PatternCheck.VERIFIED:
        conf = base_conf
    elif check is PatternCheck.UNVERIFIED:
        conf = min(base_conf, params.unverified_max_confidence)
    return PatternScore(
        visible,
        white_out,
        black_ring,
        ring_rays,
        disk_white,
        disk_fraction,
        centre_dark,
        cross,
        conf,
        ring_width,
        square_rays,
        crossing_dark,
        check,
        base_conf,
        ring_score,
        glared,
    )
