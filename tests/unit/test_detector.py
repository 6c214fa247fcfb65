"""DeckDetector: input checks, frames without the deck, look-alikes, geometry helpers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from deckland.vision import DeckDetector, DetectorParams
from deckland.vision.detector import (
    arc_coverage_deg,
    as_gray_image,
    ellipse_distance_px,
    robust_fit,
    scale_rect,
    shrink_dark_preserving,
)


def _background(
    rng: np.random.Generator, level: float = 110.0, texture: float = 30.0
) -> np.ndarray:
    img = np.full((360, 640), level, np.float32)
    img += cv2.GaussianBlur(rng.normal(0.0, texture, img.shape).astype(np.float32), (0, 0), 2.0)
    img += rng.normal(0.0, 4.0, img.shape).astype(np.float32)
    return img


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    ("image", "exc"),
    [
        (np.zeros((36, 64), np.float32), TypeError),
        (np.zeros((36, 64), np.uint16), TypeError),
        ([[0, 1], [2, 3]], TypeError),
        (np.zeros((36, 64, 4), np.uint8), ValueError),
        (np.zeros((2, 36, 64, 3), np.uint8), ValueError),
        (np.zeros(64, np.uint8), ValueError),
        (np.zeros((0, 64), np.uint8), ValueError),
        (np.zeros((0, 64, 3), np.uint8), ValueError),
    ],
)
def test_bad_images_raise_naming_image(image, exc) -> None:
    with pytest.raises(exc, match="image"):
        DeckDetector().detect(image)


def test_single_channel_3d_image_is_accepted() -> None:
    img = np.full((36, 64, 1), 128, np.uint8)
    assert as_gray_image(img).shape == (36, 64)
    assert DeckDetector().detect(img) is None


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("downscale", 0),
        ("threshold_block_px", 14),
        ("threshold_offsets", ()),
        ("threshold_offsets", (-1.0,)),
        ("min_axis_ratio", 1.5),
        ("min_confidence", -0.1),
        ("max_candidates", 0),
    ],
)
def test_bad_params_raise_naming_the_field(field, value) -> None:
    with pytest.raises((ValueError, TypeError), match=field):
        DetectorParams(**{field: value})


# ------------------------------------------------------------------------------------------
# frames without the deck


def test_uniform_and_noise_frames_give_nothing() -> None:
    rng = np.random.default_rng(0)
    det = DeckDetector()
    assert det.detect(np.zeros((360, 640), np.uint8)) is None
    assert det.detect(np.full((360, 640), 255, np.uint8)) is None
    assert det.detect(rng.integers(0, 256, (360, 640), dtype=np.uint8)) is None
    assert det.detect(_u8(_background(rng))) is None


def test_wheel_lookalike_is_rejected() -> None:
    """A tyre (dark ring) around a light rim and a dark hub, on grey ground: concentric
    ellipses, but no white square outside and no cross."""
    rng = np.random.default_rng(1)
    img = _background(rng, 100.0, 10.0)
    for cx in (200, 440):
        cv2.ellipse(img, ((cx, 180), (110, 130), 10.0), 25.0, -1)  # tyre
        cv2.ellipse(img, ((cx, 180), (70, 84), 10.0), 200.0, -1)  # rim
        cv2.ellipse(img, ((cx, 180), (26, 30), 10.0), 30.0, -1)  # hub
    assert DeckDetector().detect(_u8(cv2.GaussianBlur(img, (0, 0), 1.0))) is None


def test_lane_line_arcs_are_rejected() -> None:
    """White road-marking arcs on asphalt fit huge ellipses: no deck."""
    rng = np.random.default_rng(2)
    img = _background(rng, 95.0, 8.0)
    for r in (300, 340, 600):
        cv2.ellipse(img, (320, 620), (r + 200, r), 0.0, 190.0, 350.0, 235.0, 14)
    assert DeckDetector().detect(_u8(cv2.GaussianBlur(img, (0, 0), 1.0))) is None


def test_ring_on_white_without_square_margin_and_dark_disk_is_rejected() -> None:
    """A dark ring whose inside is dark too (a manhole cover, a tyre seen from the side)."""
    rng = np.random.default_rng(3)
    img = _background(rng, 200.0, 5.0)
    cv2.ellipse(img, ((320, 180), (120, 90), 0.0), 30.0, -1)
    cv2.ellipse(img, ((320, 180), (96, 72), 0.0), 70.0, -1)
    assert DeckDetector().detect(_u8(img)) is None


# ------------------------------------------------------------------------------------------
# geometry helpers


def test_ellipse_distance_is_zero_on_the_ellipse_and_radial_off_it() -> None:
    rect = ((50.0, 40.0), (60.0, 30.0), 30.0)
    th = np.linspace(0, 2 * np.pi, 37)
    t = math.radians(30.0)
    for scale, expect in ((1.0, 0.0), (1.1, None)):
        u, v = 30.0 * scale * np.cos(th), 15.0 * scale * np.sin(th)
        x = 50 + u * math.cos(t) - v * math.sin(t)
        y = 40 + u * math.sin(t) + v * math.cos(t)
        pts = np.stack([x, y], 1)
        d = ellipse_distance_px(rect, pts)
        if expect is not None:
            np.testing.assert_allclose(d, expect, atol=1e-9)
        else:
            # 10 % further out along the ray: distance = 0.1 * radius along that ray.
            radius = np.hypot(u, v) / scale
            np.testing.assert_allclose(d, 0.1 * radius, rtol=1e-9)


def test_robust_fit_drops_an_occluder_and_reports_arc_coverage() -> None:
    rng = np.random.default_rng(4)
    th = np.sort(rng.uniform(0, 2 * np.pi, 300))
    bump = (th > 0.5) & (th < 1.0)  # a foot on the ring: ~8 % of the boundary pushed outwards
    push = np.where(bump, rng.uniform(3.0, 8.0, th.size), 0.0)
    pts = np.stack([100 + (40 + push) * np.cos(th), 80 + (25 + push) * np.sin(th)], 1)
    plain = _fit_plain(pts)
    res = robust_fit(pts, 0.04, 0.75)
    assert res is not None
    rect, inl = res
    err_plain = math.hypot(plain[0][0] - 100.0, plain[0][1] - 80.0)
    err_robust = math.hypot(rect[0][0] - 100.0, rect[0][1] - 80.0)
    assert err_plain > 0.5
    assert err_robust < 0.1
    assert sorted(rect[1]) == pytest.approx([50.0, 80.0], abs=0.2)
    assert inl[~bump].all()
    assert not inl[bump & (push > 1.5)].any()
    right = pts[~bump][np.cos(th[~bump]) > 0]  # the right half of the ellipse
    assert 140.0 <= arc_coverage_deg(rect, right) <= 180.0  # minus the ~30 deg occluded
    assert arc_coverage_deg(rect, pts) == 360.0


def _fit_plain(pts: np.ndarray):
    return cv2.fitEllipse(pts.astype(np.float32))


def test_scale_rect_maps_pixel_centres() -> None:
    # Block i of a factor-2 shrink covers full pixels 2i and 2i+1: centre 2i + 0.5.
    assert scale_rect(((3.0, 4.0), (5.0, 6.0), 7.0), 2.0) == ((6.5, 8.5), (10.0, 12.0), 7.0)


def test_dark_preserving_shrink_keeps_one_pixel_lines() -> None:
    img = np.full((20, 20), 200, np.uint8)
    img[:, 7] = 10  # a 1 px dark line at an odd column
    small = shrink_dark_preserving(img, 2)
    assert small.shape == (10, 10)
    assert (small[:, 3] == 10).all()
    assert (np.delete(small, 3, axis=1) == 200).all()
