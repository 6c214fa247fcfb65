"""Latency compensation inside the mission, against analytic motion (late detections).

A scripted tracker returns, at every tick, the detection of the frame exposed ``LAG_TICKS``
ticks earlier (as the onboard pipeline delivers it), computed exactly from the deck's and the
UAV's positions and the gimbal angles of that frame. The oracle is the projection of the deck
centre at the *tick's* time, from the UAV's pose at that time, through that frame's camera
orientation: what a fresh frame would show if the gimbal had not moved.
"""

from __future__ import annotations

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import camera_pose_world, project_circle
from deckland.messages import CameraFrame, DeckDetection, GimbalAngles, Observation, Odometry
from deckland.mission.config import MissionConfig
from deckland.mission.controller import MissionController
from deckland.vision.features import Ellipse, ellipse_features_px

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])
DT = 1.0 / 30.0
LAG_TICKS = 8  # 0.267 s: a 0.2 s compute time + the camera's transport, as at 0.2 s onboard
ROAD_RANGE_M = 4.9  # down lidar over the road from 5 m (laser 0.1 m below the body)
DECK_Z_M = 1.5  # MissionConfig's deck plane (ground 0 + deck height 1.5)
#: A small circle: its ellipse centre is the image of its centre to within 1e-6 (normalized).
CIRCLE_M = 0.05

UAV_P0 = np.array([0.0, 0.0, 5.0])
UAV_V = np.array([3.0, 0.4, 0.0])
DECK_P0 = np.array([2.5, 0.3, DECK_Z_M])
DECK_V = np.array([15.0 / 3.6, 0.0, 0.0])  # the speed prior's velocity along the road


def uav_at(t: float) -> np.ndarray:
    return UAV_P0 + UAV_V * t


def deck_at(t: float) -> np.ndarray:
    return DECK_P0 + DECK_V * t


def pitch_at(t: float) -> float:
    """The gimbal pitch each frame is exposed with (moving: the frame's own pitch matters)."""
    return 1.0 + 0.2 * t


def centre_row(p_uav: np.ndarray, pitch: float, deck: np.ndarray) -> float:
    """Normalized image row of ``deck`` seen from ``p_uav`` (yaw 0) with the gimbal at ``pitch``."""
    pose = camera_pose_world(p_uav, 0.0, 0.0, 0.0, GimbalAngles(0.0, pitch, 0.0), B_T_C_M)
    p_c = pose.w_R_c.T @ (deck - pose.w_t_c_m)
    return float(p_c[1] / p_c[2])


def detection(t_capture: float) -> DeckDetection:
    g = GimbalAngles(0.0, pitch_at(t_capture), 0.0)
    pose = camera_pose_world(uav_at(t_capture), 0.0, 0.0, 0.0, g, B_T_C_M)
    ell = project_circle(CAM, pose, deck_at(t_capture), CIRCLE_M)
    assert ell is not None
    e = Ellipse((float(ell.center_px[0]), float(ell.center_px[1])),
                (float(ell.axes_px[0]), float(ell.axes_px[1])), float(ell.angle_deg))
    # OpenCV pixel centres (what a tracker reports): the camera model's minus 0.5
    c = np.asarray(ell.center_px) - 0.5
    return DeckDetection(t_capture, c, np.asarray(ell.axes_px), float(ell.angle_deg), 0.9,
                         ellipse_features_px(e) - 0.5, g)


class LateTracker:
    """Returns the detection of the frame exposed ``LAG_TICKS`` ticks before the offered one."""

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        t_capture = t_s - LAG_TICKS * DT
        return detection(t_capture) if t_capture >= 0.0 else None

    def reset(self) -> None:
        pass


def fly(compensate: bool, ticks: int) -> tuple[MissionController, list[tuple[float, float]]]:
    """Run the mission on the scripted motion; per tick ``(t, gimbal track set-point)``."""
    cfg = MissionConfig(idle_detection_stride=1, compensate_latency=compensate)
    mc = MissionController(cfg, CAM, B_T_C_M, LateTracker())
    out = []
    for k in range(ticks):
        t = k * DT
        odom = Odometry(t, uav_at(t), UAV_V.copy(), 0.0, 0.0, 0.0)
        g = GimbalAngles(0.0, pitch_at(t), 0.0)
        frame = CameraFrame(np.full((2, 2), k % 251, np.uint8), t, g)
        obs = Observation(t, odom, np.full(3, ROAD_RANGE_M), t, frame, g)
        mc.update(obs)
        out.append((t, mc._gimbal_track_rad))
    return mc, out


def test_gimbal_points_by_the_late_detection_propagated_to_the_tick() -> None:
    """The propagated row equals the analytic row at the tick (the stale one is far off), and
    the gimbal set-point is the controller's command on it with the frame's own pitch."""
    mc, _ = fly(True, 30)
    b = mc.belief.estimate()
    assert b.detection_row_now is not None
    y_now, frame_pitch = b.detection_row_now
    t = b.t_s
    t_cap = t - LAG_TICKS * DT
    assert frame_pitch == pytest.approx(pitch_at(t_cap))
    want = centre_row(uav_at(t), pitch_at(t_cap), deck_at(t))
    stale = centre_row(uav_at(t_cap), pitch_at(t_cap), deck_at(t_cap))
    # the deck moves at the speed prior's velocity, which the estimate starts from
    assert b.deck_velocity_w_mps == pytest.approx(DECK_V[:2], abs=1e-6)
    # exact up to the small circle's ellipse centre (not quite the image of its centre)
    assert y_now == pytest.approx(want, abs=1e-4)
    assert abs(stale - want) > 0.05
    assert mc._gimbal_track_rad == pytest.approx(
        mc.gimbal_controller.command(y_now, frame_pitch)
    )


def test_propagated_row_follows_the_deck_between_detections_every_tick() -> None:
    """Each tick's set-point is recomputed on the propagated row, not held from the arrival."""
    mc, track = fly(True, 30)
    b = mc.belief.estimate()
    assert b.detection_row_now is not None
    rows = []
    for t, _ in track[-5:]:
        t_cap = t - LAG_TICKS * DT
        rows.append(mc.gimbal_controller.command(
            centre_row(uav_at(t), pitch_at(t_cap), deck_at(t)), pitch_at(t_cap)))
    assert [sp for _, sp in track[-5:]] == pytest.approx(rows, abs=1e-4)


def test_without_compensation_the_gimbal_points_by_the_stale_row() -> None:
    """The paper's gimbal law on the detection's own row when compensation is off."""
    mc, _ = fly(False, 30)
    b = mc.belief.estimate()
    assert b.detection_row_now is None
    t_cap = b.t_s - LAG_TICKS * DT
    stale = centre_row(uav_at(t_cap), pitch_at(t_cap), deck_at(t_cap))
    assert mc._gimbal_track_rad == pytest.approx(
        mc.gimbal_controller.command(stale, pitch_at(t_cap)), abs=1e-4
    )
