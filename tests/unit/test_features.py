import math
from itertools import pairwise

import cv2
import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.vision.features import (
    Ellipse,
    FeatureOrderer,
    corner_frame_angle,
    ellipse_features_normalized,
    ellipse_features_px,
)


def _fit(cx: float, cy: float, a: float, b: float, theta_deg: float) -> Ellipse:
    """What cv2.fitEllipse reports for points on an ellipse (its own angle/axes convention)."""
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    th = math.radians(theta_deg)
    x = cx + a * np.cos(t) * math.cos(th) - b * np.sin(t) * math.sin(th)
    y = cy + a * np.cos(t) * math.sin(th) + b * np.sin(t) * math.cos(th)
    return Ellipse.from_rotated_rect(cv2.fitEllipse(np.column_stack([x, y]).astype(np.float32)))


def test_axis_aligned_ellipse_gives_centre_then_tl_tr_br_bl() -> None:
    f = ellipse_features_px(Ellipse((100.0, 50.0), (40.0, 20.0), 0.0))
    np.testing.assert_allclose(f, [[100, 50], [80, 40], [120, 40], [120, 60], [80, 60]])


@pytest.mark.parametrize("angle", [-30.0, 0.0, 12.5, 44.0, 60.0, 89.9, 135.0, 179.0])
def test_equivalent_rotated_rects_give_identical_features(angle: float) -> None:
    base = ellipse_features_px(Ellipse((10.0, 20.0), (60.0, 25.0), angle))
    for other in (
        Ellipse((10.0, 20.0), (25.0, 60.0), angle + 90.0),
        Ellipse((10.0, 20.0), (25.0, 60.0), angle - 90.0),
        Ellipse((10.0, 20.0), (60.0, 25.0), angle + 180.0),
        Ellipse((10.0, 20.0), (60.0, 25.0), angle - 360.0),
    ):
        np.testing.assert_allclose(ellipse_features_px(other), base, atol=1e-9)


@pytest.mark.parametrize("phi_deg", [0.0, 20.0, -35.0])
def test_rectangle_circumscribes_the_ellipse(phi_deg: float) -> None:
    e = Ellipse((0.0, 0.0), (50.0, 30.0), 25.0)
    f = ellipse_features_px(e, math.radians(phi_deg))
    corners = f[1:]
    # The four sides are tangent to the ellipse: every ellipse point is inside and the max
    # projection on each side normal equals the side's offset.
    t = np.linspace(0, 2 * np.pi, 20000)
    th = math.radians(25.0)
    pts = np.column_stack(
        [
            25 * np.cos(t) * math.cos(th) - 15 * np.sin(t) * math.sin(th),
            25 * np.cos(t) * math.sin(th) + 15 * np.sin(t) * math.cos(th),
        ]
    )
    for i in range(4):
        p, q = corners[i], corners[(i + 1) % 4]
        edge = (q - p) / np.linalg.norm(q - p)
        normal = np.array([edge[1], -edge[0]])  # outward for this corner order
        assert np.max(pts @ normal) == pytest.approx(p @ normal, abs=1e-4)
    # Aligned with the ellipse's own axes the half sizes are the semi-axes.
    fa = ellipse_features_px(e, th)
    np.testing.assert_allclose(np.linalg.norm(fa[2] - fa[1]), 50.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(fa[3] - fa[2]), 30.0, atol=1e-9)


def _max_step(seq: list[np.ndarray]) -> float:
    return max(float(np.abs(b - a).max()) for a, b in pairwise(seq))


def test_no_jump_through_opencv_angle_wraps_and_near_circle() -> None:
    """A rotating, breathing ellipse fitted by OpenCV: its angle wraps 0<->180 and w<->h swap."""
    feats, raw_angles = [], []
    for k in range(1200):
        t = k / 1200
        # Orientation oscillates around 0 and 90 deg (both wrap points of OpenCV's convention),
        # the axes breathe through a circle (a == b) three times; the 90 deg step of theta at
        # t = 0.5 happens exactly when the ellipse is a circle, so the ellipse stays continuous.
        theta = 35.0 * math.sin(2 * math.pi * 3 * t) + (90.0 if t > 0.5 else 0.0)
        a = 40.0 + 12.0 * math.sin(2 * math.pi * 2 * t)
        b = 40.0 - 12.0 * math.sin(2 * math.pi * 2 * t)
        e = _fit(320.0 + 30 * t, 180.0 - 10 * t, a, b, theta)
        raw_angles.append(e.angle_deg)
        feats.append(ellipse_features_px(e))
    assert _max_step(feats) < 2.5
    # The fitted representation really did wrap (else the test would be vacuous).
    steps = np.abs(np.diff(raw_angles))
    assert steps.max() > 60.0


def test_memoryless_rule_folds_at_45_deg_and_orderer_does_not() -> None:
    orderer = FeatureOrderer()
    mem, tracked = [], []
    for k in range(721):
        e = _fit(300.0, 200.0, 50.0, 30.0, 0.5 * k)  # a full 360 deg turn
        mem.append(ellipse_features_px(e))
        tracked.append(orderer.features_px(e))
    assert _max_step(tracked) < 1.5
    assert _max_step(mem) > 20.0  # the documented, unavoidable fold of a memoryless rule
    # After a full turn the tracked rectangle has turned a full turn too: same corners.
    np.testing.assert_allclose(tracked[-1], tracked[0], atol=0.05)
    orderer.reset()
    np.testing.assert_allclose(orderer.features_px(_fit(300, 200, 50, 30, 10)), mem[20], atol=1e-9)


def test_circle_uses_image_axes() -> None:
    e = Ellipse((0.0, 0.0), (40.0, 40.0), 33.0)
    assert corner_frame_angle(e) == 0.0
    np.testing.assert_allclose(
        ellipse_features_px(e), [[0, 0], [-20, -20], [20, -20], [20, 20], [-20, 20]], atol=1e-12
    )


def test_normalized_features() -> None:
    cam = PinholeCamera()
    e = Ellipse((320.0, 180.0), (68.0, 34.0), 0.0)
    f = ellipse_features_normalized(e, cam)
    np.testing.assert_allclose(f[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(f[1], [-34 / cam.fx_px, -17 / cam.fy_px], atol=1e-12)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (((0.0, 0.0), (0.0, 10.0), 0.0), "axes_px"),
        (((0.0, np.nan), (10.0, 10.0), 0.0), "center_px"),
        (((0.0, 0.0), (10.0, 10.0), np.inf), "angle_deg"),
        (((0.0, 0.0, 1.0), (10.0, 10.0), 0.0), "center_px"),
    ],
)
def test_bad_ellipse(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Ellipse(*args)
