import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera


def test_default_matches_zenmuse_x3_fov() -> None:
    cam = PinholeCamera.from_diagonal_fov()
    diag = 2 * math.atan(math.hypot(320, 180) / cam.fx_px)
    assert math.degrees(diag) == pytest.approx(94.0, abs=1e-9)
    assert (cam.width_px, cam.height_px, cam.cx_px, cam.cy_px) == (640, 360, 320.0, 180.0)
    assert PinholeCamera().fx_px == pytest.approx(cam.fx_px, abs=0.01)


def test_projection_and_inverse() -> None:
    cam = PinholeCamera.from_diagonal_fov()
    pts = np.array([[0.0, 0.0, 2.0], [1.0, -0.5, 4.0], [0.2, 0.1, -1.0]])
    px, front = cam.project(pts)
    np.testing.assert_array_equal(front, [True, True, False])
    np.testing.assert_allclose(px[0], [320.0, 180.0])
    np.testing.assert_allclose(px[1], [320 + cam.fx_px * 0.25, 180 - cam.fy_px * 0.125])
    assert np.all(np.isnan(px[2]))
    xy = cam.pixel_to_normalized(px[:2])
    np.testing.assert_allclose(xy, pts[:2, :2] / pts[:2, 2:], atol=1e-12)


def test_distortion_roundtrip_and_direction() -> None:
    cam = PinholeCamera(distortion=(-0.2, 0.05, 0.001, -0.001, 0.0))
    xy = np.array([[0.5, 0.3], [-0.4, -0.2], [0.0, 0.0]])
    px = cam.normalized_to_pixel(xy)
    np.testing.assert_allclose(cam.pixel_to_normalized(px), xy, atol=1e-9)
    ideal = PinholeCamera().normalized_to_pixel(xy)
    # Barrel distortion (k1 < 0) pulls off-centre points toward the centre.
    assert np.linalg.norm(px[0] - [320, 180]) < np.linalg.norm(ideal[0] - [320, 180])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width_px": 0}, "width_px"),
        ({"fx_px": -1.0}, "fx_px"),
        ({"cx_px": 700.0}, "cx_px"),
        ({"fy_px": float("nan")}, "fy_px"),
        ({"distortion": (0.0, 0.0, 0.0)}, "distortion"),
    ],
)
def test_bad_intrinsics(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PinholeCamera(**kwargs)


def test_bad_points() -> None:
    with pytest.raises(ValueError, match="points_c_m"):
        PinholeCamera().project(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="fov"):
        PinholeCamera.from_diagonal_fov(diagonal_fov_deg=0.0)


def test_opencv_pixel_convention_offset() -> None:
    import cv2

    from deckland.camera import OPENCV_TO_CAMERA_PX
    from deckland.messages import DeckDetection

    # A disk drawn by OpenCV around the image centre pixel (319, 179) has its centre there in
    # OpenCV's convention; in the camera model's convention that is (319.5, 179.5).
    img = np.zeros((360, 640), np.uint8)
    cv2.circle(img, (319, 179), 40, 255, -1)
    ys, xs = np.nonzero(img)
    assert (xs.mean(), ys.mean()) == pytest.approx((319.0, 179.0), abs=1e-9)
    det = DeckDetection(0.0, np.array([319.0, 179.0]), np.array([80.0, 80.0]), 0.0, 1.0,
                        np.tile([319.0, 179.0], (5, 1)))
    shifted = det.in_camera_pixels()
    np.testing.assert_allclose(shifted.center_px, [319.0 + OPENCV_TO_CAMERA_PX, 179.5])
    np.testing.assert_allclose(shifted.features_px[3], [319.5, 179.5])
    assert shifted.angle_deg == det.angle_deg and shifted.axes_px is det.axes_px
