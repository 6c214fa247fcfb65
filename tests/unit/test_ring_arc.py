"""The ring continued from its visible arc (deckland.vision.ring_arc), on analytic rings."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pytest

from deckland.sim.deck import DeckGeometry, deck_texture
from deckland.vision.features import Ellipse
from deckland.vision.ring_arc import (
    EdgePoints,
    RingArcParams,
    _solve_sym3,
    band_support,
    boundary_gap_px,
    edge_points,
    extends_beyond_frame,
    fit_ring_arc,
    guess_box_px,
)
from deckland.vision.tracker import DeckTracker, SearchMode

SHAPE = (360, 640)


def ring_image(ell: Ellipse, inner_ratio: float = 0.8, ss: int = 4) -> np.ndarray:
    """White deck, black ring between ``ell`` and ``inner_ratio`` of it (4x4 supersampled)."""
    h, w = SHAPE
    ys, xs = np.mgrid[0:h * ss, 0:w * ss]
    x = (xs + 0.5) / ss - 0.5  # pixel centres at integer coordinates
    y = (ys + 0.5) / ss - 0.5
    th = math.radians(ell.angle_deg)
    dx, dy = x - ell.center_px[0], y - ell.center_px[1]
    ex, ey = math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy
    q = (ex / (0.5 * ell.axes_px[0])) ** 2 + (ey / (0.5 * ell.axes_px[1])) ** 2
    ring = (q <= 1.0) & (q > inner_ratio**2)
    big = np.where(ring, 30.0, 250.0).astype(np.float32)
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).round().astype(np.uint8)


TRUE = Ellipse((470.0, 200.0), (520.0, 470.0), 12.0)  # cut by the right, top and bottom


def test_extends_beyond_frame() -> None:
    assert extends_beyond_frame(TRUE, SHAPE)
    assert not extends_beyond_frame(Ellipse((320.0, 180.0), (200.0, 150.0), 0.0), SHAPE)


@pytest.mark.parametrize("shift, grow", [((12.0, -9.0), 1.03), ((-15.0, 6.0), 0.97),
                                         ((0.0, 0.0), 1.0)])
def test_fit_recovers_the_centre_from_a_perturbed_guess(
        shift: tuple[float, float], grow: float) -> None:
    img = ring_image(TRUE)
    guess = Ellipse((TRUE.center_px[0] + shift[0], TRUE.center_px[1] + shift[1]),
                    (TRUE.axes_px[0] * grow, TRUE.axes_px[1] * grow), TRUE.angle_deg)
    fit = fit_ring_arc(img, guess)
    assert fit is not None
    err = math.hypot(fit.ellipse.center_px[0] - TRUE.center_px[0],
                     fit.ellipse.center_px[1] - TRUE.center_px[1])
    assert err < 1.0
    assert fit.ellipse.axes_px[0] == pytest.approx(TRUE.axes_px[0], rel=0.01)
    assert fit.support >= 0.9 and fit.rms_px < 1.0 and fit.arc_deg > 60.0


def test_no_fit_without_a_ring() -> None:
    blank = np.full(SHAPE, 120, np.uint8)
    assert fit_ring_arc(blank, TRUE) is None
    # a straight black-white edge where the ring's arc is predicted: no ellipse fits it
    edge = np.full(SHAPE, 250, np.uint8)
    edge[:, 300:] = 30
    assert fit_ring_arc(edge, TRUE) is None
    # the ring's inner edge has the other polarity: a guess on it (0.8 of the ring) finds
    # nothing within its band
    inner = Ellipse(TRUE.center_px, (TRUE.axes_px[0] * 0.8, TRUE.axes_px[1] * 0.8),
                    TRUE.angle_deg)
    assert fit_ring_arc(ring_image(TRUE), inner, RingArcParams(band_frac=0.05)) is None


def test_a_guess_too_far_off_is_refused() -> None:
    img = ring_image(TRUE)
    far = Ellipse((TRUE.center_px[0] - 150.0, TRUE.center_px[1]), TRUE.axes_px, TRUE.angle_deg)
    assert fit_ring_arc(img, far) is None


def deck_image(center_px: tuple[float, float], ring_diameter_px: float, angle_deg: float
               ) -> tuple[np.ndarray, Ellipse]:
    """The simulator's deck pattern seen straight down (a similarity), and its outer circle."""
    geo = DeckGeometry()
    px_per_m = 400.0
    tex = deck_texture(geo, px_per_m, white=250, black=30)
    c_tex = 0.5 * (tex.shape[1] - 1)  # the deck centre (texel centres at integer indices)
    s = ring_diameter_px / (geo.circle_outer_diameter_m * px_per_m)
    th = math.radians(angle_deg)
    rot = s * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    t = np.asarray(center_px) - rot @ np.array([c_tex, c_tex])
    M = np.hstack([rot, t[:, None]])
    img = cv2.warpAffine(tex, M, (SHAPE[1], SHAPE[0]), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=90)
    return img, Ellipse((float(center_px[0]), float(center_px[1])),
                        (ring_diameter_px, ring_diameter_px), 0.0)


