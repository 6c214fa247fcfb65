"""Glare-aware pattern verification (vision.pattern): a sun glare spot over part of the deck.

Oracles: synthetic decks with their exact outer ellipse (``test_detector_synthetic.render``),
with an additive, saturating Gaussian glare spot placed at a known point of the deck (the
renderer's glare model: light added, then clipped at 255); the same frames checked with the
glare-aware tests switched off (``glare_min_contrast`` out of reach: the plain tests alone)
must fail where the glare-aware check passes. Look-alikes under the same glare, a glare spot
with no deck, and a ring broken open (no glare) must still be rejected, for their reason.
``_glare_ring_rays`` is checked on hand-built ray levels whose answer follows from its rules.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from test_detector_synthetic import F_PX, render

from deckland.eval.detector_eval import EllipseGuess, EllipseLabel, LabelKind, matches
from deckland.sim.deck import DeckGeometry, texture_px_to_deck_m
from deckland.vision import DeckDetector, DetectorParams
from deckland.vision.pattern import PatternCheck, _glare_ring_rays, pattern_score

ON = DeckDetector()
OFF = DeckDetector(dataclasses.replace(ON.params, glare_min_contrast=1e9))
#: The mission's confidence floor (MissionConfig.min_detection_confidence).
FLOOR = 0.5
GLARE_SIGMA_M = 0.25  # the simulator's glare_radius_m


def with_glare(
    image: np.ndarray, homography: np.ndarray, at_m: tuple[float, float], distance_m: float,
    peak: float,
) -> np.ndarray:
    """``image`` plus a saturating Gaussian spot centred on deck point ``at_m`` (metres)."""
    tex_from_deck = np.linalg.inv(texture_px_to_deck_m(DeckGeometry(), 400.0))
    p = homography @ tex_from_deck @ np.array([at_m[0], at_m[1], 1.0])
    u, v = p[0] / p[2], p[1] / p[2]
    sig = GLARE_SIGMA_M * F_PX / distance_m
    yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    spot = peak * np.exp(-0.5 * ((xx - u) ** 2 + (yy - v) ** 2) / sig**2)
    return np.clip(np.rint(image.astype(np.float64) + spot), 0, 255).astype(np.uint8)


def _found(det: DeckDetector, image: np.ndarray, outer) -> bool:
    """Whether ``det`` finds the deck (dataset matching rule) at the mission's floor."""
    d = det.detect(image)
    if d is None or d.confidence < FLOOR:
        return False
    lab = EllipseLabel("f", LabelKind.ELLIPSE, outer[0], outer[1], outer[2])
    return matches(lab, EllipseGuess(tuple(d.center_px), tuple(d.axes_px), d.angle_deg))


# (distance m, glare centre's distance from the deck centre m, bearing rad, peak grey levels):
# 1.8-3 m above the deck, the spot on the ring (0.45-0.5 m) or between centre and ring.
RING_GLARE = [
    (1.8, 0.45, 0.7, 200.0),
    (1.8, 0.5, 0.7, 250.0),
    (2.2, 0.5, 2.5, 200.0),
    (2.2, 0.45, 4.0, 250.0),
    (3.0, 0.5, 0.7, 250.0),
]
CENTRE_GLARE = [(1.8, 0.2, 0.7, 200.0), (2.2, 0.0, 0.7, 150.0), (3.0, 0.2, 5.0, 150.0)]


@pytest.mark.parametrize("case", RING_GLARE + CENTRE_GLARE)
def test_glare_over_part_of_the_deck_verified_after_failing_before(case) -> None:
    dist, r_m, bearing, peak = case
    frame = render(dist, 10.0, 20.0, rng=np.random.default_rng(1), white=240, black=30)
    img = with_glare(
        frame.image, frame.homography, (r_m * math.cos(bearing), r_m * math.sin(bearing)),
        dist, peak,
    )
    after = pattern_score(img, frame.outer, ON.params)
    before = pattern_score(img, frame.outer, OFF.params)
    assert after.check is PatternCheck.VERIFIED and after.glare
    assert after.confidence >= FLOOR
    assert before.confidence < FLOOR  # the plain tests reject it or score it under the floor
    assert _found(ON, img, frame.outer)
    assert not _found(OFF, img, frame.outer)


