"""Feature propagation over a lag (analytic projection) and the velocity-response model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.prediction import camera_displacement_w, propagate_plane_features
from deckland.control.response import (
    VelocityResponseModel,
    precompensate_command,
    precompensate_velocity,
    predict_relative_position,
    predict_velocity,
    relative_after_lag,
)
from deckland.frames import body_R_camera, rot_z

DECK_Z_M = 1.5


def deck_points_w(center_w: np.ndarray) -> np.ndarray:
    """Centre and four points of a 1.2 m square on the deck plane, ENU (5, 3)."""
    offs = np.array([[0, 0], [0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]], dtype=float)
    out = np.zeros((5, 3))
    out[:, :2] = center_w[:2] + offs
    out[:, 2] = DECK_Z_M
    return out


def project(points_w: np.ndarray, cam_w: np.ndarray, yaw: float, h_R_c: np.ndarray) -> np.ndarray:
    """Normalized features of world points for a camera at ``cam_w`` with ``w_R_c = Rz h_R_c``."""
    w_R_c = rot_z(yaw) @ h_R_c
    p_c = (points_w - cam_w) @ w_R_c
    return p_c[:, :2] / p_c[:, 2:3]


@pytest.mark.parametrize("pitch_deg", [90.0, 60.0])
def test_propagated_features_equal_projection_at_command_time(pitch_deg: float) -> None:
    """Deck at 4.2 m/s, UAV moving at (3.6, 0.4, -0.7) m/s and turning, 0.15 s lag."""
    lag = 0.15
    v_deck = np.array([4.2, 0.3, 0.0])
    v_uav = np.array([3.6, 0.4, -0.7])
    yaw0, yaw_rate = 0.3, 0.4
    yaw1 = yaw0 + yaw_rate * lag
    b_t_c = np.array([0.15, 0.02, -0.1])
    h_R_c = body_R_camera(0.0, math.radians(pitch_deg), 0.0)
    body0 = np.array([10.0, 5.0, 4.0])
    deck0 = np.array([10.8 if pitch_deg < 90 else 10.3, 5.2, DECK_Z_M])
    body1 = body0 + v_uav * lag
    deck1 = deck0 + v_deck * lag
    cam0 = body0 + rot_z(yaw0) @ b_t_c
    cam1 = body1 + rot_z(yaw1) @ b_t_c
    s0 = project(deck_points_w(deck0), cam0, yaw0, h_R_c)
    s1 = project(deck_points_w(deck1), cam1, yaw1, h_R_c)
    d_cam = camera_displacement_w(body1 - body0, b_t_c, yaw0, yaw1)
    assert d_cam == pytest.approx(cam1 - cam0, abs=1e-12)
    got = propagate_plane_features(
        s0, h_R_c, float(cam0[2] - DECK_Z_M), v_deck * lag - d_cam, yaw0, yaw1
    )
    assert got == pytest.approx(s1, abs=1e-12)
    assert np.max(np.abs(s1 - s0)) > 0.02  # the lag mattered


def test_zero_lag_is_identity_and_bad_input() -> None:
    h_R_c = body_R_camera(0.0, math.pi / 2, 0.0)
    s = np.array([[0.1, -0.05], [0.2, 0.1], [-0.1, 0.0]])
    assert propagate_plane_features(s, h_R_c, 3.0, np.zeros(3), 0.2, 0.2) == pytest.approx(s)
    with pytest.raises(ValueError, match="camera_height_m"):
        propagate_plane_features(s, h_R_c, -1.0, np.zeros(3), 0.0, 0.0)
    with pytest.raises(ValueError, match="relative_displacement_w_m"):
        propagate_plane_features(s, h_R_c, 2.0, np.array([np.nan, 0, 0]), 0.0, 0.0)
    forward = body_R_camera(0.0, 0.0, 0.0)  # looking at the horizon: rays miss the plane
    with pytest.raises(ValueError, match="plane"):
        propagate_plane_features(np.array([[0.0, -0.2]]), forward, 2.0, np.zeros(3), 0.0, 0.0)


def test_precompensation_makes_a_slow_first_order_loop_respond_nominally() -> None:
    """Simulate tau v' = G u - v with u pre-compensated; compare with the nominal response."""
    slow = VelocityResponseModel(tau_s=1.0, steady_gain=0.94)
    nominal_tau = 0.49
    dt = 1e-3
    v = np.zeros(2)
    vd = np.array([4.0, -1.0])
    for _ in range(int(1.0 / dt)):
        u = precompensate_velocity(vd, v, slow, nominal_tau)
        v = v + dt * (slow.steady_gain * u - v) / slow.tau_s
    expected = vd * (1.0 - math.exp(-1.0 / nominal_tau))
    assert v == pytest.approx(expected, abs=5e-3)
    # the nominal vehicle gets the command unchanged (bit for bit)
    nominal = VelocityResponseModel(tau_s=nominal_tau)
    assert np.array_equal(precompensate_velocity(vd, v, nominal, nominal_tau), vd)


def test_predictions_match_the_model_solution() -> None:
    m = VelocityResponseModel(tau_s=0.8, steady_gain=0.9)
    v0, u, vt = np.array([1.0]), np.array([5.0]), np.array([4.0])
    T = 1.3
    # numerical integration of the model
    dt = 1e-4
    v, rel = v0.copy(), np.array([2.0])
    for _ in range(round(T / dt)):
        rel = rel + dt * (vt - v)
        v = v + dt * (m.steady_gain * u - v) / m.tau_s
    assert predict_velocity(v0, u, m, T) == pytest.approx(v, abs=1e-3)
    assert predict_relative_position(np.array([2.0]), vt, v0, u, m, T) == pytest.approx(
        rel, abs=1e-3
    )
    with pytest.raises(ValueError, match="horizon_s"):
        predict_velocity(v0, u, m, -1.0)
    with pytest.raises(ValueError, match="steady_gain"):
        VelocityResponseModel(tau_s=1.0, steady_gain=2.0)
    with pytest.raises(ValueError, match="tau_s"):
        VelocityResponseModel(tau_s=0.0)


def test_heading_frame_wrappers_rotate_consistently() -> None:
    """Shaping in H at yaw psi equals shaping the ENU vectors rotated into H."""
    m = VelocityResponseModel(tau_s=0.95, steady_gain=0.94)
    yaw = 0.7
    c, s = math.cos(yaw), math.sin(yaw)
    v_w = np.array([3.0, 1.0, -0.2])
    v_h = np.array([c * v_w[0] + s * v_w[1], -s * v_w[0] + c * v_w[1]])
    cmd = np.array([4.0, -0.5, -0.8, 0.1])
    out = precompensate_command(cmd, v_w, yaw, m, 0.49)
    assert out[:2] == pytest.approx(precompensate_velocity(cmd[:2], v_h, m, 0.49))
    assert out[2:] == pytest.approx(cmd[2:])  # vertical and yaw rate untouched
    bad = precompensate_command(np.array([np.nan, 0, 0, 0]), v_w, yaw, m, 0.49)
    assert np.isnan(bad[0])
    u_w = np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])
    rel = np.array([2.0, -1.0])
    got = relative_after_lag(rel, [4.0, 0.5], v_w, cmd, yaw, m, 0.5)
    assert got == pytest.approx(predict_relative_position(rel, [4.0, 0.5], v_w[:2], u_w, m, 0.5))