def test_tracker_continues_a_ring_cut_by_the_border() -> None:
    """The deck growing and sliding out of the frame (a descent): the contour search finds it
    while it fits, then the tracker continues it from its arc (SearchMode.ARC) to a pixel."""
    tracker = DeckTracker()
    searches = []
    find0 = tracker.detector.find_in_roi

    def find(*args: Any, **kwargs: Any) -> Any:
        searches.append(len(modes))
        return find0(*args, **kwargs)

    tracker.detector.find_in_roi = find  # type: ignore[method-assign]
    modes, errs = [], []
    for i in range(16):
        img, ell = deck_image((320.0 + 6.0 * i, 180.0 + 1.5 * i), 150.0 + 25.0 * i, 10.0)
        det = tracker.update(img, i / 30.0)
        modes.append(tracker.last_mode)
        errs.append(math.inf if det is None else math.hypot(
            det.center_px[0] - ell.center_px[0], det.center_px[1] - ell.center_px[1]))
        if tracker.last_mode is SearchMode.ARC:
            assert det is not None and not det.verified and det.arc_fit
            assert det.confidence == tracker.continuation_confidence
        if det is not None and det.arc_fit:  # continued or refitted: at least that confidence
            assert det.confidence >= tracker.continuation_confidence

    assert modes[0] is not SearchMode.ARC  # found whole at first
    first_arc = modes.index(SearchMode.ARC)  # continued once cut
    assert modes[first_arc:] == [SearchMode.ARC] * (16 - first_arc)
    # the frame whose window search first fails on the cut ring continues it from the
    # track's prediction; the next ones continue it without a window search
    assert first_arc in searches
    assert not any(i in searches for i in range(first_arc + 1, 16))
    assert max(errs[1:]) < 1.5
    # off: the same frames lose the ring
    off = DeckTracker(continuation_min_minor_px=0.0)
    lost = 0
    for i in range(16):
        img, _ = deck_image((320.0 + 6.0 * i, 180.0 + 1.5 * i), 150.0 + 25.0 * i, 10.0)
        lost += off.update(img, i / 30.0) is None
    assert lost > 0


