"""The position-based baseline flies the same mission on the same simulator and seeds."""

import numpy as np
import pytest

from deckland.baselines.pbvs import PbvsConfig
from deckland.eval.trial import Method, Outcome, build_setup, run_trial


def test_pbvs_lands_on_a_fixed_seed_within_limits() -> None:
    run = run_trial(build_setup(), seed=1, method=Method.PBVS, duration_s=30.0)
    r = run.result
    assert r.outcome is Outcome.LANDED, r
    assert r.touchdown_offset_m < 0.55
    df = run.to_dataframe()
    assert "servo" in set(df["mission_state"])
    cmd = df[["cmd_vx_mps", "cmd_vy_mps", "cmd_vz_mps", "cmd_yaw_rate_radps"]].to_numpy()
    assert np.all(np.isfinite(cmd))
    # In SERVO the baseline never climbs and descends only while aligned over the deck.
    servo = df[df["mission_state"] == "servo"]
    assert (servo["cmd_vz_mps"] <= 1e-9).all()
    assert (servo["cmd_vz_mps"] < -0.5).any()


def test_pbvs_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="position_gain_per_s"):
        PbvsConfig(position_gain_per_s=0.0)
    with pytest.raises(ValueError, match="align_radius_slope"):
        PbvsConfig(align_radius_slope=-1.0)
