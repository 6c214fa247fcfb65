"""Closed-loop IBVS on a kinematic camera model over a moving deck (pure geometry).

The UAV follows its heading-frame velocity command through a first-order lag and yaws at the
commanded rate; the gimbal tracks the deck with :class:`GimbalPitchController`; the deck's circle
is projected exactly. The servo features are the detected ellipse de-rotated into the virtual
camera of the landing pose (as :class:`deckland.mission.controller.MissionController` does), or
the raw features with the current gimbal angles. This checks the signs of the whole chain:
heading frame, gimbal angles, ``c_R_b`` and the feed-forward.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import camera_pose_world, project_circle, rotate_ellipse
from deckland.control.estimator import feed_forward_heading
from deckland.control.gimbal import GimbalPitchController
from deckland.control.ibvs import IbvsController
from deckland.control.limits import VehicleLimits, saturate_velocity
from deckland.frames import body_R_camera, camera_from_body, rot_z
from deckland.messages import GimbalAngles
from deckland.mission.landing_pose import features_from_ellipse, landing_pose

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])
DT = 1.0 / 30.0
TRUCK_V = np.array([15.0 / 3.6, 0.0, 0.0])


@dataclasses.dataclass
class Result:
    rel_m: np.ndarray  # UAV body minus deck centre at the end, ENU
    err: float  # final feature error norm
    t_s: float
    errors: list[float]


def servo(gain: float, feed_forward: bool, virtual: bool, start_rel: tuple[float, float, float],
          yaw0: float = 0.15, t_max: float = 12.0) -> Result:
    lp = landing_pose(CAM, B_T_C_M, 1.0, 0.5, math.pi / 2)
    ibvs = IbvsController(lp.s_star, lp.z_star_m, gain)
    gc = GimbalPitchController(desired_y_norm=float(lp.s_star[0, 1]), gain=0.8)
    lim = VehicleLimits()
    h_R_v = body_R_camera(0.0, math.pi / 2, 0.0)
    deck0 = np.array([0.0, 0.0, 1.5])
    p = deck0 + np.array(start_rel)
    yaw, pitch, v_w = yaw0, math.radians(60.0), TRUCK_V.copy()
    errors: list[float] = []
    t = 0.0
    err = math.nan
    while t < t_max:
        deck = deck0 + TRUCK_V * t
        if p[2] - deck[2] <= 0.5:
            break
        g = GimbalAngles(0.0, pitch, 0.0)
        pose = camera_pose_world(p, 0.0, 0.0, yaw, g, B_T_C_M)
        ell = project_circle(CAM, pose, deck, 1.0)
        assert ell is not None
        h_R_c = body_R_camera(0.0, pitch, 0.0)
        s_raw = features_from_ellipse(ell, CAM)
        if virtual:
            ev = rotate_ellipse(CAM, ell.center_px, ell.axes_px, ell.angle_deg, h_R_v.T @ h_R_c)
            assert ev is not None
            s, R = features_from_ellipse(ev, CAM), h_R_v
        else:
            s, R = s_raw, h_R_c
        c_R_b, c_t_b = camera_from_body(R, B_T_C_M)
        ff = feed_forward_heading(TRUCK_V, yaw) if feed_forward else np.zeros(4)
        u = saturate_velocity(ibvs.command(s, c_R_b, c_t_b, ff), lim)
        assert u is not None
        err = float(np.linalg.norm(s - lp.s_star))
        errors.append(err)
        pitch = gc.command(float(s_raw[0, 1]), pitch)
        v_w += (rot_z(yaw) @ u[:3] - v_w) * (DT / 0.3)
        p = p + v_w * DT
        yaw += u[3] * DT
        t += DT
    return Result(p - (deck0 + TRUCK_V * t), err, t, errors)


@pytest.mark.parametrize("start", [(-2.0, 0.5, 3.5), (1.0, -0.8, 3.0), (-3.0, 0.0, 4.5)])
def test_virtual_camera_ibvs_with_feed_forward_lands_on_the_deck(start) -> None:
    r = servo(gain=2.0, feed_forward=True, virtual=True, start_rel=start)
    assert r.rel_m[2] == pytest.approx(0.5, abs=0.05)  # reached the landing height
    assert r.t_s < 8.0
    assert r.err < 0.3
    assert math.hypot(r.rel_m[0], r.rel_m[1]) < 0.1  # above the deck centre
    # the feature error decreases (almost) monotonically
    e = np.array(r.errors)
    assert np.all(np.diff(e) < 0.02)


def test_without_feed_forward_the_uav_lags_behind_the_deck() -> None:
    with_ff = servo(gain=2.0, feed_forward=True, virtual=True, start_rel=(-2.0, 0.5, 3.5))
    no_ff = servo(gain=2.0, feed_forward=False, virtual=True, start_rel=(-2.0, 0.5, 3.5))
    lag_ff = abs(with_ff.rel_m[0])
    lag_no = -no_ff.rel_m[0]
    assert lag_no > 0.3  # behind the deck (it moves +x)
    assert lag_no > 5 * lag_ff


def test_raw_gimbal_features_hide_the_horizontal_error() -> None:
    # with the gimbal tracking the deck, servoing on the raw features leaves the UAV far behind
    # when it reaches the landing height: the reason the mission servoes in the virtual camera
    raw = servo(gain=2.0, feed_forward=True, virtual=False, start_rel=(-2.0, 0.5, 3.5))
    virt = servo(gain=2.0, feed_forward=True, virtual=True, start_rel=(-2.0, 0.5, 3.5))
    assert math.hypot(raw.rel_m[0], raw.rel_m[1]) > 0.3
    assert math.hypot(virt.rel_m[0], virt.rel_m[1]) < 0.1


def test_command_signs_in_the_heading_frame() -> None:
    lp = landing_pose(CAM, B_T_C_M, 1.0, 0.5, math.pi / 2)
    ibvs = IbvsController(lp.s_star, lp.z_star_m, 1.0)
    R = body_R_camera(0.0, math.pi / 2, 0.0)
    c_R_b, c_t_b = camera_from_body(R, B_T_C_M)
    zero = np.zeros(4)

    def cmd(rel: tuple[float, float, float], yaw: float = 0.0) -> np.ndarray:
        # deck at rel (ENU, from the body), UAV yawed by yaw, camera straight down
        pose = camera_pose_world(np.zeros(3), 0.0, 0.0, yaw, GimbalAngles(0, math.pi / 2, 0),
                                 B_T_C_M)
        ell = project_circle(CAM, pose, np.array(rel), 1.0)
        assert ell is not None
        return ibvs.command(features_from_ellipse(ell, CAM), c_R_b, c_t_b, zero)

    ahead = cmd((0.5, 0.0, -0.5))
    assert ahead[0] > 0 and abs(ahead[1]) < 1e-9
    left = cmd((0.0, 0.3, -0.5))
    assert left[1] > 0
    low = cmd((0.0, 0.0, -3.0))
    assert low[2] < 0  # deck far below: descend
    high = cmd((0.0, 0.0, -0.3))
    assert high[2] > 0  # too close: climb
    # a UAV facing north with the deck to the north: forward in its heading frame
    north = cmd((0.0, 0.5, -0.5), yaw=math.pi / 2)
    assert north[0] > 0 and abs(north[1]) < 1e-6
