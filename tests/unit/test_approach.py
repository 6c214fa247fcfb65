"""The far vehicle track (issue 11's moving start): motion blobs, road projection, line fit."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import camera_pose_world
from deckland.control.estimator import DeckVelocityEstimator, EstimatorConfig
from deckland.control.guidance import lead_relative_position_w
from deckland.control.intercept import InterceptLimits, intercept_catch_up_velocity_w
from deckland.messages import GimbalAngles
from deckland.mission.approach import (
    FRONT_POINT_HEIGHT_M,
    ApproachConfig,
    RoadWatch,
    VehicleApproachTracker,
    road_coordinates,
)
from deckland.vision.motion import MotionParams, MovingObjectDetector


def _background(rng: np.random.Generator, h: int = 360, w: int = 640) -> np.ndarray:
    base = rng.normal(110.0, 12.0, size=(h // 8, w // 8))
    big = np.kron(base, np.ones((8, 8)))
    return np.clip(big, 0, 255).astype(np.uint8)


def test_motion_blob_bottom_is_the_moving_boxs_lowest_row() -> None:
    rng = np.random.default_rng(3)
    bg = _background(rng)
    det = MovingObjectDetector(MotionParams(warmup_frames=5))
    for k in range(8):
        noisy = np.clip(bg + rng.normal(0, 2.0, bg.shape), 0, 255).astype(np.uint8)
        assert det.update(noisy, 0.1 * k) == []  # nothing moves
    img = bg.copy()
    img[100:140, 300:340] = 20  # a dark box, rows 100..139
    blobs = det.update(img, 1.0)
    assert len(blobs) == 1
    b = blobs[0]
    # the box's last row is 139; at downscale 2 and blur 5 the edge spreads by a pixel or two
    assert abs(b.bottom_px[1] - 139.0) <= 3.0
    assert 300.0 <= b.bottom_px[0] <= 339.0  # within the box's columns
    assert b.area_px >= 40 * 40 * 0.8


def test_motion_params_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="blur_px"):
        MotionParams(blur_px=4)
    with pytest.raises(ValueError, match="learn_rate"):
        MotionParams(learn_rate=0.0)
    with pytest.raises(ValueError, match="top_margin_px"):
        MotionParams(top_margin_px=-1)


def test_road_coordinates_of_a_rotated_road() -> None:
    a, c = road_coordinates(np.array([1.0, 3.0]), np.array([1.0, 1.0]), math.pi / 2)
    assert a == pytest.approx(2.0) and c == pytest.approx(0.0, abs=1e-12)
    a, c = road_coordinates(np.array([0.0, 1.0]), np.array([1.0, 1.0]), math.pi / 2)
    assert a == pytest.approx(0.0, abs=1e-12) and c == pytest.approx(1.0)


def test_tracker_recovers_a_constant_speed_approach_and_ignores_clutter() -> None:
    trk = VehicleApproachTracker(ApproachConfig())
    est = None
    for k in range(20):
        t = k / 30.0
        along = -40.0 + 14.0 * t
        # the vehicle, a ghost farther up the road, one point off the road
        est = trk.update(t, [(along - 6.0, 0.5), (along, 0.3), (-10.0, 12.0)])
    assert est is not None
    assert est.speed_mps == pytest.approx(14.0, rel=1e-9)
    assert est.along_m == pytest.approx(-40.0 + 14.0 * 19 / 30.0, abs=1e-9)
    assert est.left_m == pytest.approx(0.3)
    # an outlier far from the prediction is not taken
    est2 = trk.update(20 / 30.0, [(-5.0, 0.0)])
    assert est2 is not None and est2.samples == est.samples


def test_tracker_refuses_a_parked_object() -> None:
    trk = VehicleApproachTracker()
    for k in range(20):
        est = trk.update(k / 30.0, [(-30.0, 0.0)])
    assert est is None


def test_road_watch_casts_a_blob_onto_the_road() -> None:
    cam = PinholeCamera(640, 360, 342.4, 342.4, 320.0, 180.0)
    ground_z = 0.0
    watch = RoadWatch(cam, ground_z, (0.0, 0.0), 0.0)
    # UAV at 7 m facing west (against traffic moving east), gimbal 30 deg down
    pose = camera_pose_world(np.array([0.0, 0.0, 7.0]), 0.0, 0.0, math.pi,
                             GimbalAngles(0.0, math.radians(30.0), 0.0), np.zeros(3))
    # a point 25 m up the road (west) at the cast height projects to this pixel
    p_c = pose.w_R_c.T @ (np.array([-25.0, 0.0, ground_z + FRONT_POINT_HEIGHT_M]) - pose.w_t_c_m)
    u, v = cam.fx_px * p_c[0] / p_c[2] + cam.cx_px, cam.fy_px * p_c[1] / p_c[2] + cam.cy_px
    from deckland.control.deck_geometry import back_project_to_plane

    hit = back_project_to_plane(cam, np.array([u, v]), pose, watch.plane_z_w_m)
    assert hit is not None
    a, c = road_coordinates(hit[:2], watch.origin_w_m, watch.road_direction_rad)
    assert a == pytest.approx(-25.0, abs=1e-6) and c == pytest.approx(0.0, abs=1e-6)


def test_seed_state_sets_position_and_velocity_and_the_first_detection_replaces_position() -> None:
    est = DeckVelocityEstimator(EstimatorConfig())
    assert est.seed_state([10.0, 1.0], [13.0, 0.5], 2.0, 1.5, 1.0)
    assert est.velocity_w_mps == pytest.approx([13.0, 0.5])
    assert est.position_w_m(3.0) == pytest.approx([23.0, 1.5])
    assert est.n_updates == 0
    assert est.update([12.0, 0.0], 2.1)  # replaces the rough position, keeps the velocity
    assert est.position_w_m(2.1) == pytest.approx([12.0, 0.0])
    assert est.velocity_w_mps == pytest.approx([13.0, 0.5])
    assert not est.seed_state([0.0, 0.0], [math.nan, 0.0], 1.0, 1.0, 1.0)


def test_lead_relative_position_is_the_constant_velocity_prediction() -> None:
    rel = lead_relative_position_w(np.array([-10.0, 1.0]), np.array([14.0, 0.0]),
                                   np.array([4.0, 1.0]), 0.5)
    assert rel == pytest.approx([-5.0, 0.5])


def test_moving_start_descent_behind_only_when_asked() -> None:
    lim = InterceptLimits()
    kw = dict(hold_height_m=7.0, vertical_gain_per_s=1.0, lead_s=0.0, road_w=np.array([1.0, 0]),
              deck_plane_z_w_m=1.5, uav_velocity_w_mps=np.zeros(2))
    p = np.array([0.0, 0.0, 7.0])
    rel = np.array([-5.0, 0.0])  # deck 5 m behind, coming
    held = intercept_catch_up_velocity_w(p, rel, np.array([14.0, 0.0]), 0.0, lim, **kw)
    assert held[2] == pytest.approx(0.0)
    down = intercept_catch_up_velocity_w(p, rel, np.array([14.0, 0.0]), 0.0, lim,
                                         descend_behind=True, **kw)
    # toward deck + max(2, 0.4 * 5) = 3.5 m: 1/s * (3.5 - 7)
    assert down[2] == pytest.approx(-3.5)
    # the horizontal law is the same: v_t + c u with c = min(sqrt(2 a d), k d, limit)
    assert down[:2] == pytest.approx(held[:2])
    c = min(math.sqrt(2 * lim.max_accel_mps2 * 5.0), lim.close_gain_per_s * 5.0)
    assert held[0] == pytest.approx(max(14.0 - c, 0.0))


def test_tracker_speed_resists_a_few_wrong_points() -> None:
    """Theil-Sen: three gross outliers among 20 points leave the speed within 2 %."""
    trk = VehicleApproachTracker()
    est = None
    for k in range(20):
        t = k / 30.0
        along = -40.0 + 14.0 * t + (2.5 if k in (5, 11, 17) else 0.0)
        est = trk.update(t, [(along, 0.0)])
    assert est is not None
    assert est.speed_mps == pytest.approx(14.0, rel=0.02)


def test_depth_aware_features_put_the_deck_under_the_body_at_any_depth() -> None:
    """Oracle: project the deck centre straight below the body from a down camera ahead of it.

    Camera 0.1 m ahead of the body (body x = image -y for a camera looking down), the deck centre
    below the body at depth Z: its normalized row is +0.1 / Z. The shifted features of that view
    put the centre at s*'s row 0.1 / Z* exactly (the landing pose's own view).
    """
    from deckland.control.guidance import depth_aware_features

    z_star = 0.38
    s_star = np.array([[0.0, 0.1 / z_star], [-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    for depth in (0.8, 2.0, 5.0):
        s = np.zeros((5, 2))
        s[0] = [0.0, 0.1 / depth]
        out = depth_aware_features(s, s_star, z_star, depth)
        assert out[0] == pytest.approx(s_star[0])
        # the corners move by the same shift (their spread, the depth error, is kept)
        assert out[1:] - s[1:] == pytest.approx(np.tile(out[0] - s[0], (4, 1)))
    assert depth_aware_features(s, s_star, z_star, math.nan) is s
    assert depth_aware_features(s, s_star, z_star, 0.2) is s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_attitude_from_thrust_has_the_commanded_zyx_yaw_at_any_tilt(seed: int) -> None:
    """The odometry reports Z-Y-X yaw; the plant rotates set-points by its yaw: the same."""
    from deckland.frames import rpy_from_rotation
    from deckland.sim.dynamics import attitude_from_thrust

    rng = np.random.default_rng(seed)
    for _ in range(50):
        tilt = rng.uniform(0.0, math.radians(40.0))
        az = rng.uniform(-math.pi, math.pi)
        n = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az),
                      math.cos(tilt)])
        yaw = rng.uniform(-math.pi, math.pi)
        R = attitude_from_thrust(*n, yaw)
        assert R.T @ R == pytest.approx(np.eye(3), abs=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert R[:, 2] == pytest.approx(n)  # thrust along body z
        assert math.remainder(rpy_from_rotation(R)[2] - yaw, 2 * math.pi) == pytest.approx(
            0.0, abs=1e-9)


def test_low_guard_holds_the_descent_while_the_deck_slides_off() -> None:
    from dataclasses import replace

    from deckland.control.guidance import descent_guard
    from deckland.mission.config import MissionConfig

    params = replace(MissionConfig().guidance_params(), low_guard_height_m=1.5,
                     commit_offset_m=0.3, blind_descent_mps=1.0)

    class B:
        position_w_m = np.zeros(3)
        yaw_rad = 0.0
        deck_velocity_w_mps = np.array([14.0, 0.0])
        deck_relative_w_m = np.array([0.1, 0.0])
        deck_relative_lagged_w_m = np.array([0.1, 0.0])
        deck_relative_velocity_w_mps = np.array([0.5, 0.0])  # the deck pulls ahead
        height_above_deck_m = 1.0
        height_from_odometry = False
        servo_features = None
        lost_s = 0.0
        landing_curve_change_per_m = 0.0
        landing_curvature_per_m = 0.0

    cmd = np.array([14.0, 0.0, -1.0, 0.0])
    # predicted offset 0.1 + 0.5 * min(1.0 / 1.0, 1) = 0.6 > 0.3: no descent
    assert descent_guard(cmd, B(), params)[2] == 0.0
    B.deck_relative_velocity_w_mps = np.array([0.1, 0.0])  # 0.2 <= 0.3: descends
    assert descent_guard(cmd, B(), params)[2] == -1.0
    B.height_above_deck_m = 2.0  # above the guard height: the cone alone decides
    B.deck_relative_velocity_w_mps = np.array([0.5, 0.0])
    assert descent_guard(cmd, B(), params)[2] == -1.0


def test_low_cone_holds_the_descent_beside_the_deck() -> None:
    from deckland.control.guidance import deck_within, descent_guard
    from deckland.mission.config import MissionConfig

    cfg = MissionConfig()
    params = cfg.guidance_params()  # the figure 8's: no low guard, the low cone on
    assert params.low_guard_height_m == 0.0
    assert params.low_cone_height_m == cfg.safe_height_m == 1.5
    assert params.low_cone_radius_m == cfg.low_descent_radius_m == 0.45

    class B:
        position_w_m = np.zeros(3)
        yaw_rad = 0.0
        deck_velocity_w_mps = np.array([6.0, 0.0])
        deck_relative_w_m = np.array([0.0, 0.6])
        deck_relative_lagged_w_m = np.array([0.0, 0.6])  # 0.6 m beside the deck
        deck_relative_velocity_w_mps = np.array([0.0, 0.0])
        height_above_deck_m = 1.2
        height_from_odometry = False
        servo_features = None
        lost_s = 0.0
        landing_curve_change_per_m = 0.0
        landing_curvature_per_m = 0.0

    cmd = np.array([6.0, 0.0, -0.8, 0.0])
    # the cone alone (0.3 + 1.2 * 1.2 = 1.74 m) would let it descend; the low cone does not
    assert deck_within(B.deck_relative_lagged_w_m, B.height_above_deck_m,
                       params.descent_cone_slope)
    assert descent_guard(cmd, B(), params)[2] == 0.0
    B.deck_relative_lagged_w_m = np.array([0.0, 0.4])  # within 0.45 m: descends
    assert descent_guard(cmd, B(), params)[2] == -0.8
    B.deck_relative_lagged_w_m = np.array([0.0, 0.6])
    B.height_above_deck_m = 1.6  # above safe_height_m: the cone alone decides
    assert descent_guard(cmd, B(), params)[2] == -0.8
    off = MissionConfig(low_descent_radius_m=0.0).guidance_params()
    B.height_above_deck_m = 1.2
    assert off.low_cone_height_m == 0.0
    assert descent_guard(cmd, B(), off)[2] == -0.8
    climb = np.array([6.0, 0.0, 0.5, 0.0])  # a climb is never held
    assert descent_guard(climb, B(), params)[2] == 0.5
    with pytest.raises(ValueError, match="low_descent_radius_m"):
        MissionConfig(low_descent_radius_m=-0.1)
    # within the low cone, but the height is the odometry's alone (the lidar's spot off the
    # deck): held below safe_height_m, free above it, and free with the option off
    B.deck_relative_lagged_w_m = np.array([0.0, 0.4])
    B.height_from_odometry = True
    assert params.odometry_height_hold_m == cfg.safe_height_m
    assert descent_guard(cmd, B(), params)[2] == 0.0
    assert descent_guard(climb, B(), params)[2] == 0.5
    B.height_above_deck_m = 1.6
    assert descent_guard(cmd, B(), params)[2] == -0.8
    B.height_above_deck_m = 1.2
    lax = MissionConfig(low_descent_needs_lidar=False).guidance_params()
    assert lax.odometry_height_hold_m == 0.0
    assert descent_guard(cmd, B(), lax)[2] == -0.8
    # independent of the low cone: with its radius off the odometry's height still holds
    no_cone = MissionConfig(low_descent_radius_m=0.0).guidance_params()
    assert no_cone.low_cone_height_m == 0.0
    assert descent_guard(cmd, B(), no_cone)[2] == 0.0
    with pytest.raises(TypeError, match="low_descent_needs_lidar"):
        MissionConfig(low_descent_needs_lidar=1)  # type: ignore[arg-type]


def test_background_learns_at_the_still_and_the_moving_rate() -> None:
    """The running background: (1 - a) b + a f where nothing moves, a tenth of a where
    something does (closed form, no blur, no downscale)."""
    from deckland.vision.motion import MotionParams, MovingObjectDetector

    p = MotionParams(downscale=1, blur_px=1, learn_rate=0.1, threshold=30.0, min_area_px=1.0,
                     warmup_frames=2, warmup_learn_rate=0.5)
    det = MovingObjectDetector(p)
    base = np.full((40, 60), 100, np.uint8)
    assert det.update(base, 0.0) == []  # the first frame is the background
    assert det.update(base, 0.1) == []  # warm-up: learns everywhere
    assert det.ready
    frame = base.copy()
    frame[:, :] = 110  # a small change everywhere: still (below the threshold)
    frame[10:20, 20:30] = 200  # a bright box: moving
    blobs = det.update(frame, 0.2)
    assert len(blobs) == 1 and blobs[0].bbox_px == (20, 10, 30, 20)
    bg = det._bg
    assert bg is not None
    np.testing.assert_allclose(bg[0, 0], 100 + 0.1 * 10, rtol=1e-6)
    np.testing.assert_allclose(bg[15, 25], 100 + 0.01 * 100, rtol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"min_range_m": 50.0, "max_range_m": 40.0}, "min_range_m: must be below max_range_m"),
        ({"min_speed_mps": 31.0}, "min_speed_mps: must be below max_speed_mps (30.0)"),
        ({"min_span_s": 5.0, "window_s": 2.0}, "min_span_s: must be below window_s (2.0)"),
    ],
)
def test_approach_config_orders_its_bounds(kwargs: dict[str, float], message: str) -> None:
    from deckland.mission.approach import ApproachConfig

    with pytest.raises(ValueError, match=re.escape(message)):
        ApproachConfig(**kwargs)


def test_path_config_orders_its_window() -> None:
    from deckland.mission.path import DeckPathConfig

    with pytest.raises(ValueError, match=re.escape("min_span_s: must be below window_s (1.0)")):
        DeckPathConfig(min_span_s=2.0, window_s=1.0)
