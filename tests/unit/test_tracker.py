"""DeckTracker: ROI search from a constant-velocity prediction, loss timeout, time reset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_detector_synthetic import render

from deckland.vision import DeckDetector, DeckTracker, SearchMode
from deckland.vision.features import Ellipse, ellipse_features_px


def _moving_frames(n: int, v_px_per_frame: tuple[float, float] = (12.0, 4.0)):
    rng = np.random.default_rng(7)
    for i in range(n):
        centre = (180.0 + v_px_per_frame[0] * i, 150.0 + v_px_per_frame[1] * i)
        yield render(5.0, 30.0, 10.0 + i, centre, rng=rng)


def test_tracks_a_moving_deck_in_roi_mode() -> None:
    tracker = DeckTracker(lost_timeout_s=0.3)
    modes = []
    for i, frame in enumerate(_moving_frames(8)):
        det = tracker.update(frame.image, 0.1 * i)
        assert det is not None
        (cx, cy), (w, h), _ = frame.outer
        assert math.hypot(det.center_px[0] - cx, det.center_px[1] - cy) < 1.0
        assert sorted(det.axes_px) == pytest.approx(sorted((w, h)), rel=0.02)
        assert det.t_s == pytest.approx(0.1 * i)
        modes.append(tracker.last_mode)
        if i >= 2:
            # The window is centred on the constant-velocity prediction: the true centre is in.
            x0, y0, x1, y1 = tracker.last_roi
            assert x0 <= cx <= x1 and y0 <= cy <= y1
            assert (x1 - x0) * (y1 - y0) < 0.25 * 640 * 360
        assert not tracker.is_lost
    assert modes[0] is SearchMode.FULL
    assert all(m is SearchMode.ROI for m in modes[1:])


def test_prediction_is_constant_velocity() -> None:
    tracker = DeckTracker()
    frames = list(_moving_frames(2, (10.0, 0.0)))
    d0 = tracker.update(frames[0].image, 0.0)
    d1 = tracker.update(frames[1].image, 0.1)
    assert d0 is not None and d1 is not None
    pred = tracker.predict(0.2)
    assert pred is not None
    expect = 2.0 * d1.center_px - d0.center_px
    assert pred[0] == pytest.approx(tuple(expect), abs=1e-9)


def test_lost_after_timeout_and_full_frame_search() -> None:
    tracker = DeckTracker(lost_timeout_s=0.25)
    frame = render(5.0, 20.0, 0.0)
    empty = np.full((360, 640), 100, np.uint8)
    assert tracker.is_lost  # nothing seen yet
    assert tracker.update(frame.image, 0.0) is not None
    assert not tracker.is_lost
    assert tracker.update(empty, 0.1) is None
    assert not tracker.is_lost  # 0.1 s < 0.25 s
    assert tracker.last_mode is SearchMode.ROI  # the ROI failed: the next frame searches it all
    assert tracker.update(empty, 0.2) is None
    assert tracker.last_mode is SearchMode.FULL
    assert not tracker.is_lost
    assert tracker.update(empty, 0.3) is None
    assert tracker.is_lost
    # Found again anywhere in the frame once lost: the first pass runs every other frame (it ran
    # at 0.3 s on the empty frame), so by the second frame.
    moved = render(5.0, 20.0, 0.0, (500.0, 120.0))
    assert tracker.update(moved.image, 0.4) is None
    det = tracker.update(moved.image, 0.5)
    assert det is not None and not tracker.is_lost
    assert det.center_px[0] == pytest.approx(moved.outer[0][0], abs=1.0)


def test_time_going_backwards_resets_instead_of_failing() -> None:
    tracker = DeckTracker()
    a = render(5.0, 20.0, 0.0, (200.0, 180.0))
    b = render(5.0, 20.0, 0.0, (450.0, 180.0))
    assert tracker.update(a.image, 10.0) is not None
    det = tracker.update(b.image, 2.0)  # clock restarted
    assert det is not None
    assert tracker.last_mode is SearchMode.FULL
    assert det.center_px[0] == pytest.approx(b.outer[0][0], abs=1.0)
    assert tracker.predict(2.5) is not None
    tracker.reset()
    assert tracker.is_lost and tracker.predict(0.0) is None


def test_features_are_the_ellipse_features() -> None:
    tracker = DeckTracker()
    frame = render(4.0, 25.0, 10.0)
    det = tracker.update(frame.image, 0.0)
    assert det is not None
    ell = Ellipse(tuple(det.center_px), tuple(det.axes_px), det.angle_deg)
    np.testing.assert_allclose(det.features_px, ellipse_features_px(ell))
    assert det.features_px.shape == (5, 2)


def test_same_as_detector_on_the_first_frame() -> None:
    frame = render(6.0, 40.0, 30.0)
    a = DeckTracker().update(frame.image, 0.0)
    b = DeckDetector().detect(frame.image, 0.0)
    assert a is not None and b is not None
    np.testing.assert_allclose(a.center_px, b.center_px)


@pytest.mark.parametrize(("t_s", "exc"), [(math.nan, ValueError), ("x", TypeError)])
def test_bad_time_raises_naming_t_s(t_s, exc) -> None:
    with pytest.raises(exc, match="t_s"):
        DeckTracker().update(np.zeros((36, 64), np.uint8), t_s)


def test_bad_image_raises_naming_image() -> None:
    with pytest.raises(TypeError, match="image"):
        DeckTracker().update(np.zeros((36, 64), np.float64), 0.0)


def test_bad_constructor_arguments() -> None:
    with pytest.raises(ValueError, match="lost_timeout_s"):
        DeckTracker(lost_timeout_s=-1.0)
    with pytest.raises(ValueError, match="roi_margin"):
        DeckTracker(roi_margin=0.0)


def test_tracks_a_small_thin_deck() -> None:
    from deckland.sim.deck import DeckGeometry

    thin = DeckGeometry(ring_width_m=0.05, cross_arm_width_m=0.05)
    rng = np.random.default_rng(9)
    tracker = DeckTracker()
    for i in range(5):
        frame = render(11.0, 45.0, 20.0, (250.0 + 8.0 * i, 200.0), geometry=thin, rng=rng)
        assert min(frame.outer[1]) < 25.0
        det = tracker.update(frame.image, 0.05 * i)
        assert det is not None, i
        (cx, cy), _, _ = frame.outer
        assert math.hypot(det.center_px[0] - cx, det.center_px[1] - cy) < 1.0
        if i > 0:
            assert tracker.last_mode is SearchMode.ROI
