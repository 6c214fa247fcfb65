import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deckland import frames as fr

angles = st.floats(-math.pi + 1e-3, math.pi - 1e-3)


@settings(max_examples=100, deadline=None)
@given(r=angles, p=st.floats(-1.5, 1.5), y=angles)
def test_rpy_roundtrip_and_order(r: float, p: float, y: float) -> None:
    R = fr.rotation_from_rpy(r, p, y)
    assert fr.is_rotation(R)
    np.testing.assert_allclose(R, fr.rot_z(y) @ fr.rot_y(p) @ fr.rot_x(r), atol=1e-12)
    np.testing.assert_allclose(fr.rpy_from_rotation(R), (r, p, y), atol=1e-9)


def test_positive_pitch_looks_down_in_flu() -> None:
    nose = fr.rotation_from_rpy(0.0, 0.3, 0.0) @ np.array([1.0, 0.0, 0.0])
    assert nose[2] < 0.0  # z up: the nose points below the horizon
    # A gimbal pitched pi/2 has its optical axis straight down, image x to the right (-y in FLU).
    b_R_c = fr.body_R_camera(0.0, math.pi / 2, 0.0)
    np.testing.assert_allclose(b_R_c @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(b_R_c @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(b_R_c @ [0, 1, 0], [-1, 0, 0], atol=1e-12)


def test_gimbal_lock_branch() -> None:
    R = fr.rotation_from_rpy(0.0, math.pi / 2, 0.7)
    r, p, y = fr.rpy_from_rotation(R)
    np.testing.assert_allclose(fr.rotation_from_rpy(r, p, y), R, atol=1e-9)


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(fr.skew(a) @ b, np.cross(a, b))
    np.testing.assert_allclose(fr.skew(a).T, -fr.skew(a))


def test_velocity_twist_transforms_a_rigid_motion() -> None:
    rng = np.random.default_rng(2)
    b_R_c = fr.rotation_from_rpy(*rng.uniform(-1, 1, 3))
    b_t_c = rng.normal(size=3)
    c_R_b, c_t_b = fr.camera_from_body(b_R_c, b_t_c)
    v_b, w_b = rng.normal(size=3), rng.normal(size=3)
    # Velocity of the camera origin: v_b + w_b x b_t_c, expressed in the camera frame.
    expected_v_c = c_R_b @ (v_b + np.cross(w_b, b_t_c))
    twist_c = fr.velocity_twist(c_R_b, c_t_b) @ np.concatenate([v_b, w_b])
    np.testing.assert_allclose(twist_c[:3], expected_v_c, atol=1e-12)
    np.testing.assert_allclose(twist_c[3:], c_R_b @ w_b, atol=1e-12)


def test_ned_enu_and_frd_flu_conversions() -> None:
    np.testing.assert_array_equal(fr.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(fr.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(fr.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(fr.frd_to_flu([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])
    # Yaw 0 in ENU (facing east) is heading 90 deg in NED.
    assert fr.yaw_ned_from_enu(0.0) == pytest.approx(math.pi / 2)
    assert fr.yaw_enu_from_ned(fr.yaw_ned_from_enu(0.4)) == pytest.approx(0.4)
    enu_R_flu = fr.rotation_from_rpy(0.1, -0.2, 0.3)
    ned_R_frd = fr.enu_flu_to_ned_frd(enu_R_flu)
    assert fr.is_rotation(ned_R_frd)
    v_flu = np.array([1.0, 0.5, -0.2])
    np.testing.assert_allclose(
        fr.enu_to_ned(enu_R_flu @ v_flu), ned_R_frd @ fr.flu_to_frd(v_flu), atol=1e-12
    )
    np.testing.assert_allclose(fr.ned_frd_to_enu_flu(ned_R_frd), enu_R_flu, atol=1e-12)
    _r, _p, y = fr.rpy_from_rotation(ned_R_frd)
    assert y == pytest.approx(fr.yaw_ned_from_enu(0.3))


def test_rotation_checks_and_errors() -> None:
    assert not fr.is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not fr.is_rotation(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="c_R_b: not a rotation"):
        fr.velocity_twist(np.eye(3) * 2, np.zeros(3))
    with pytest.raises(ValueError, match="c_t_b_m: expected shape"):
        fr.velocity_twist(np.eye(3), np.zeros(2))
    with pytest.raises(ValueError, match="roll_rad"):
        fr.rotation_from_rpy(float("nan"), 0.0, 0.0)
    assert fr.wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