def test_a_refitted_cut_ring_has_at_least_the_continuation_confidence() -> None:
    """A cut ring the contour search finds unverified at a low confidence (0.3) and the
    tracker refits to its arc is as well supported as a continued one: its confidence is
    raised to ``continuation_confidence``; a whole ring keeps the contour's confidence."""
    from deckland.vision.detector import DeckDetector

    class LowConfidence(DeckDetector):
        def find_in_roi(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            found = super().find_in_roi(*args, **kwargs)
            return None if found is None else (0.3, *tuple(found[1:]))

    tracker = DeckTracker(detector=LowConfidence())
    refitted, whole = [], []
    for i in range(12):
        img, _ = deck_image((320.0 + 6.0 * i, 180.0 + 1.5 * i), 150.0 + 25.0 * i, 10.0)
        det = tracker.update(img, i / 30.0)
        if det is None or tracker.last_mode is not SearchMode.ROI:
            continue
        (refitted if det.arc_fit else whole).append(det.confidence)
    assert refitted and all(c == tracker.continuation_confidence for c in refitted)
    assert whole and all(c <= 0.3 for c in whole)


def test_continuation_follows_the_centre_out_of_the_view_then_stops() -> None:
    """The deck sliding sideways out of the frame at close range, the contour search blinded
    after the first frame: the ring is continued from its arc while its centre is in view and
    on, out of the image, while the arc still fixes it (within ``continuation_center_margin``
    semi-minor axes of the border), then lost (an arc alone, farther out, is no deck); with
    the margin 0 it is lost as soon as its centre leaves the image."""
    from deckland.vision.detector import DeckDetector

    def slide(margin: float) -> tuple[list[float], list[float], list[bool]]:
        class FirstFrameOnly(DeckDetector):
            calls = 0

            def find_in_roi(self, *args, **kwargs):  # type: ignore[no-untyped-def]
                FirstFrameOnly.calls += 1
                return (super().find_in_roi(*args, **kwargs) if FirstFrameOnly.calls == 1
                        else None)

        tracker = DeckTracker(detector=FirstFrameOnly(), continuation_center_margin=margin)
        inside, out_near, out_far = [], [], []
        for i in range(42):
            cx = 320.0 + 16.0 * i
            img, _ = deck_image((cx, 180.0), 420.0, 10.0)
            det = tracker.update(img, i / 30.0)
            if i == 0:
                assert det is not None and not det.arc_fit
                continue
            err = math.inf if det is None or not det.arc_fit else abs(det.center_px[0] - cx)
            if cx < SHAPE[1] - 30.0:
                inside.append(err)
            elif SHAPE[1] + 10.0 < cx < SHAPE[1] + 60.0:
                out_near.append(err)
            elif cx > SHAPE[1] + 0.5 * 420.0 * margin + 10.0:
                out_far.append(det is not None)
        return inside, out_near, out_far

    inside, out_near, out_far = slide(1.0)
    assert inside and max(inside) < 2.0
    assert out_near and max(out_near) < 3.0  # the centre 10-60 px outside: still to 3 px
    assert out_far and not any(out_far)
    inside, out_near, out_far = slide(0.0)
    assert inside and max(inside) < 2.0
    assert out_near and all(e == math.inf for e in out_near)
    assert out_far and not any(out_far)


def test_arc_fit_flag_is_a_bool() -> None:
    from deckland.messages import DeckDetection

    with pytest.raises(TypeError, match="arc_fit"):
        DeckDetection(0.0, np.zeros(2), np.ones(2), 0.0, 0.5, np.zeros((5, 2)),
                      arc_fit="yes")  # type: ignore[arg-type]


def test_band_support_ranks_the_true_ring_first() -> None:
    img = ring_image(TRUE)
    near = Ellipse((TRUE.center_px[0] + 5.0, TRUE.center_px[1]), TRUE.axes_px, TRUE.angle_deg)
    small = Ellipse(TRUE.center_px, (TRUE.axes_px[0] * 0.7, TRUE.axes_px[1] * 0.7),
                    TRUE.angle_deg)
    pts = edge_points(img, guess_box_px(TRUE))
    s_true, s_near, s_small = (band_support(pts, g) for g in (TRUE, near, small))
    assert s_true >= s_near > s_small
    assert s_small < 0.2 * s_true  # the ring's inner edge (0.8 of it) has the other polarity
    # the fit is the same whether it extracts its own edge points or is handed them (the
    # grid of its own window)
    a = fit_ring_arc(img, near)
    b = fit_ring_arc(img, near, points=edge_points(img, guess_box_px(near)))
    assert a is not None and b is not None and a.ellipse == b.ellipse


def _sampson_band_count(pts: EdgePoints, guess: Ellipse, band_px: float,
                        min_polarity: float) -> int:
    """Brute force over every point: Sampson distance within the band, outward gradient."""
    a, b = 0.5 * guess.axes_px[0], 0.5 * guess.axes_px[1]
    th = math.radians(guess.angle_deg)
    ct, st = math.cos(th), math.sin(th)
    dx, dy = pts.x_px - guess.center_px[0], pts.y_px - guess.center_px[1]
    ex, ey = ct * dx + st * dy, -st * dx + ct * dy
    q = (ex / a) ** 2 + (ey / b) ** 2
    gx_e, gy_e = 2.0 * ex / a**2, 2.0 * ey / b**2
    gx, gy = ct * gx_e - st * gy_e, st * gx_e + ct * gy_e
    g = np.hypot(gx, gy)
    dist = (q - 1.0) / g
    pol = (pts.ux * gx + pts.uy * gy) / g
    return int(((np.abs(dist) <= band_px) & (pol >= min_polarity)).sum())


@pytest.mark.parametrize("aspect, angle", [(1.0, 0.0), (0.6, 30.0), (0.3, -70.0)])
def test_band_support_prefilter_is_exact(aspect: float, angle: float) -> None:
    # points spread over the whole plane with random gradient directions: the prefilter on
    # the normalized radius (2 * band_frac) must never drop a point of the band
    rng = np.random.default_rng(7)
    n = 40000
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    pts = EdgePoints(rng.uniform(-200.0, 840.0, n), rng.uniform(-200.0, 560.0, n),
                     np.cos(phi), np.sin(phi))
    guess = Ellipse((320.0, 180.0), (400.0, 400.0 * aspect), angle)
    p = RingArcParams(min_polarity=-1.0)  # every direction counts: the band alone
    band = p.band_frac * 0.5 * min(guess.axes_px)
    assert band_support(pts, guess, p) == _sampson_band_count(pts, guess, band, -1.0)
    assert band_support(pts, guess) == _sampson_band_count(pts, guess, band, 0.8)


def test_symmetric_solve_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.normal(size=(3, 3))
        m = a @ a.T + 0.1 * np.eye(3)
        r = rng.normal(size=3)
        got = _solve_sym3(m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2],
                          (float(r[0]), float(r[1]), float(r[2])))
        assert got is not None
        np.testing.assert_allclose(got, np.linalg.solve(m, r), rtol=1e-9, atol=1e-9)
    assert _solve_sym3(1.0, 1.0, 0.0, 1.0, 0.0, 0.0, (1.0, 0.0, 0.0)) is None


