"""The landing mission end to end on rendered pixels: a seed lands, the CLI writes its files."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from deckland.cli import main
from deckland.eval.trial import Outcome, build_setup, run_trial


@pytest.fixture(scope="module")
def landed_run():  # type: ignore[no-untyped-def]
    return run_trial(build_setup(), seed=1, duration_s=30.0)


def test_fixed_seed_lands_on_the_deck(landed_run) -> None:  # type: ignore[no-untyped-def]
    r = landed_run.result
    assert r.outcome is Outcome.LANDED, r
    assert r.tries == 1
    assert 0.0 < r.time_to_land_s <= 6.5  # the paper: 5.8-6.5 s from first detection
    assert r.touchdown_offset_m < 0.55  # feet inside the 1.5 m deck
    assert r.touchdown_rel_speed_mps < 2.5
    df = landed_run.to_dataframe()
    states = list(dict.fromkeys(df["mission_state"]))
    assert states[:4] == ["goto_hover", "wait_for_vehicle", "catch_up", "servo"]
    assert states[-1] in ("touchdown", "landed")
    # The first detection is the deck passing below the hover point (truth: truck nearby).
    t0 = r.first_detection_t_s
    row = df.iloc[int(np.searchsorted(df["t_s"], t0))]
    dist = math.hypot(row["deck_x_m"] - row["uav_x_m"], row["deck_y_m"] - row["uav_y_m"])
    assert dist < 6.0


def test_every_command_is_finite_and_within_limits(landed_run) -> None:  # type: ignore[no-untyped-def]
    df = landed_run.to_dataframe()
    cfg = landed_run.setup.sim.multirotor
    cmd = df[["cmd_vx_mps", "cmd_vy_mps", "cmd_vz_mps", "cmd_yaw_rate_radps"]].to_numpy()
    assert np.all(np.isfinite(cmd))
    assert np.all(np.hypot(cmd[:, 0], cmd[:, 1]) <= cfg.max_horizontal_speed_mps + 1e-9)
    assert np.all(np.abs(cmd[:, 2]) <= cfg.max_vertical_speed_mps + 1e-9)
    assert np.all(np.abs(cmd[:, 3]) <= cfg.max_yaw_rate_radps + 1e-9)


def test_same_seed_same_trial() -> None:
    setup = build_setup()
    a = run_trial(setup, seed=3, duration_s=12.0)
    b = run_trial(setup, seed=3, duration_s=12.0)
    pd.testing.assert_frame_equal(a.to_dataframe(), b.to_dataframe())
    assert a.result.summary() | {"wall_time_s": 0} == b.result.summary() | {"wall_time_s": 0}


def test_fly_cli_writes_report_log_and_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "fly"
    rc = main(["fly", "--seed", "2", "--out", str(out), "--json", "--duration-s", "30"])
    assert rc == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    summary = json.loads(last)
    assert set(summary) == {
        "outcome", "time_to_land_s", "touchdown_offset_m", "touchdown_rel_speed_mps",
        "first_detection_t_s", "tries", "sim_time_s", "wall_time_s", "seed", "truck_speed_mps",
    }
    assert summary["seed"] == 2 and summary["truck_speed_mps"] == pytest.approx(15 / 3.6)
    assert summary["outcome"] == "landed"
    for name in ("report.png", "camera.mp4", "log.parquet"):
        assert (out / name).stat().st_size > 1000, name
    log = pd.read_parquet(out / "log.parquet")
    assert {"t_s", "uav_x_m", "cmd_vx_mps", "mission_state"} <= set(log.columns)
    assert log["t_s"].iloc[-1] == pytest.approx(summary["sim_time_s"])


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["fly", "--speed-kmh", "-3"], "--speed-kmh"),
        (["fly", "--seed", "-1"], "--seed"),
        (["fly", "--config", "/nonexistent/x.toml"], "x.toml"),
        (["fly", "--family", "moon"], "unknown family 'moon'"),
        (["fly", "--duration-s", "0"], "duration_s"),
    ],
)
def test_fly_bad_arguments(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert match in capsys.readouterr().err


def test_fly_family_replays_the_campaign_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from deckland.eval.scenarios import sample_scenario

    argv = ["fly", "--family", "stress", "--seed", "5", "--out", str(tmp_path), "--no-video",
            "--json", "--duration-s", "4"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["truck_speed_mps"] == pytest.approx(sample_scenario("stress", 5).truck_speed_mps)
    assert summary["sim_time_s"] == pytest.approx(4.0)
    assert not (tmp_path / "camera.mp4").exists()
