import json
from pathlib import Path

import numpy as np
import pytest

from deckland.control.ibvs import (
    UAV_JACOBIAN,
    IbvsController,
    ibvs_command,
    point_interaction_matrix,
    velocity_twist,
)
from deckland.frames import rotation_from_rpy


def _cases(shared_dir: Path) -> list[dict]:
    path = shared_dir / "oracles" / "ibvs_cases.json"
    if not path.is_file():
        pytest.skip(f"ViSP oracle file missing: {path}")
    cases = json.loads(path.read_text())["cases"]
    assert len(cases) == 300
    return cases


def test_every_visp_case_matches_command_and_interaction_matrix(shared_dir: Path) -> None:
    for i, c in enumerate(_cases(shared_dir)):
        exp = c["expected"]
        L = point_interaction_matrix(c["s_star"], c["z_star_m"])
        np.testing.assert_allclose(L, exp["interaction_matrix"], rtol=0, atol=1e-9, err_msg=f"{i}")
        task = L @ velocity_twist(c["c_R_b"], c["c_t_b_m"]) @ UAV_JACOBIAN
        np.testing.assert_allclose(task, exp["task_jacobian"], rtol=0, atol=1e-9, err_msg=f"{i}")
        assert np.linalg.matrix_rank(task, tol=1e-6 * np.linalg.norm(task, 2)) == exp["rank"]
        v = ibvs_command(
            c["s"], c["s_star"], c["z_star_m"], c["gain"], c["c_R_b"], c["c_t_b_m"], c["v_ff"]
        )
        np.testing.assert_allclose(v, exp["command"], rtol=0, atol=1e-9, err_msg=f"case {i}")


def test_controller_matches_stateless_law_on_visp_cases(shared_dir: Path) -> None:
    for c in _cases(shared_dir)[:60]:
        ctrl = IbvsController(c["s_star"], c["z_star_m"], c["gain"])
        v = ctrl.command(c["s"], c["c_R_b"], c["c_t_b_m"], c["v_ff"])
        np.testing.assert_allclose(v, c["expected"]["command"], rtol=0, atol=1e-9)


def test_interaction_matrix_rows_are_the_corrected_formula() -> None:
    L = point_interaction_matrix([[0.3, -0.2]], 2.0)
    x, y, z = 0.3, -0.2, 2.0
    np.testing.assert_allclose(L[0], [-1 / z, 0, x / z, x * y, -(1 + x * x), y])
    np.testing.assert_allclose(L[1], [0, -1 / z, y / z, 1 + y * y, -x * y, -x])


def test_uav_jacobian_selects_vx_vy_vz_wz() -> None:
    twist = UAV_JACOBIAN @ np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(twist, [1, 2, 3, 0, 0, 4])


def test_at_goal_returns_exactly_feed_forward() -> None:
    s_star = np.array([[0.0, 0.1], [-0.2, -0.1], [0.2, -0.1], [0.2, 0.3], [-0.2, 0.3]])
    v_ff = np.array([4.17, -0.3, 0.1, 0.02])
    R = rotation_from_rpy(0.1, 1.2, -0.3)
    v = ibvs_command(s_star, s_star, 1.0, 0.7, R.T, np.array([0.1, 0.0, -0.2]), v_ff)
    assert np.array_equal(v, v_ff)


S_STAR = np.array([[0.0, 0.1], [-0.2, -0.1], [0.2, -0.1], [0.2, 0.3], [-0.2, 0.3]])
GOOD = dict(
    s=S_STAR + 0.01,
    s_star=S_STAR,
    z_star_m=1.0,
    gain=0.5,
    c_R_b=np.eye(3),
    c_t_b_m=np.zeros(3),
    v_ff=np.zeros(4),
)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("s", np.zeros((4, 2)), "s: expected shape"),
        ("s_star", np.zeros((5, 3)), "s_star: expected shape"),
        ("s", np.full((5, 2), np.nan), "s: contains NaN"),
        ("v_ff", [0.0, np.inf, 0.0, 0.0], "v_ff: contains NaN"),
        ("v_ff", np.zeros(3), "v_ff: expected shape"),
        ("z_star_m", 0.0, "z_star_m: must be > 0"),
        ("z_star_m", -1.0, "z_star_m: must be > 0"),
        ("z_star_m", float("nan"), "z_star_m: must be finite"),
        ("gain", 0.0, "gain: must be > 0"),
        ("gain", -0.5, "gain: must be > 0"),
        ("c_R_b", np.diag([1.0, 1.0, -1.0]), "c_R_b: not a rotation"),
        ("c_R_b", 2 * np.eye(3), "c_R_b: not a rotation"),
        ("c_R_b", np.eye(4), "c_R_b: expected shape"),
        ("c_t_b_m", [0.0, np.nan, 0.0], "c_t_b_m: contains NaN"),
    ],
)
def test_bad_input_names_the_argument(field: str, value: object, match: str) -> None:
    kwargs = dict(GOOD)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        ibvs_command(**kwargs)  # type: ignore[arg-type]


def test_controller_rejects_bad_construction() -> None:
    with pytest.raises(ValueError, match="gain"):
        IbvsController(S_STAR, 1.0, 0.0)
    with pytest.raises(ValueError, match="z_star_m"):
        IbvsController(S_STAR, -2.0, 1.0)
    with pytest.raises(TypeError, match="s_star"):
        IbvsController("not an array", 1.0, 1.0)


def test_depth_per_point_and_bad_depths() -> None:
    pts = np.array([[0.1, 0.2], [0.3, -0.1]])
    L = point_interaction_matrix(pts, [1.0, 2.0])
    np.testing.assert_allclose(L[2:], point_interaction_matrix(pts[1:], 2.0))
    with pytest.raises(ValueError, match="depth_m"):
        point_interaction_matrix(pts, [1.0, 0.0])
    with pytest.raises(ValueError, match="depth_m"):
        point_interaction_matrix(pts, [1.0, 2.0, 3.0])
