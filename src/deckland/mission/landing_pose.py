"""Desired IBVS features ``s*`` and depth ``Z*`` from the landing pose (Keipour et al., 3.4).

The landing pose puts the UAV's body origin ``landing_height_m`` (about 0.5 m) straight above the
deck centre, level, heading along the road, with the gimbal at ``landing_gimbal_pitch_rad`` (plus
the mount offset) and the camera at ``b_t_c_m``. The deck's outer circle is projected exactly
(:func:`deckland.control.deck_geometry.project_circle`) and the five features are computed from
that ellipse with the detector's own rule (:func:`deckland.vision.features.ellipse_features_px`),
then normalized. ``Z*`` is the depth of the deck centre along the optical axis. At that range the
features may lie outside the image: that is expected (hence BLIND_FINAL). The projection uses
the ideal pinhole (distortion is removed from detections before servoing, so ``s*`` lives in the
undistorted normalized plane).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array, positive_float
from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import ConicEllipse, camera_pose_world, project_circle
from deckland.messages import GimbalAngles
from deckland.vision.features import Ellipse, ellipse_features_px

__all__ = ["LandingPose", "features_from_ellipse", "landing_pose"]


@dataclass(frozen=True)
class LandingPose:
    """The desired image of the deck.

    Attributes:
        s_star: (5, 2) desired normalized features (centre, then the four rectangle corners).
        s_star_px: (5, 2) the same in pixels (may lie outside the image).
        z_star_m: Depth of the deck centre along the optical axis, metres.
        gimbal_pitch_rad: Reported gimbal pitch of the landing pose, radians.
        ellipse: The deck's outer circle's image in the landing pose.
        all_features_in_image: Whether every desired feature lies inside the image.
    """

    s_star: FloatArray
    s_star_px: FloatArray
    z_star_m: float
    gimbal_pitch_rad: float
    ellipse: ConicEllipse
    all_features_in_image: bool


def features_from_ellipse(ellipse: ConicEllipse, camera: PinholeCamera) -> FloatArray:
    """(5, 2) normalized features of an image ellipse, by the detector's memoryless rule."""
    e = Ellipse(
        (float(ellipse.center_px[0]), float(ellipse.center_px[1])),
        (float(ellipse.axes_px[0]), float(ellipse.axes_px[1])),
        float(ellipse.angle_deg),
    )
    return camera.pixel_to_normalized(ellipse_features_px(e))


def landing_pose(
    camera: PinholeCamera,
    b_t_c_m: object,
    deck_circle_diameter_m: float,
    landing_height_m: float,
    landing_gimbal_pitch_rad: float,
    mount_pitch_offset_rad: float = 0.0,
) -> LandingPose:
    """Compute ``s*`` and ``Z*`` by projecting the deck circle from the landing pose.

    Args:
        camera: Intrinsics.
        b_t_c_m: (3,) camera optical centre in the body frame, metres.
        deck_circle_diameter_m: Outer circle diameter, metres.
        landing_height_m: Body origin above the deck centre, metres.
        landing_gimbal_pitch_rad: Reported gimbal pitch in the landing pose, radians.
        mount_pitch_offset_rad: Optical-axis pitch minus reported gimbal pitch, radians.

    Raises:
        ValueError: If the camera does not see the whole circle in front of it from that pose
            (e.g. the gimbal looks too far up or the camera is below the deck).
    """
    t = as_float_array(b_t_c_m, "b_t_c_m", (3,))
    h = positive_float(landing_height_m, "landing_height_m")
    d = positive_float(deck_circle_diameter_m, "deck_circle_diameter_m")
    gimbal = GimbalAngles(0.0, landing_gimbal_pitch_rad + mount_pitch_offset_rad, 0.0)
    pose = camera_pose_world(np.array([0.0, 0.0, h]), 0.0, 0.0, 0.0, gimbal, t)
    ellipse = project_circle(camera, pose, np.zeros(3), d)
    if ellipse is None:
        raise ValueError(
            "landing pose: the deck circle is not entirely in front of the camera "
            f"(landing_height_m={h}, landing_gimbal_pitch_rad={landing_gimbal_pitch_rad}, "
            f"b_t_c_m={t.tolist()})"
        )
    ideal = dataclasses.replace(camera, distortion=(0.0, 0.0, 0.0, 0.0, 0.0))
    s_star = features_from_ellipse(ellipse, ideal)
    s_star_px = ideal.normalized_to_pixel(s_star)
    z_star = float((pose.w_R_c.T @ (np.zeros(3) - pose.w_t_c_m))[2])
    inside = bool(
        np.all((s_star_px[:, 0] >= 0.0) & (s_star_px[:, 0] <= camera.width_px))
        and np.all((s_star_px[:, 1] >= 0.0) & (s_star_px[:, 1] <= camera.height_px))
    )
    return LandingPose(s_star, s_star_px, z_star, landing_gimbal_pitch_rad, ellipse, inside)