def test_no_glare_no_change() -> None:
    """Without glare the plain tests pass and the glare-aware ones never run."""
    frame = render(2.2, 10.0, 20.0, rng=np.random.default_rng(1), white=240, black=30)
    after = pattern_score(frame.image, frame.outer, ON.params)
    assert after == pattern_score(frame.image, frame.outer, OFF.params)
    assert after.check is PatternCheck.VERIFIED and not after.glare


def test_glare_saturating_the_crossing_cannot_verify_it() -> None:
    """A spot that saturates the crossing itself leaves nothing to see: not verified."""
    frame = render(2.2, 10.0, 20.0, rng=np.random.default_rng(1), white=240, black=30)
    img = with_glare(frame.image, frame.homography, (0.0, 0.0), 2.2, 250.0)
    assert pattern_score(img, frame.outer, ON.params).check is PatternCheck.NO_CROSS


# ---- look-alikes under glare: drawn on paper with the ring's outer edge RECT (radius 75 px)

RECT = ((320.0, 180.0), (150.0, 150.0), 0.0)


def _paper(level: float = 240.0) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.full((360, 640), level, np.float32) + rng.normal(0, 2.0, (360, 640)).astype(
        np.float32
    )


def _ring(img: np.ndarray, width_frac: float = 0.2, black: float = 25.0) -> np.ndarray:
    r = 75
    cv2.circle(img, (320, 180), r, black, -1, cv2.LINE_AA)
    cv2.circle(img, (320, 180), round(r * (1 - width_frac)), 240.0, -1, cv2.LINE_AA)
    return img


def _spokes(img: np.ndarray, n: int, black: float = 25.0) -> np.ndarray:
    for k in range(n):
        a = 2.0 * math.pi * k / n + 0.3
        p1 = (int(320 + 60 * math.cos(a)), int(180 + 60 * math.sin(a)))
        cv2.line(img, (320, 180), p1, black, 15, cv2.LINE_AA)
    return img


def _glare_px(img: np.ndarray, u: float, v: float, sigma_px: float, peak: float) -> np.ndarray:
    """``img`` (float) plus a saturating Gaussian spot at pixel (u, v), as uint8."""
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    spot = peak * np.exp(-0.5 * ((xx - u) ** 2 + (yy - v) ** 2) / sigma_px**2)
    out = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.7) + spot
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


# The spot over the ring's upper-left (where the deck's ring fails without the glare tests).
ON_RING = (320.0 - 60.0, 180.0 - 40.0, 35.0, 200.0)


@pytest.mark.parametrize(
    ("draw", "reason"),
    [
        (lambda: _ring(_paper()), PatternCheck.NO_CROSS),  # the pattern without its cross
        (lambda: _spokes(_ring(_paper()), 3), PatternCheck.NO_CROSS),  # a 3-spoke wheel
        (lambda: _spokes(_ring(_paper()), 5), PatternCheck.NO_CROSS),  # a 5-spoke wheel
        # glare breaks a thin outline's or a dot's ring: rejected before the cross is reached
        (lambda: _ring(_paper(), 0.02), PatternCheck.NO_RING),  # an outline
        (lambda: _ring(_paper(), 0.99), PatternCheck.NO_RING),  # a dot
    ],
    ids=["no_cross", "wheel3", "wheel5", "outline", "dot"],
)
def test_look_alikes_under_glare_are_still_rejected(draw, reason) -> None:
    img = _glare_px(draw(), *ON_RING)
    assert pattern_score(img, RECT, ON.params).check is reason
    assert ON.detect(img) is None


def test_four_spokes_under_the_same_glare_verify() -> None:
    """The control of the look-alike test: four spokes through the centre are the cross."""
    img = _glare_px(_spokes(_ring(_paper()), 4), *ON_RING)
    score = pattern_score(img, RECT, ON.params)
    assert score.check is PatternCheck.VERIFIED and score.glare


