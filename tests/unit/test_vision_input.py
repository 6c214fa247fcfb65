"""Vision input checks and the exact speed-ups: bad frames, speck removal, medians, stages."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from test_detector_synthetic import render

from deckland.vision import DeckDetector, DeckTracker, SearchMode
from deckland.vision._ellipse_math import median_1d as _median
from deckland.vision._ellipse_math import row_median as _row_median
from deckland.vision.detector import MAX_IMAGE_SIDES_PX, as_gray_image, drop_small_blobs
from deckland.vision.tracker import ACQUISITION_BANDS, AcquisitionStep, acquisition_steps


def _same(a, b) -> None:
    assert (a is None) == (b is None)
    if a is not None:
        np.testing.assert_array_equal(a.center_px, b.center_px)
        np.testing.assert_array_equal(a.axes_px, b.axes_px)
        assert a.angle_deg == b.angle_deg and a.confidence == b.confidence


def test_16_bit_frame_is_refused_naming_dtype_and_shape() -> None:
    msg = r"image: expected dtype uint8, got uint16 of shape \(36, 64\)"
    with pytest.raises(TypeError, match=msg):
        DeckDetector().detect(np.zeros((36, 64), np.uint16))


@pytest.mark.parametrize("shape", [(2161, 3840), (2160, 3841), (3841, 100), (4000, 4000)])
def test_frame_larger_than_4k_is_refused_naming_the_shape(shape) -> None:
    img = np.broadcast_to(np.uint8(0), shape)  # no memory: refused before any work
    with pytest.raises(ValueError, match=rf"image: frame of shape \({shape[0]}, {shape[1]}\)"):
        DeckDetector().detect(img)
    with pytest.raises(ValueError, match="larger than 4K"):
        DeckTracker().update(img, 0.0)


@pytest.mark.parametrize("shape", [(2160, 3840), (3840, 2160)])
def test_4k_frame_in_either_orientation_is_accepted(shape) -> None:
    assert max(shape) == MAX_IMAGE_SIDES_PX[1] and min(shape) == MAX_IMAGE_SIDES_PX[0]
    assert DeckDetector().detect(np.zeros(shape, np.uint8)) is None


def test_empty_and_four_channel_frames_are_refused_naming_the_shape() -> None:
    with pytest.raises(ValueError, match=r"empty image of shape \(0, 0, 3\)"):
        DeckDetector().detect(np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(ValueError, match=r"got \(36, 64, 4\)"):
        DeckDetector().detect(np.zeros((36, 64, 4), np.uint8))


def test_bgr_and_non_contiguous_frames_give_the_gray_frame_result() -> None:
    frame = render(5.0, 25.0, 15.0)
    gray = frame.image
    ref = DeckDetector().detect(gray)
    assert ref is not None
    bgr = np.dstack([gray, gray, gray])
    _same(DeckDetector().detect(bgr), ref)
    # Views with strides: every second column of a wider array, and a BGR channel flip.
    wide = np.zeros((gray.shape[0], 2 * gray.shape[1]), np.uint8)
    wide[:, ::2] = gray
    view = wide[:, ::2]
    assert not view.flags.c_contiguous
    _same(DeckDetector().detect(view), ref)
    flipped = bgr[:, :, ::-1]
    assert not flipped.flags.c_contiguous
    _same(DeckDetector().detect(flipped), ref)
    assert as_gray_image(view).flags.c_contiguous


def test_all_black_and_all_white_frames_give_no_deck() -> None:
    for level in (0, 255):
        assert DeckDetector().detect(np.full((360, 640), level, np.uint8)) is None


def test_tracker_refuses_frames_of_another_size_than_the_camera() -> None:
    tracker = DeckTracker(frame_shape_px=(360, 640))
    with pytest.raises(ValueError, match=r"image: frame of shape \(720, 1280\).*\(360, 640\)"):
        tracker.update(np.zeros((720, 1280), np.uint8), 0.0)
    with pytest.raises(ValueError, match="frame_shape_px"):
        DeckTracker(frame_shape_px=(0, 640))


def test_tracker_restarts_the_track_when_the_frame_size_changes() -> None:
    tracker = DeckTracker()
    frame = render(5.0, 20.0, 0.0, (200.0, 180.0))
    assert tracker.update(frame.image, 0.0) is not None
    big = cv2.resize(frame.image, (1280, 720), interpolation=cv2.INTER_LINEAR)
    det = tracker.update(big, 0.05)
    assert tracker.last_mode is SearchMode.FULL  # no window from the old frame's pixels
    assert det is not None
    assert det.center_px[0] == pytest.approx(2.0 * frame.outer[0][0] + 0.5, abs=2.0)


def test_drop_small_blobs_keeps_every_other_contour_unchanged() -> None:
    rng = np.random.default_rng(3)
    mask = np.where(rng.random((90, 160)) < 0.2, 255, 0).astype(np.uint8)
    cv2.circle(mask, (80, 45), 20, 255, 3)
    cv2.rectangle(mask, (5, 5), (30, 12), 255, -1)
    out = drop_small_blobs(mask, 6)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    big = np.maximum(stats[1:, 2], stats[1:, 3]) >= 6
    assert np.array_equal(out > 0, np.isin(labels, 1 + np.flatnonzero(big)))
    full, _ = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    kept, _ = cv2.findContours(out, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    wide = [c for c in full if max(cv2.boundingRect(c)[2:]) >= 6]
    assert len(kept) < len(full)
    # Same contours (points and order) for every blob whose box reaches 6 px.
    assert len([c for c in kept if max(cv2.boundingRect(c)[2:]) >= 6]) == len(wide)
    for a, b in zip([c for c in kept if max(cv2.boundingRect(c)[2:]) >= 6], wide, strict=True):
        assert np.array_equal(a, b)


def test_medians_equal_numpy_median() -> None:
    rng = np.random.default_rng(5)
    for n in (1, 2, 5, 6, 48):
        for dtype in (np.float32, np.float64):
            x = (rng.normal(size=n) * 50).astype(dtype)
            assert _median(x) == float(np.median(x))
            xx = (rng.normal(size=(7, n)) * 50).astype(dtype)
            np.testing.assert_array_equal(_row_median(xx), np.median(xx, axis=1))


def test_stages_in_turn_cover_the_full_search() -> None:
    det = DeckDetector()
    frame = render(5.0, 30.0, 10.0)
    full = det.detect(frame.image)
    assert full is not None
    n = det.n_stages()
    n_off = len(det.params.threshold_offsets)
    assert n == 3 * n_off + det.params.max_seeds * n_off
    steps = acquisition_steps(det)
    covered = set().union(*(set(st.stages) for st in steps))
    assert covered == set(range(n))
    # Every other step is the first pass on the whole frame.
    assert all(st == AcquisitionStep((0, 1, 2)) for st in steps[::2])
    assert all(st.stages != (0, 1, 2) for st in steps[1::2])
    # Each later pass: every stage of it in every band, the bands covering the frame.
    for k in range(1, len(det.params.threshold_offsets)):
        for stage in (3 * k, 3 * k + 1, 3 * k + 2):
            bands = sorted(
                roi for st in steps if stage in st.stages and (roi := st.roi(640, 360))
            )
            assert len(bands) == ACQUISITION_BANDS
            assert bands[0][1] == 0 and bands[-1][3] == 360
            assert all(a[3] > b[1] for a, b in itertools.pairwise(bands))  # overlapping
    first = next(
        d for k in range(n) if (d := det.detect_in_roi(frame.image, None, stages=(k,))) is not None
    )
    _same(first, full)
    _same(det.detect_in_roi(frame.image, None, stages=range(n)), full)


def test_tracker_runs_one_stage_per_frame_until_found() -> None:
    det = DeckDetector()
    calls: list[object] = []
    inner = det.find_in_roi

    def spy(*args, **kwargs):
        calls.append(kwargs.get("stages"))
        return inner(*args, **kwargs)

    det.find_in_roi = spy  # type: ignore[method-assign]
    tracker = DeckTracker(det)
    empty = np.full((360, 640), 100, np.uint8)
    steps = acquisition_steps(det)
    # The first pass, alternating with: each window at each offset, then the second pass in
    # bands (two steps a band).
    n_windows = det.params.max_seeds * len(det.params.threshold_offsets)
    assert len(steps) == 2 * (n_windows + 2 * ACQUISITION_BANDS)
    for i in range(len(steps) + 1):
        assert tracker.update(empty, 0.1 * i) is None
    assert calls == [step.stages for step in [*steps, steps[0]]]
