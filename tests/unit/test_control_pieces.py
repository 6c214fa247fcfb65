"""Control pieces: limits, mux, tracker, gimbal, estimator, deck geometry, landing pose."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import (
    back_project_to_plane,
    camera_pose_world,
    conic_from_ellipse,
    project_circle,
    rotate_ellipse,
)
from deckland.control.estimator import DeckVelocityEstimator, EstimatorConfig, feed_forward_heading
from deckland.control.gimbal import GimbalPitchController, pitch_error_rad
from deckland.control.limits import CommandLimiter, VehicleLimits, saturate_velocity
from deckland.control.mux import CommandCandidates, CommandMux, CommandSource
from deckland.control.tracker import (
    TrackerGains,
    cross_track_error_m,
    goto_velocity_w,
    heading_from_world,
    line_velocity_w,
    track_command,
)
from deckland.frames import body_R_camera, rot_z
from deckland.messages import GimbalAngles
from deckland.mission.landing_pose import landing_pose

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])


# --- limits -------------------------------------------------------------------------------


def test_saturation_keeps_horizontal_direction_and_clips_each_axis() -> None:
    lim = VehicleLimits(max_horizontal_speed_mps=17.0, max_vertical_speed_mps=4.0,
                        max_yaw_rate_radps=1.0)
    out = saturate_velocity(np.array([30.0, -40.0, -9.0, 3.0]), lim)
    assert out is not None
    np.testing.assert_allclose(out, [17.0 * 0.6, -17.0 * 0.8, -4.0, 1.0])
    inside = np.array([1.0, 2.0, 0.5, -0.2])
    np.testing.assert_array_equal(saturate_velocity(inside, lim), inside)
    assert saturate_velocity(np.array([np.nan, 0, 0, 0]), lim) is None
    assert saturate_velocity(np.zeros(3), lim) is None


def test_limiter_holds_last_valid_then_hovers() -> None:
    lim = CommandLimiter(VehicleLimits(), hold_last_s=0.2)
    v = lim.velocity([1.0, 2.0, -0.5, 0.1], t_s=1.0)
    assert v.as_array().tolist() == [1.0, 2.0, -0.5, 0.1]
    held = lim.velocity([np.inf, 0, 0, 0], t_s=1.1)
    assert held.as_array().tolist() == [1.0, 2.0, -0.5, 0.1]
    hover = lim.velocity([np.nan] * 4, t_s=1.5)
    assert hover.as_array().tolist() == [0.0, 0.0, 0.0, 0.0]
    assert lim.fallback_count == 2
    off = lim.velocity([5.0, 0, 0, 0], t_s=2.0, motors_off=True)
    assert off.motors_off and off.as_array().tolist() == [0.0] * 4
    assert lim.gimbal(3.0).pitch_rad == pytest.approx(math.pi / 2)
    assert lim.gimbal(-1.0).pitch_rad == 0.0
    assert lim.gimbal(0.7).pitch_rad == pytest.approx(0.7)
    assert lim.gimbal(math.nan).pitch_rad == pytest.approx(0.7)


def test_limits_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="max_vertical_speed_mps"):
        VehicleLimits(max_vertical_speed_mps=0.0)
    with pytest.raises(ValueError, match="max_gimbal_pitch_rad"):
        VehicleLimits(min_gimbal_pitch_rad=1.0, max_gimbal_pitch_rad=0.5)


# --- mux ----------------------------------------------------------------------------------


def test_mux_selects_the_table_source_and_hovers_when_missing() -> None:
    mux = CommandMux({"a": CommandSource.IBVS, "b": CommandSource.TRACKER})
    c = CommandCandidates(tracker=np.array([1.0, 0, 0, 0]), ibvs=np.array([0, 2.0, 0, 0]))
    src, cmd = mux.select("a", c)
    assert src is CommandSource.IBVS and cmd.tolist() == [0, 2.0, 0, 0]
    src, cmd = mux.select("b", c)
    assert src is CommandSource.TRACKER and cmd.tolist() == [1.0, 0, 0, 0]
    src, cmd = mux.select("c", c)
    assert src is CommandSource.HOVER and cmd.tolist() == [0.0] * 4
    src, cmd = mux.select("a", CommandCandidates())
    assert cmd.tolist() == [0.0] * 4


# --- tracker ------------------------------------------------------------------------------


def test_heading_frame_rotation() -> None:
    # a UAV facing north (yaw 90 deg): east is to its right (-y in FLU)
    np.testing.assert_allclose(heading_from_world(np.array([1.0, 0, 0.5]), math.pi / 2),
                               [0.0, -1.0, 0.5], atol=1e-12)
    v_w = np.array([3.0, -2.0, 1.0])
    yaw = 0.7
    np.testing.assert_allclose(rot_z(yaw) @ heading_from_world(v_w, yaw), v_w, atol=1e-12)


@pytest.mark.parametrize("direction", [0.0, 1.0, -2.5])
def test_line_tracker_converges_exponentially_to_the_line(direction: float) -> None:
    gains = TrackerGains(cross_track_gain_per_s=1.0)
    point = np.array([2.0, -1.0])
    d = np.array([math.cos(direction), math.sin(direction)])
    n = np.array([-d[1], d[0]])
    p = np.array([*(point + 3.0 * n), 3.0])
    dt = 0.01
    errors = []
    for _ in range(1000):
        v = line_velocity_w(p, point, direction, 5.0, 5.0, gains)
        assert math.hypot(v[0], v[1]) == pytest.approx(5.0)
        p = p + v * dt
        errors.append(cross_track_error_m(p, point, direction))
    assert errors[0] == pytest.approx(3.0, abs=0.06)
    assert abs(errors[-1]) < 1e-3
    assert p[2] == pytest.approx(5.0, abs=1e-3)
    # small errors decay at the cross-track gain: e(t) ~ e(t0) exp(-k (t - t0))
    i0 = next(i for i, e in enumerate(errors) if abs(e) < 0.3)
    ratio = errors[i0 + 100] / errors[i0]
    assert ratio == pytest.approx(math.exp(-1.0), rel=0.05)
    # moving forward along the line
    assert float((p[:2] - point) @ d) > 40.0


def test_goto_reaches_the_point_and_caps_speed() -> None:
    gains = TrackerGains(cruise_speed_mps=6.0, position_gain_per_s=0.8)
    p = np.array([30.0, -20.0, 2.0])
    target = np.array([0.0, 0.0, 5.0])
    v = goto_velocity_w(p, target, gains)
    assert math.hypot(v[0], v[1]) == pytest.approx(6.0)
    for _ in range(3000):
        p = p + goto_velocity_w(p, target, gains) * 0.01
    np.testing.assert_allclose(p, target, atol=1e-3)
    cmd = track_command(np.array([1.0, 0.0, 0.0]), 0.0, 0.5, gains)
    assert cmd[3] == pytest.approx(0.5)
    assert track_command(np.zeros(3), 3.0, -3.0, gains)[3] == pytest.approx(
        2 * math.pi - 6.0)  # the short way round


# --- gimbal -------------------------------------------------------------------------------


def _deck_row(pitch: float, offset: float, p: np.ndarray, deck: np.ndarray) -> float:
    pose = camera_pose_world(p, 0.0, 0.0, 0.0, GimbalAngles(0.0, pitch + offset, 0.0), B_T_C_M)
    px, front = CAM.project((pose.w_R_c.T @ (deck - pose.w_t_c_m))[None, :])
    assert front[0]
    return float(CAM.pixel_to_normalized(px)[0, 1])


@pytest.mark.parametrize("offset", [0.0, math.radians(5.0)])
@pytest.mark.parametrize("desired", [0.0, 0.2])
def test_gimbal_drives_the_row_error_to_zero(offset: float, desired: float) -> None:
    gc = GimbalPitchController(desired_y_norm=desired, gain=0.8, mount_pitch_offset_rad=offset)
    p = np.array([0.0, 0.0, 5.0])
    deck = np.array([4.0, 0.7, 1.5])
    pitch = math.radians(80.0)
    for _ in range(60):  # the gimbal moves 30 % of the way to its set-point per tick
        y = _deck_row(pitch, offset, p, deck)
        pitch += 0.3 * (gc.command(y, pitch) - pitch)
    assert _deck_row(pitch, offset, p, deck) == pytest.approx(desired, abs=1e-6)
    # analytic final camera pitch: elevation of the deck below the horizon minus atan(y*)
    cam = p + B_T_C_M
    elev = math.atan2(cam[2] - deck[2], deck[0] - cam[0])
    assert pitch + offset == pytest.approx(elev - math.atan(desired), abs=1e-6)


def test_gimbal_clamps_when_the_deck_is_behind() -> None:
    gc = GimbalPitchController(desired_y_norm=0.0, gain=1.0)
    assert gc.command(0.5, math.pi / 2) == pytest.approx(math.pi / 2)
    assert gc.command(-5.0, 0.1) == 0.0
    assert pitch_error_rad(0.3, 0.3) == 0.0
    assert gc.command(math.nan, 0.4) == pytest.approx(0.4)


# --- deck geometry ------------------------------------------------------------------------


def _pose(p: list[float], yaw: float, pitch: float):
    return camera_pose_world(np.array(p), 0.02, -0.03, yaw, GimbalAngles(0.0, pitch, 0.0),
                             B_T_C_M)


@pytest.mark.parametrize(("pos", "pitch"), [([0.0, 0.0, 5.0], math.pi / 2),
                                            ([-3.0, 0.5, 4.0], math.radians(50.0)),
                                            ([-1.0, -0.4, 2.5], math.radians(70.0))])
def test_project_circle_matches_sampled_points(pos: list[float], pitch: float) -> None:
    pose = _pose(pos, 0.2, pitch)
    centre = np.array([0.3, 0.1, 1.5])
    ell = project_circle(CAM, pose, centre, 1.0)
    assert ell is not None
    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    pts_w = centre + 0.5 * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    px, front = CAM.project((pose.w_R_c.T @ (pts_w - pose.w_t_c_m).T).T)
    assert front.all()
    C = conic_from_ellipse(ell.center_px, ell.axes_px, ell.angle_deg)
    h = np.column_stack([px, np.ones(len(px))])
    resid = np.einsum("ij,jk,ik->i", h, C, h)
    assert np.max(np.abs(resid)) < 1e-9
    (cx, cy), (w, hh), _ = cv2.fitEllipse(px.astype(np.float32))
    np.testing.assert_allclose([cx, cy], ell.center_px, atol=0.05)
    np.testing.assert_allclose(sorted([w, hh]), sorted(ell.axes_px), rtol=2e-3)


def test_project_circle_behind_camera_is_none() -> None:
    pose = _pose([0.0, 0.0, 5.0], 0.0, 0.0)  # looking at the horizon
    assert project_circle(CAM, pose, np.array([-5.0, 0.0, 1.5]), 1.0) is None


def test_back_projection_inverts_projection() -> None:
    pose = _pose([1.0, 2.0, 5.0], 0.4, math.radians(65.0))
    pt = np.array([3.5, 2.8, 1.5])
    px, _ = CAM.project((pose.w_R_c.T @ (pt - pose.w_t_c_m))[None, :])
    out = back_project_to_plane(CAM, px[0], pose, 1.5)
    assert out is not None
    np.testing.assert_allclose(out, pt, atol=1e-9)
    assert back_project_to_plane(CAM, px[0], pose, 7.0) is None  # plane above the camera
    assert back_project_to_plane(CAM, [np.nan, 1.0], pose, 1.5) is None


def test_rotate_ellipse_equals_projecting_from_the_rotated_camera() -> None:
    p = [-2.0, 0.3, 5.0]
    real = _pose(p, 0.1, math.radians(55.0))
    virt = _pose(p, 0.1, math.pi / 2)
    centre = np.array([0.0, 0.0, 1.5])
    e_real = project_circle(CAM, real, centre, 1.0)
    e_virt = project_circle(CAM, virt, centre, 1.0)
    assert e_real is not None and e_virt is not None
    v_R_c = virt.w_R_c.T @ real.w_R_c
    e_rot = rotate_ellipse(CAM, e_real.center_px, e_real.axes_px, e_real.angle_deg, v_R_c)
    assert e_rot is not None
    np.testing.assert_allclose(e_rot.center_px, e_virt.center_px, atol=1e-6)
    np.testing.assert_allclose(e_rot.axes_px, e_virt.axes_px, atol=1e-6)


def test_landing_pose_features_are_analytic_straight_down() -> None:
    lp = landing_pose(CAM, B_T_C_M, 1.0, 0.5, math.pi / 2)
    hc = 0.5 + B_T_C_M[2]  # camera height above the deck
    assert lp.z_star_m == pytest.approx(hc)
    # deck centre 0.10 m behind the camera: image down (+y) when looking straight down
    np.testing.assert_allclose(lp.s_star[0], [0.0, B_T_C_M[0] / hc], atol=1e-12)
    r = 0.5 / hc
    corners = lp.s_star[1:] - lp.s_star[0]
    np.testing.assert_allclose(np.abs(corners), r, atol=1e-9)
    assert not lp.all_features_in_image  # the reason for BLIND_FINAL
    high = landing_pose(CAM, B_T_C_M, 1.0, 4.0, math.pi / 2)
    assert high.all_features_in_image
    with pytest.raises(ValueError, match="landing pose"):
        landing_pose(CAM, B_T_C_M, 1.0, 0.5, 0.0)


# --- estimator ----------------------------------------------------------------------------


def test_estimator_returns_prior_then_tracks_constant_velocity_deck() -> None:
    cfg = EstimatorConfig(prior_speed_mps=4.0, prior_direction_rad=0.3, position_sigma_m=0.05)
    est = DeckVelocityEstimator(cfg)
    np.testing.assert_allclose(est.velocity_w_mps, 4.0 * np.array([math.cos(0.3), math.sin(0.3)]))
    rng = np.random.default_rng(3)
    v_true = np.array([4.5, -0.8])
    dt = 1 / 30
    deck_positions = []
    for k in range(120):
        t = k * dt
        deck = np.array([10.0, 3.0]) + v_true * t
        # the UAV flies a curve and yaws; the deck is seen through its camera and back-projected
        uav = np.array([deck[0] - 2.0 + 0.5 * math.sin(t), deck[1] + 0.3 * math.cos(2 * t), 5.0])
        yaw = 0.2 * math.sin(t)
        g = GimbalAngles(0.0, math.radians(60.0 + 10 * math.sin(3 * t)), 0.0)
        pose = camera_pose_world(uav, 0.05 * math.sin(t), 0.03, yaw, g, B_T_C_M)
        pw = np.array([deck[0], deck[1], 1.5])
        px, _ = CAM.project((pose.w_R_c.T @ (pw - pose.w_t_c_m))[None, :])
        px = px[0] + rng.normal(0.0, 0.5, 2)
        out = back_project_to_plane(CAM, px, pose, 1.5)
        assert out is not None
        deck_positions.append(out[:2])
        assert est.update(out, t)
    fd = (deck_positions[-1] - deck_positions[-31]) / (30 * dt)  # finite-difference truth
    np.testing.assert_allclose(fd, v_true, atol=0.1)
    np.testing.assert_allclose(est.velocity_w_mps, v_true, atol=0.15)
    assert est.velocity_sigma_mps < 0.3
    pos = est.position_w_m(119 * dt)
    assert pos is not None
    np.testing.assert_allclose(pos, np.array([10.0, 3.0]) + v_true * 119 * dt, atol=0.1)


def test_estimator_rejects_outliers_and_bad_times() -> None:
    est = DeckVelocityEstimator(EstimatorConfig(prior_speed_mps=None, max_rejections=5))
    for k in range(60):
        assert est.update([k * 0.1, 0.0], k / 30)
    v = est.velocity_w_mps.copy()
    assert v[0] == pytest.approx(3.0, abs=0.05)
    assert not est.update([50.0, 50.0], 60 / 30)  # a wrong detection
    assert not est.update([np.nan, 0.0], 61 / 30)
    assert not est.update([6.0, 0.0], 30 / 30)  # out of order
    np.testing.assert_allclose(est.velocity_w_mps, v)
    for k in range(61, 65):  # persistent far measurements: restart after 5 rejections
        est.update([100.0, 0.0], k / 30)
    assert est.update([100.0, 0.0], 65 / 30)
    assert est.position_w_m(65 / 30) == pytest.approx([100.0, 0.0], abs=0.2)


def test_seed_then_detections_refine() -> None:
    est = DeckVelocityEstimator(EstimatorConfig(prior_speed_mps=4.0))
    assert est.seed([1.0, 0.0], 0.0, 1.5)
    np.testing.assert_allclose(est.position_w_m(1.0), [5.0, 0.0])
    assert est.n_updates == 0
    assert est.update([12.0, 0.2], 1.0)  # far from the seed: the detection wins
    np.testing.assert_allclose(est.position_w_m(1.0), [12.0, 0.2])
    assert est.update([12.13, 0.2], 1.0 + 1 / 30)
    assert not est.update([30.0, 0.2], 1.0 + 2 / 30)  # now gated


def test_feed_forward_in_heading_frame() -> None:
    ff = feed_forward_heading(np.array([4.0, 0.0]), math.pi / 2)
    np.testing.assert_allclose(ff, [0.0, -4.0, 0.0, 0.0], atol=1e-12)


def test_body_R_camera_down_looking_axes() -> None:
    # sanity of the convention the whole chain relies on: at pitch pi/2 the optical axis is
    # down, image x is to the right (-y in FLU), image y points backward
    R = body_R_camera(0.0, math.pi / 2, 0.0)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=1e-12)


# --- heading bias -------------------------------------------------------------------------


def test_heading_bias_is_learnt_from_steady_flight() -> None:
    from deckland.control.heading import HeadingBiasConfig, HeadingBiasEstimator

    bias = math.radians(2.5)
    est = HeadingBiasEstimator(HeadingBiasConfig(response_tau_s=0.4))
    rng = np.random.default_rng(0)
    yaw_true = 0.3
    v_h = np.zeros(2)
    cmd = np.array([5.0, 0.5])
    for _ in range(300):  # 10 s at 30 Hz
        v_h += (cmd - v_h) * (DT_H / 0.4)
        v_w = rot_z(yaw_true)[:2, :2] @ v_h + rng.normal(0.0, 0.05, 2)
        est.update(cmd, v_w, yaw_true + bias, DT_H)
    assert est.bias_rad == pytest.approx(bias, abs=math.radians(0.3))
    # hovering gives no information: the estimate stays
    before = est.bias_rad
    for _ in range(100):
        est.update(np.zeros(2), rng.normal(0.0, 0.05, 2), yaw_true + bias, DT_H)
    assert est.bias_rad == before
    assert est.update(np.array([np.nan, 0.0]), np.zeros(2), 0.0, DT_H) == before


DT_H = 1.0 / 30.0
