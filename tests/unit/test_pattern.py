"""The deck pattern's verification (vision.pattern), the negatives set, and their CLI.

Oracles: scenes built with a known ellipse and a known missing part (the check must name that
part), the dataset's labels (real decks fully in view are verified), and determinism.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_detector_synthetic import render

from deckland.cli import main
from deckland.eval.detector_eval import (
    GROUND_TRUTH_FILE,
    LabelKind,
    find_sequences,
    read_ground_truth,
    run_on_negatives,
)
from deckland.eval.negatives import (
    SYNTHETIC_KINDS,
    NegativeKind,
    mask_deck,
    synthetic_negatives,
    write_negatives,
)
from deckland.messages import DeckDetection
from deckland.mission.trigger import CameraTrigger
from deckland.sim.deck import DeckGeometry
from deckland.vision import DeckDetector, DeckTracker, DetectorParams
from deckland.vision.detector import to_gray_u8
from deckland.vision.pattern import PatternCheck, pattern_score, visible_parts

DATASET = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mbzirc_deck"
P = DetectorParams()


def _paper(level: float = 225.0, shape: tuple[int, int] = (360, 640)) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.full(shape, level, np.float32) + rng.normal(0, 2.0, shape).astype(np.float32)


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(cv2.GaussianBlur(img, (0, 0), 0.7)), 0, 255).astype(np.uint8)


RECT = ((320.0, 180.0), (150.0, 150.0), 0.0)  # outer edge of every drawn ring: radius 75 px


def _ring(img: np.ndarray, width_frac: float, cross: bool, black: float = 25.0) -> np.ndarray:
    (cx, cy), (w, _), _ = RECT
    r = w / 2
    cv2.circle(img, (int(cx), int(cy)), int(r), black, -1, cv2.LINE_AA)
    cv2.circle(img, (int(cx), int(cy)), round(r * (1 - width_frac)), 225.0, -1, cv2.LINE_AA)
    if cross:
        arm = 0.74 * r / math.sqrt(2)
        for sx in (-1, 1):
            p0 = (int(cx - arm), int(cy - sx * arm))
            p1 = (int(cx + arm), int(cy + sx * arm))
            cv2.line(img, p0, p1, black, int(0.2 * r), cv2.LINE_AA)
    return img


def _check(img: np.ndarray) -> PatternCheck:
    return pattern_score(_u8(img), RECT, P).check


def test_the_drawn_deck_is_verified() -> None:
    assert _check(_ring(_paper(), 0.2, cross=True)) is PatternCheck.VERIFIED
    assert _check(_ring(_paper(), 0.1, cross=True)) is PatternCheck.VERIFIED  # thinner version


@pytest.mark.parametrize(
    ("draw", "reason"),
    [
        (lambda: _ring(_paper(), 0.2, cross=False), PatternCheck.NO_CROSS),
        (lambda: _ring(_paper(), 0.1, cross=False), PatternCheck.NO_CROSS),
        (lambda: _ring(_paper(), 0.02, cross=False), PatternCheck.THIN_RING),  # 1.5 px outline
        (lambda: _ring(_paper(), 0.02, cross=True), PatternCheck.THIN_RING),
        (lambda: _ring(_paper(), 0.33, cross=False), PatternCheck.WIDE_RING),  # a tyre
        (lambda: _ring(_paper(), 0.99, cross=False), PatternCheck.NO_DISK),  # a black dot
    ],
    ids=["no_cross", "no_cross_thin", "outline", "outline_with_cross", "tyre", "dot"],
)
def test_each_lookalike_is_rejected_for_its_reason(draw, reason) -> None:
    assert _check(draw()) is reason


def _spokes(img: np.ndarray, n: int, black: float = 25.0) -> np.ndarray:
    """``n`` spokes from the centre to the ring, evenly spaced (a wheel's, not the cross)."""
    (cx, cy), (w, _), _ = RECT
    r = 0.8 * w / 2
    for k in range(n):
        a = 2.0 * math.pi * k / n + 0.3
        p1 = (int(cx + r * math.cos(a)), int(cy + r * math.sin(a)))
        cv2.line(img, (int(cx), int(cy)), p1, black, int(0.1 * w), cv2.LINE_AA)
    return img


@pytest.mark.parametrize("spokes", [3, 5, 6])
def test_a_wheel_with_other_than_four_spokes_is_not_the_cross(spokes) -> None:
    """The cross meets every circle of the disk in four arms; a Y or a star does not."""
    assert _check(_spokes(_ring(_paper(), 0.2, cross=False), spokes)) is PatternCheck.NO_CROSS
    # Four spokes are the cross's shape (a check against the arm count itself).
    assert _check(_spokes(_ring(_paper(), 0.2, cross=False), 4)) is PatternCheck.VERIFIED


def test_ring_without_white_square_around_it_is_rejected() -> None:
    """The cross and disk are there, but on 40 % of the rays the band just outside the ring is
    grey (asphalt where the square should be): not the deck."""
    img = _ring(_paper(), 0.2, cross=True)
    band = np.zeros(img.shape, np.uint8)
    cv2.ellipse(band, ((320, 180), (190, 190), 0.0), 255, -1)
    cv2.circle(band, (320, 180), 76, 0, -1)
    yy, xx = np.mgrid[0:360, 0:640]
    sector = np.arctan2(yy - 180, xx - 320) > 0.5  # about 40 % of the angles
    img = np.where((band > 0) & sector, 150.0, img).astype(np.float32)
    assert _check(img) is PatternCheck.NO_SQUARE


def test_border_cut_decks_are_verified_on_their_visible_part_or_unverified() -> None:
    """Half a deck in view shows its square, ring, disk and two cross arms: verified. A deck
    whose centre is out of the frame shows too little: unverified, confidence capped."""
    half = render(3.0, 20.0, 10.0, (40.0, 180.0), rng=np.random.default_rng(5))
    det = DeckDetector().detect(half.image)
    assert det is not None and det.verified
    assert not visible_parts(half.outer, half.image.shape, P).cross  # not whole
    sliver = render(3.0, 20.0, 10.0, (-25.0, 180.0), rng=np.random.default_rng(5))
    det = DeckDetector().detect(sliver.image)
    assert det is not None and not det.verified
    assert det.confidence <= P.unverified_max_confidence
    score = pattern_score(sliver.image, sliver.outer, P)
    assert score.check is PatternCheck.UNVERIFIED


def test_border_cut_ring_without_arms_is_rejected() -> None:
    """A ring without the cross, half in view: the visible half of its disk holds no arm."""
    geo = DeckGeometry(cross_arm_width_m=1e-4)
    frame = render(3.0, 20.0, 10.0, (40.0, 180.0), geometry=geo, rng=np.random.default_rng(5))
    assert pattern_score(frame.image, frame.outer, P).check is PatternCheck.NO_CROSS
    assert DeckDetector().detect(frame.image) is None


@pytest.mark.parametrize(
    ("pose", "geometry"),
    [
        ((4.0, 0.0, 0.0, (320.0, 180.0)), DeckGeometry()),
        ((2.2, 10.0, 30.0, (300.0, 170.0)), DeckGeometry()),
        ((2.0, 60.0, 30.0, (300.0, 200.0)), DeckGeometry()),  # close and steep: cross off-centre
        ((9.0, 30.0, 70.0, (450.0, 120.0)), DeckGeometry()),  # small (~35 px)
        ((12.0, 62.0, 40.0, (200.0, 250.0)), DeckGeometry()),  # minor axis ~13 px
        (
            (5.0, 50.0, 30.0, (300.0, 190.0)),
            DeckGeometry(ring_width_m=0.05, cross_arm_width_m=0.05),
        ),
    ],
)
def test_rendered_decks_are_verified(pose, geometry) -> None:
    frame = render(*pose, geometry=geometry, rng=np.random.default_rng(1))
    det = DeckDetector().detect(frame.image)
    assert det is not None and det.verified, frame.outer


@pytest.mark.skipif(not DATASET.is_dir(), reason="needs ../shared/data/mbzirc_deck")
def test_real_decks_in_full_view_are_verified() -> None:
    """Every dev frame (every 4th) whose labelled deck, square included, is inside the frame:
    the detection is verified."""
    det = DeckDetector()
    checked = verified = 0
    for seq in find_sequences(DATASET):
        for lab in read_ground_truth(seq / GROUND_TRUTH_FILE)[::4]:
            if lab.kind is not LabelKind.ELLIPSE:
                continue
            (cx, cy), (w, h) = lab.center_px, lab.axes_px
            m = 0.65 * max(w, h)
            if cx - m < 0 or cy - m < 0 or cx + m > 639 or cy + m > 359:
                continue
            found = det.detect(cv2.imread(str(seq / lab.file), cv2.IMREAD_GRAYSCALE))
            if found is None:
                continue
            checked += 1
            verified += found.verified
    assert checked >= 80
    assert verified == checked


@pytest.fixture(scope="module")
def negatives() -> list:
    return list(synthetic_negatives(seed=0, per_kind=6))


def test_synthetic_negatives_give_no_detection(negatives) -> None:
    det = DeckDetector()
    for fr in negatives:
        assert det.detect(to_gray_u8(fr.image)) is None, fr.name
    assert len(negatives) == 6 * len(SYNTHETIC_KINDS)


@pytest.mark.skipif(not DATASET.is_dir(), reason="needs ../shared/data/mbzirc_deck")
def test_dev_frames_with_the_deck_masked_give_no_detection() -> None:
    det = DeckDetector()
    seq = find_sequences(DATASET)[-1]
    n = 0
    for lab in read_ground_truth(seq / GROUND_TRUTH_FILE)[::10]:
        if lab.kind is not LabelKind.ELLIPSE:
            continue
        gray = cv2.imread(str(seq / lab.file), cv2.IMREAD_GRAYSCALE)
        assert det.detect(gray) is not None  # the deck is there before masking
        masked = mask_deck(np.random.default_rng(0), gray, (lab.center_px, lab.axes_px, 0.0))
        assert det.detect(masked) is None, lab.file
        n += 1
    assert n >= 10


def test_negatives_are_deterministic_and_of_every_size_and_format(negatives) -> None:
    a = list(synthetic_negatives(seed=3, per_kind=3, kinds=(NegativeKind.DOTS,)))
    b = list(synthetic_negatives(seed=3, per_kind=3, kinds=(NegativeKind.DOTS,)))
    assert all(np.array_equal(x.image, y.image) for x, y in zip(a, b, strict=True))
    c = next(synthetic_negatives(seed=4, per_kind=1, kinds=(NegativeKind.DOTS,)))
    assert not np.array_equal(a[0].image, c.image) or a[0].image.shape != c.image.shape
    every = negatives
    sizes = {fr.image.shape[:2] for fr in every}
    assert {(360, 640), (769, 1024), (300, 300)} <= sizes
    assert {fr.image.dtype for fr in every} == {np.dtype(np.uint8), np.dtype(np.uint16)}
    assert any(fr.image.ndim == 3 for fr in every)


def test_to_gray_u8_scales_16_bit_by_bit_depth() -> None:
    img12 = np.full((4, 6), 4095, np.uint16)
    img12[0, 0] = 0
    out = to_gray_u8(img12)
    assert out.dtype == np.uint8 and out[1, 1] == 255 and out[0, 0] == 0
    full = np.full((4, 6), 65535, np.uint16)
    assert to_gray_u8(full)[0, 0] == 255
    assert to_gray_u8(np.full((4, 6), 32768, np.uint16))[0, 0] == 128
    with pytest.raises(TypeError, match=r"float32.*\(4, 6\)"):
        to_gray_u8(np.zeros((4, 6), np.float32))
    with pytest.raises(TypeError, match="uint16"):
        DeckDetector().detect(img12)  # the detector itself refuses 16 bits


def test_tracker_drops_a_lock_that_fails_the_pattern() -> None:
    """A tracked deck whose cross disappears (the same ring, now without a cross): the window
    search still reports it, unverified, for max_failed_frames - 1 frames, then drops it."""
    deck = render(4.0, 20.0, 10.0, (320.0, 180.0), rng=np.random.default_rng(2)).image
    no_cross = DeckGeometry(cross_arm_width_m=1e-4)
    fake = render(4.0, 20.0, 10.0, (320.0, 180.0), geometry=no_cross, rng=np.random.default_rng(2))
    tracker = DeckTracker(max_failed_frames=3)
    t = 0.0
    for _ in range(3):
        det = tracker.update(deck, t)
        assert det is not None and det.verified
        t += 1 / 30
    out = []
    for _ in range(5):
        out.append(tracker.update(fake.image, t))
        t += 1 / 30
    assert out[0] is not None and not out[0].verified
    assert out[1] is not None and not out[1].verified
    assert out[2:] == [None, None, None]
    assert DeckDetector().detect(fake.image) is None  # the full-frame search rejects it
    # The real deck is found again by the first pass, which runs every other frame.
    again = [tracker.update(deck, t), tracker.update(deck, t + 1 / 30)]
    assert any(d is not None and d.verified for d in again)
    with pytest.raises(ValueError, match="max_failed_frames"):
        DeckTracker(max_failed_frames=0)


def _det(verified: bool, confidence: float = 0.8) -> DeckDetection:
    return DeckDetection(
        0.0, np.zeros(2), np.ones(2), 0.0, confidence, np.zeros((5, 2)), verified=verified
    )


def test_camera_trigger_needs_verified_detections() -> None:
    trig = CameraTrigger(2)
    assert not any(trig.update(_det(False)) for _ in range(5))  # a ring never verified
    assert trig.update(_det(True))  # the deck, now seen whole, confirms the streak
    trig.reset()
    assert not trig.update(_det(True)) and trig.update(_det(True))
    trig.reset()
    assert not trig.update(_det(True)) and not trig.update(None) and not trig.update(_det(True))
    assert not trig.update(_det(True, confidence=0.3))  # a weak detection breaks the streak
    loose = CameraTrigger(2, require_verified=False)
    assert not loose.update(_det(False)) and loose.update(_det(False))
    assert (
        _det(True).verified
        and DeckDetection(0.0, np.zeros(2), np.ones(2), 0.0, 0.5, np.zeros((5, 2))).verified
    )  # the default keeps detections made without a pattern check usable
    with pytest.raises(TypeError, match="verified"):
        _det("yes")  # type: ignore[arg-type]


def test_evaluate_detector_negatives_cli(tmp_path: Path, capsys) -> None:
    frames = list(synthetic_negatives(seed=0, per_kind=1))
    write_negatives(iter(frames), tmp_path / "neg")
    deck = render(4.0, 0.0, 0.0, rng=np.random.default_rng(1)).image
    (tmp_path / "neg" / "deck").mkdir()
    cv2.imwrite(str(tmp_path / "neg" / "deck" / "deck.png"), deck)  # one false positive
    assert main(["evaluate-detector", "--negatives", str(tmp_path / "neg"), "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])["negatives"]
    n = len(frames) + 1
    assert summary["frames"] == n
    assert summary["false_positives"] == 1 and summary["false_positives_verified"] == 1
    assert summary["rate"] == pytest.approx(1 / n)
    assert summary["false_positive_frames"][0]["file"] == "deck/deck.png"
    lo, hi = summary["confidence_range"]
    assert 0.5 <= lo == hi <= 1.0
    assert summary["per_kind"]["deck"] == {"false_positives": 1, "frames": 1}
    assert summary["per_kind"]["wheel"] == {"false_positives": 0, "frames": 1}
    assert "false positives: 1 (1 verified)" in out
    res = run_on_negatives(tmp_path / "neg", track=True)
    assert len(res.false_positives) == 1
    capsys.readouterr()
    assert main(["evaluate-detector"]) == 2
    assert "DATASET_DIR" in capsys.readouterr().err


def test_make_negatives_cli_writes_a_deterministic_set(tmp_path: Path) -> None:
    for out in ("a", "b"):
        assert main(["make-negatives", str(tmp_path / out), "--per-kind", "1", "--no-real"]) == 0
    man_a = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert len(man_a) == len(SYNTHETIC_KINDS)
    for entry in man_a:
        fa = (tmp_path / "a" / entry["file"]).read_bytes()
        assert fa == (tmp_path / "b" / entry["file"]).read_bytes()