@pytest.mark.parametrize("peak", [120.0, 200.0, 255.0])
def test_glare_spot_without_a_deck_gives_no_detection(peak) -> None:
    """A glare spot on a plain or textured ground, with no deck: nothing is found."""
    rng = np.random.default_rng(3)
    ground = 110.0 + cv2.GaussianBlur(
        rng.normal(0.0, 25.0, (360, 640)).astype(np.float32), (0, 0), 3.0
    )
    for base in (_paper(150.0), ground):
        for sig in (15.0, 40.0, 80.0):
            assert ON.detect(_glare_px(base, 300.0, 170.0, sig, peak)) is None


def test_ring_broken_open_is_not_excused_as_glare() -> None:
    """A ring with a white gap of 40 deg (no glare) and a cross: the rays of the gap are bright
    right up to its dark edges, not a glare spot's fall-off, so the ring still fails."""
    img = _spokes(_ring(_paper()), 4)
    cv2.ellipse(img, (320, 180), (76, 76), 0.0, 200.0, 240.0, 240.0, -1, cv2.LINE_AA)
    cv2.circle(img, (320, 180), 45, 240.0, -1)
    _spokes(img, 4)
    u8 = np.clip(np.rint(cv2.GaussianBlur(img, (0, 0), 0.7)), 0, 255).astype(np.uint8)
    score = pattern_score(u8, RECT, ON.params)
    assert score.ring_rays < ON.params.min_ring_rays  # the plain test fails: glare tests run
    assert not score.glare
    assert score == pattern_score(u8, RECT, OFF.params)
    assert score.confidence < FLOOR


# ---- the ray test on hand-built levels (white 240, black 30: contrast 210)


def _rays(ring: list[float], out: float = 240.0, disk: float = 240.0):
    n = len(ring)
    return _glare_ring_rays(
        np.full(n, out, np.float32),
        np.asarray(ring, np.float32),
        np.full(n, disk, np.float32),
        np.ones(n, dtype=bool),
        (240.0, 30.0),
        DetectorParams(),
    )


def test_glare_ray_rules_on_known_levels() -> None:
    p = DetectorParams()
    dip = p.glare_min_dip * 210.0  # 25.2 grey levels
    lift = 30.0 + p.glare_lift * 210.0  # 82.5
    # plain (a dip > 105), two lifted rays still a dip, a washed-out run (no dip) flanked by
    # lifted rays, two lifted rays, plain
    ring = [30.0, 30.0, 200.0, 240.0 - dip - 1.0, 235.0, 238.0, 210.0, 200.0, 30.0, 30.0]
    seen, washed = _rays(ring)
    assert seen.tolist() == [True] * 4 + [False, False] + [True] * 4
    assert washed.tolist() == [False] * 4 + [True, True] + [False] * 4
    assert min(ring[2], ring[3], ring[6], ring[7]) > lift  # the run's flanks are lifted
    # A lone lifted ray (a gap's blurred edge) is not seen, and the run it flanks not excused.
    seen, washed = _rays([30.0, 30.0, 200.0, 235.0, 238.0, 30.0, 30.0, 30.0])
    assert seen.tolist() == [True, True, False, False, False, True, True, True]
    assert not washed.any()
    # A darkened outside (a shadow, not glare): the lifted ring is not seen.
    seen, _ = _rays([200.0] * 4, out=240.0 - 0.3 * 210.0)
    assert not seen.any()


def test_glare_params_are_validated() -> None:
    with pytest.raises(ValueError, match="glare_min_dip"):
        DetectorParams(glare_min_dip=-0.1)
    with pytest.raises(ValueError, match="glare_max_washed"):
        DetectorParams(glare_max_washed=1.5)
    with pytest.raises(ValueError, match="glare_min_contrast"):
        DetectorParams(glare_min_contrast=0.0)
    with pytest.raises(ValueError, match="glare_min_plain_ring_rays"):
        DetectorParams(glare_min_plain_ring_rays=float("nan"))
