"""Properties of the IBVS law: finite differences, finiteness, convergence on a kinematic UAV."""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from deckland.control.ibvs import IbvsController, ibvs_command, point_interaction_matrix
from deckland.frames import body_R_camera, camera_from_body, rot_z

finite = st.floats(-1.0, 1.0, allow_nan=False)


def _project(points_c: np.ndarray) -> np.ndarray:
    return points_c[:, :2] / points_c[:, 2:3]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
)
def test_interaction_matrix_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 5
    pts = np.column_stack([rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(0.8, 6.0, n)])
    v = rng.uniform(-1.0, 1.0, 3)
    w = rng.uniform(-1.0, 1.0, 3)
    h = 1e-6

    def moved(sign: float) -> np.ndarray:
        # The camera moves by the twist (v, w) for time sign*h; points are fixed in the world.
        R, _ = cv2.Rodrigues(sign * h * w)
        t = sign * h * v
        return _project((pts - t) @ R)  # R.T @ (P - t) for each row

    numeric = (moved(1.0) - moved(-1.0)).ravel() / (2 * h)
    L = point_interaction_matrix(_project(pts), pts[:, 2])
    np.testing.assert_allclose(L @ np.concatenate([v, w]), numeric, rtol=1e-5, atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(
    s=st.lists(finite, min_size=10, max_size=10),
    ds=st.lists(st.floats(-0.5, 0.5), min_size=10, max_size=10),
    z=st.floats(0.05, 50.0),
    gain=st.floats(1e-3, 10.0),
    rpy=st.tuples(st.floats(-3.2, 3.2), st.floats(-1.6, 1.6), st.floats(-3.2, 3.2)),
    t=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    v_ff=st.lists(st.floats(-20.0, 20.0), min_size=4, max_size=4),
)
def test_finite_input_gives_finite_command(
    s: list[float],
    ds: list[float],
    z: float,
    gain: float,
    rpy: tuple[float, float, float],
    t: list[float],
    v_ff: list[float],
) -> None:
    s_star = np.reshape(s, (5, 2))
    cur = s_star + np.reshape(ds, (5, 2))
    c_R_b = body_R_camera(*rpy).T
    v = ibvs_command(cur, s_star, z, gain, c_R_b, np.asarray(t), np.asarray(v_ff))
    assert v.shape == (4,)
    assert np.all(np.isfinite(v))


# A kinematic UAV (position + yaw, velocity commands in the heading frame) above a static deck.
DECK_POINTS_W = np.array(
    [[0.0, 0.0, 0.0], [-0.6, 0.6, 0.0], [0.6, 0.6, 0.0], [0.6, -0.6, 0.0], [-0.6, -0.6, 0.0]]
)
B_T_C_M = np.array([0.12, 0.0, -0.15])
GIMBAL_PITCH_RAD = np.pi / 2


def _features(p_w: np.ndarray, yaw: float) -> np.ndarray:
    b_R_c = body_R_camera(0.0, GIMBAL_PITCH_RAD, 0.0)
    w_R_c = rot_z(yaw) @ b_R_c
    cam_w = p_w + rot_z(yaw) @ B_T_C_M
    return _project((DECK_POINTS_W - cam_w) @ w_R_c)


@settings(max_examples=40, deadline=None)
@given(
    dx=st.floats(-0.6, 0.6),
    dy=st.floats(-0.6, 0.6),
    dz=st.floats(-0.4, 1.0),
    dyaw=st.floats(-0.4, 0.4),
)
def test_error_decreases_every_step_until_convergence(
    dx: float, dy: float, dz: float, dyaw: float
) -> None:
    z_star = 2.0
    # Desired pose: the camera centre straight above the deck at height z_star.
    goal = np.array([0.0, 0.0, z_star]) - B_T_C_M
    s_star = _features(goal, 0.0)
    ctrl = IbvsController(s_star, z_star, gain=0.5)
    c_R_b, c_t_b = camera_from_body(body_R_camera(0.0, GIMBAL_PITCH_RAD, 0.0), B_T_C_M)
    p, yaw, dt = goal + np.array([dx, dy, dz]), dyaw, 0.02
    err = np.linalg.norm(ctrl.error(_features(p, yaw)))
    for _ in range(2000):
        if err < 1e-6:
            break
        v = ctrl.command(_features(p, yaw), c_R_b, c_t_b, np.zeros(4))
        p = p + rot_z(yaw) @ v[:3] * dt
        yaw += v[3] * dt
        new_err = np.linalg.norm(ctrl.error(_features(p, yaw)))
        assert new_err < err, f"error grew from {err} to {new_err}"
        err = new_err
    assert err < 1e-6
    np.testing.assert_allclose(p, goal, atol=1e-5)
    assert abs(yaw) < 1e-5
