"""Border-cut decks under glare (vision.pattern's best-centre cross score, the detector's
broken border arcs).

Oracles: synthetic decks with their exact outer ellipse (``test_detector_synthetic.render``),
placed so that the image border cuts the ring, with the renderer's saturating glare spot
(``test_pattern_glare.with_glare``); the dataset's matching rule at the mission's floor. The
cross score is checked against itself: a cross drawn off the ellipse's centre, or cut by the
border, scores as the same cross drawn centred and whole. Look-alikes cut by the border and
glare on a deck-less ground must stay below the floor.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from test_detector_synthetic import render
from test_pattern_glare import FLOOR, ON, _found, _glare_px, _paper, _ring, with_glare

import deckland.vision.detector as detector_mod
import deckland.vision.pattern as pattern_mod
from deckland.vision.pattern import _cross_at_best_centre, pattern_score

# (distance m, tilt deg, deck centre px, glare centre's distance from the deck centre m,
# bearing rad, peak grey levels): decks 1.6-2 m away whose ring the bottom or right border cuts.
CASES = [
    (dist, tilt, centre, glare)
    for dist in (1.6, 2.0)
    for tilt in (25.0, 40.0)
    for centre in ((320.0, 300.0), (320.0, 330.0), (560.0, 300.0))
    for glare in ((0.3, 0.7, 180.0), (0.5, 2.5, 220.0), (0.45, 4.0, 250.0), (0.2, 1.5, 150.0))
]


def _case(dist, tilt, centre, glare):
    frame = render(dist, tilt, 20.0, centre_px=centre, rng=np.random.default_rng(1),
                   white=240, black=30)
    r_m, bearing, peak = glare
    img = with_glare(frame.image, frame.homography,
                     (r_m * math.cos(bearing), r_m * math.sin(bearing)), dist, peak)
    return frame, img


def _without_new_tests(monkeypatch) -> None:
    """The detector as before these tests: centred cross score, plain ring count, no broken
    border arcs."""
    monkeypatch.setattr(pattern_mod, "_cross_at_best_centre", lambda *a: (0.0, 0.0))
    monkeypatch.setattr(pattern_mod, "_ring_share_any", lambda *a: 0.0)
    monkeypatch.setattr(detector_mod.ContourCandidates, "broken_border_arcs", lambda self: [])


def test_border_cut_glare_recall_at_the_floor(monkeypatch) -> None:
    """48 border-cut decks with glare: 35 found at the floor (24 before), none lost."""
    frames = [_case(*c) for c in CASES]
    assert all(pattern_score(img, f.outer, ON.params).visible < 1.0 for f, img in frames)
    after = [_found(ON, img, f.outer) for f, img in frames]
    _without_new_tests(monkeypatch)
    before = [_found(ON, img, f.outer) for f, img in frames]
    assert sum(after) >= 35
    assert sum(before) <= 24
    assert all(a or not b for a, b in zip(after, before, strict=True))  # none lost


def _cross_paper(shift_px: tuple[float, float], cut_rows: int = 0) -> np.ndarray:
    """A ring of radius 75 px at (320, 180) with a black cross centred ``shift_px`` off it."""
    img = _ring(_paper())
    cx, cy = 320.0 + shift_px[0], 180.0 + shift_px[1]
    for ang in (0.6, 0.6 + math.pi / 2):
        dx, dy = 52.0 * math.cos(ang), 52.0 * math.sin(ang)
        cv2.line(img, (round(cx - dx), round(cy - dy)), (round(cx + dx), round(cy + dy)),
                 25.0, 14, cv2.LINE_AA)
    out = np.clip(np.rint(cv2.GaussianBlur(img, (0, 0), 0.7)), 0, 255).astype(np.uint8)
    if cut_rows:
        out = np.ascontiguousarray(out[:-cut_rows])  # the bottom border cuts the deck
    return out


RECT = ((320.0, 180.0), (150.0, 150.0), 0.0)


def test_best_centre_scores_a_shifted_cross_as_a_centred_one() -> None:
    """A cross 0.15 of the radius off the ellipse's centre scores as one drawn centred."""
    h0, c0 = _cross_at_best_centre(_cross_paper((0.0, 0.0)), RECT, 240.0, 215.0)
    h1, c1 = _cross_at_best_centre(_cross_paper((11.25, -11.25)), RECT, 240.0, 215.0)
    assert h0 > 0.3 and c0 > 0.9  # the arms plainly there, the crossing black
    assert h1 == pytest.approx(h0, rel=0.1)
    assert c1 > 0.9
    centred = pattern_score(_cross_paper((11.25, -11.25)), RECT, ON.params)
    assert centred.cross < 0.8 * h1  # the centred harmonic misses it


def test_best_centre_fits_the_cross_of_a_disk_cut_by_the_border() -> None:
    """With the disk cut 0.4 of the radius below its centre, the least-squares harmonic on the
    angles in view matches the whole cross's (the centred measure cannot be taken)."""
    h0, _ = _cross_at_best_centre(_cross_paper((0.0, 0.0)), RECT, 240.0, 215.0)
    cut = _cross_paper((0.0, 0.0), cut_rows=360 - 210)  # rows up to 0.4 R below the centre
    h1, c1 = _cross_at_best_centre(cut, RECT, 240.0, 215.0)
    assert h1 == pytest.approx(h0, rel=0.15)
    assert c1 > 0.9
    assert pattern_score(cut, RECT, ON.params).cross == 0.0


def test_best_centre_needs_half_the_angles_in_view() -> None:
    """A disk mostly outside the frame (cut 0.3 of the radius above its centre) gives no
    score (0, 0) rather than a guess."""
    cut = _cross_paper((0.0, 0.0), cut_rows=360 - 158)
    assert _cross_at_best_centre(cut, RECT, 240.0, 215.0) == (0.0, 0.0)


@pytest.mark.parametrize("cut_rows", [120, 150])
def test_look_alike_cut_by_the_border_under_glare_stays_below_the_floor(cut_rows) -> None:
    """The pattern without its cross, cut by the bottom border, glare on its ring."""
    img = _glare_px(_ring(_paper()), 260.0, 140.0, 35.0, 200.0)[:-cut_rows]
    d = ON.detect(np.ascontiguousarray(img))
    assert d is None or d.confidence < FLOOR


@pytest.mark.parametrize("peak", [150.0, 255.0])
def test_glare_at_the_border_without_a_deck_gives_no_detection(peak) -> None:
    rng = np.random.default_rng(5)
    ground = 110.0 + cv2.GaussianBlur(
        rng.normal(0.0, 25.0, (360, 640)).astype(np.float32), (0, 0), 3.0
    )
    for u, v in ((320.0, 355.0), (630.0, 180.0), (5.0, 5.0)):
        for sig in (20.0, 60.0):
            assert ON.detect(_glare_px(ground, u, v, sig, peak)) is None


def test_small_candidates_keep_the_centred_cross_score(monkeypatch) -> None:
    """Below ``glare_min_px`` (a far deck, whose centre lies within a pixel or two of the
    ellipse's, or a small look-alike) the confidence is the centred measures' alone."""
    frame = render(9.0, 40.0, 20.0, centre_px=(320.0, 350.0), rng=np.random.default_rng(1))
    assert min(frame.outer[1]) / 2.0 < ON.params.glare_min_px
    after = pattern_score(frame.image, frame.outer, ON.params)
    monkeypatch.setattr(pattern_mod, "_cross_at_best_centre", lambda *a: (1.0, 1.0))
    assert pattern_score(frame.image, frame.outer, ON.params).confidence == after.confidence
    assert after.check.passed
