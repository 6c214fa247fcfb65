"""The image of a circle's centre (pole of the vanishing line) against exact projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import (
    back_project_to_plane,
    camera_pose_world,
    circle_center_px,
    project_circle,
)
from deckland.messages import GimbalAngles

CAM = PinholeCamera(width_px=640, height_px=360, fx_px=460.0, fy_px=460.0, cx_px=320.0, cy_px=180.0)


@pytest.mark.parametrize(
    ("pitch_rad", "yaw_rad", "center"),
    [(0.7, 0.0, (3.0, 0.3, 1.5)), (1.2, 0.4, (1.0, 0.8, 1.5)),
     (math.pi / 2, -1.0, (0.2, -0.1, 1.5)), (0.45, 2.3, (-2.5, 3.5, 1.5))],
)
def test_pole_is_the_projected_centre(pitch_rad: float, yaw_rad: float,
                                      center: tuple[float, float, float]) -> None:
    pose = camera_pose_world(np.array([0.0, 0.0, 4.0]), 0.02, -0.03, yaw_rad,
                             GimbalAngles(0.0, pitch_rad, 0.0), np.array([0.1, 0.0, -0.1]))
    c = np.array(center)
    ell = project_circle(CAM, pose, c, 1.2)
    assert ell is not None
    p = CAM.K @ (pose.w_R_c.T @ (c - pose.w_t_c_m))
    truth_px = p[:2] / p[2]
    pole = circle_center_px(CAM, ell.center_px, ell.axes_px, ell.angle_deg, pose.w_R_c)
    assert pole is not None
    np.testing.assert_allclose(pole, truth_px, atol=1e-6)
    hit = back_project_to_plane(CAM, pole, pose, 1.5)
    assert hit is not None
    np.testing.assert_allclose(hit, c, atol=1e-6)


def test_the_ellipse_centre_is_biased_toward_the_camera() -> None:
    pose = camera_pose_world(np.array([0.0, 0.0, 4.0]), 0.0, 0.0, 0.0,
                             GimbalAngles(0.0, 0.7, 0.0), np.zeros(3))
    c = np.array([3.0, 0.0, 1.5])
    ell = project_circle(CAM, pose, c, 1.2)
    assert ell is not None
    naive = back_project_to_plane(CAM, ell.center_px, pose, 1.5)
    assert naive is not None
    assert 0.03 < c[0] - naive[0] < 0.15  # nearer the camera by centimetres