def test_edge_points_threshold_matches_the_float_magnitude() -> None:
    img = ring_image(TRUE)
    img = cv2.add(img, np.random.default_rng(1).integers(0, 40, img.shape, np.uint8))
    p = RingArcParams()
    pts = edge_points(img, (0, 0, SHAPE[1], SHAPE[0]), p)
    gx, gy = cv2.spatialGradient(img, ksize=3)
    k = p.stride_px
    mag = np.hypot(gx.astype(np.float64), gy.astype(np.float64))[1:-1:k, 1:-1:k]
    assert pts.x_px.size == int((mag >= p.min_gradient).sum()) > 100
    np.testing.assert_allclose(np.hypot(pts.ux, pts.uy), 1.0, atol=1e-6)


def test_boundary_gap_is_the_distance_between_the_curves() -> None:
    """Analytic: a circle of radius r moved by d has its farthest point from the other inside
    it, on the line of the move, at radius r - d, where the circle's Sampson distance is
    d (2r - d) / (2 (r - d)); the gap does not depend on how an ellipse is parameterized."""
    r, d = 100.0, 3.0
    a = Ellipse((300.0 + d, 180.0), (2 * r, 2 * r), 0.0)
    b = Ellipse((300.0, 180.0), (2 * r, 2 * r), 0.0)
    assert boundary_gap_px(a, b) == pytest.approx(d * (2 * r - d) / (2 * (r - d)), rel=1e-9)
    assert boundary_gap_px(b, b) == pytest.approx(0.0, abs=1e-12)
    e = Ellipse((320.0, 170.0), (260.0, 200.0), 20.0)
    swapped = Ellipse((320.0, 170.0), (200.0, 260.0), 110.0)  # the same ellipse
    wrapped = Ellipse((320.0, 170.0), (260.0, 200.0), 200.0)
    assert boundary_gap_px(e, swapped) == pytest.approx(0.0, abs=1e-9)
    assert boundary_gap_px(e, wrapped) == pytest.approx(0.0, abs=1e-9)
    grown = Ellipse((320.0, 170.0), (266.0, 206.0), 20.0)  # each semi-axis 3 px longer
    assert 2.9 < boundary_gap_px(e, grown) < 3.1


def _refit_calls(tracker: DeckTracker, monkeypatch: pytest.MonkeyPatch
                 ) -> tuple[list[list[Ellipse]], list[tuple[float, float] | None]]:
    """The hypotheses fitted in each window-search frame of the growing, sliding deck, and
    the detected centres."""
    import deckland.vision.tracker as tracker_mod

    fitted: list[Ellipse] = []
    fit0 = tracker_mod.fit_ring_arc

    def fit(gray: np.ndarray, guess: Ellipse, *args: Any, **kwargs: Any) -> Any:
        fitted.append(guess)
        return fit0(gray, guess, *args, **kwargs)

    monkeypatch.setattr(tracker_mod, "fit_ring_arc", fit)
    per_frame, centres = [], []
    for i in range(12):
        img, _ = deck_image((320.0 + 6.0 * i, 180.0 + 1.5 * i), 150.0 + 25.0 * i, 10.0)
        fitted.clear()
        det = tracker.update(img, i / 30.0)
        if tracker.last_mode is SearchMode.ROI and det is not None and det.arc_fit:
            per_frame.append(list(fitted))
            centres.append(det.center_px)
    return per_frame, centres


def test_a_refit_fits_the_prediction_only_where_it_disagrees(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A cut ring the window search found is refitted from its contour fit alone when the
    track's prediction lies within ``refit_agree_px`` of it, from both otherwise; the one fit
    lands where the two did."""
    both, centres_both = _refit_calls(DeckTracker(refit_agree_px=0.0), monkeypatch)
    assert both and all(len(f) == 2 for f in both)
    one, centres_one = _refit_calls(DeckTracker(refit_agree_px=1e6), monkeypatch)
    assert len(one) == len(both) and all(len(f) == 1 for f in one)
    for (x0, y0), (x1, y1) in zip(centres_both, centres_one, strict=True):
        assert math.hypot(x1 - x0, y1 - y0) < 0.5
    default = DeckTracker()
    frames, _ = _refit_calls(default, monkeypatch)
    for f in frames:  # two fits only where the prediction is farther than the tolerance
        assert len(f) == 1 or boundary_gap_px(f[0], f[1]) > default.refit_agree_px
    with pytest.raises(ValueError, match="refit_agree_px"):
        DeckTracker(refit_agree_px=-1.0)
