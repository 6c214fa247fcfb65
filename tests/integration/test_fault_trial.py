"""A faults-family trial: the fault's window and the mission's states land in row and log."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from deckland.cli import main
from deckland.eval.scenarios import FAULT_FAMILY, sample_fault_for, sample_scenario
from deckland.eval.trial import ScenarioTrial, build_setup, run_trial
from deckland.sim.config import load_sim_config

SEED = 3


def test_fault_window_states_and_log() -> None:
    spec = sample_fault_for(FAULT_FAMILY, SEED, fault="odom_position_jump")
    assert spec is not None
    setup = build_setup(load_sim_config(**sample_scenario(FAULT_FAMILY, SEED).sim_overrides()))
    run = run_trial(dataclasses.replace(setup, fault=spec), SEED, duration_s=13.0)
    f = run.result.fault
    assert f is not None and f.name == "odom_position_jump" and f.injected
    assert f.start_s is not None and f.end_s is not None
    assert f.end_s - f.start_s == pytest.approx(spec.duration_s)
    # anchored when the deck came into view: after take-off, before the end
    assert 0.0 < f.start_s - spec.start_s < 13.0
    df = run.to_dataframe()
    active = df[df["fault_active"]]
    assert active["t_s"].min() >= f.start_s and active["t_s"].max() < f.end_s
    n_ticks = (min(f.end_s, run.result.sim_time_s) - f.start_s) * setup.sim.control_hz
    assert abs(len(active) - n_ticks) <= 1.0
    first = df[df["t_s"] >= f.start_s].iloc[0]
    assert f.state_at_start == first["mission_state"]
    row = run.result.as_row()
    assert row["fault_name"] == "odom_position_jump" and row["fault_params"] == spec.params_text()
    assert row["fault_delay_s"] == spec.start_s and row["fault_state_at_end"] == f.state_at_end
    assert row["fault_detectability"] == "observable"


def test_campaign_row_and_fly_replay_agree(capsys: pytest.CaptureFixture[str],
                                           tmp_path) -> None:  # type: ignore[no-untyped-def]
    row = ScenarioTrial(FAULT_FAMILY, duration_s=11.0)(8, SEED)  # trial 8: odom_position_jump
    assert row["fault_name"] == "odom_position_jump" and row["scn_family"] == "faults"
    assert main(["fly", "--family", "faults", "--seed", str(SEED), "--fault",
                 "odom_position_jump", "--duration-s", "11", "--no-video", "--json",
                 "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("fault_name", "fault_start_s", "fault_end_s", "fault_state_at_start",
              "outcome", "sim_time_s"):
        a, b = out[k], row[k]
        assert a == b or (isinstance(a, float) and math.isclose(a, b)), k
