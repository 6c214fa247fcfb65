import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.circle_pose import circle_center_from_ellipse
from deckland.control.deck_geometry import CameraPose, project_circle
from deckland.frames import body_R_camera, rot_z


@pytest.mark.parametrize(
    ("pitch_deg", "yaw_deg", "offset"),
    [(90.0, 0.0, (0.0, 0.0)), (60.0, 30.0, (3.0, -1.0)), (35.0, -100.0, (6.0, 2.5)),
     (80.0, 170.0, (-0.8, 0.4))],
)
def test_recovers_the_circle_centre_from_its_exact_image(
    pitch_deg: float, yaw_deg: float, offset: tuple[float, float]
) -> None:
    cam = PinholeCamera.from_diagonal_fov()
    w_R_c = rot_z(math.radians(yaw_deg)) @ body_R_camera(0.0, math.radians(pitch_deg), 0.0)
    cam_w = np.array([1.0, 2.0, 5.0])
    yaw = math.radians(yaw_deg)
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    centre = np.array([*(cam_w[:2] + offset[0] * fwd + offset[1] * left), 1.5])
    ell = project_circle(cam, CameraPose(w_R_c, cam_w), centre, 1.0)
    assert ell is not None
    rel = circle_center_from_ellipse(cam, w_R_c, ell.center_px, ell.axes_px, ell.angle_deg, 0.5)
    assert rel is not None
    np.testing.assert_allclose(rel, centre - cam_w, atol=1e-6)


def test_size_error_scales_the_distance() -> None:
    cam = PinholeCamera.from_diagonal_fov()
    w_R_c = body_R_camera(0.0, math.pi / 2, 0.0)
    cam_w = np.array([0.0, 0.0, 4.0])
    ell = project_circle(cam, CameraPose(w_R_c, cam_w), [0.0, 0.0, 1.5], 1.0)
    assert ell is not None
    big = circle_center_from_ellipse(
        cam, w_R_c, ell.center_px, np.asarray(ell.axes_px) * 1.1, ell.angle_deg, 0.5
    )
    assert big is not None
    assert big[2] == pytest.approx(-2.5 / 1.1, rel=1e-6)


def test_rays_above_the_horizon_give_none_and_bad_input_raises() -> None:
    cam = PinholeCamera.from_diagonal_fov()
    level = body_R_camera(0.0, 0.0, 0.0)  # looking at the horizon
    assert circle_center_from_ellipse(cam, level, (320, 180), (100, 40), 0.0, 0.5) is None
    with pytest.raises(ValueError, match="w_R_c"):
        circle_center_from_ellipse(cam, np.eye(3) * 2, (320, 180), (100, 40), 0.0, 0.5)
    with pytest.raises(ValueError, match="radius_m"):
        circle_center_from_ellipse(cam, level, (320, 180), (100, 40), 0.0, 0.0)
