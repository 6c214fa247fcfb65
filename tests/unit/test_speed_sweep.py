"""Issue 11's evaluation side: highway family, fixed speeds, no speed prior, speed sweep plot."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from deckland.commands.campaign import checked_speeds_kmh, parse_speeds_kmh, with_compared
from deckland.eval.report import (
    success_by_speed,
    trial_speed_kmh,
    wilson_interval,
    write_speed_sweep,
)
from deckland.eval.scenarios import (
    FAMILIES,
    HIGHWAY_WORLD,
    family_speed_limit_kmh,
    fixed_speed_overrides,
    sample_scenario,
)
from deckland.eval.trial import build_setup
from deckland.sim.config import TrackKind, load_sim_config
from deckland.sim.knowledge import static_knowledge


def test_family_speed_limits_and_stress_within_them() -> None:
    assert family_speed_limit_kmh("outdoor") == pytest.approx(3.6 * math.sqrt(3.0 * 18.0))
    assert family_speed_limit_kmh("highway") == pytest.approx(108.0)
    for name, spec in FAMILIES.items():
        assert spec.truck_speed_kmh[1] <= family_speed_limit_kmh(name)
    assert FAMILIES["stress"].truck_speed_kmh == (15.0, 25.0)
    with pytest.raises(ValueError, match="family"):
        family_speed_limit_kmh("moon")


def test_highway_scenario_builds_its_road_and_traffic() -> None:
    for seed in range(5):
        sc = sample_scenario("highway", seed)
        assert 30.0 <= sc.truck_speed_mps * 3.6 <= 60.0
        cfg = load_sim_config(**sc.sim_overrides())
        assert cfg.world.track_kind is TrackKind.HIGHWAY
        assert cfg.truck.traffic_accel_mps2 == 0.5
        assert cfg.truck.traffic_max_speed_mps == pytest.approx(60.0 / 3.6)
    # the paper's families keep their overrides: no highway keys
    assert not set(HIGHWAY_WORLD) & set(sample_scenario("outdoor", 1).sim_overrides())
    fixed = load_sim_config(**{**sample_scenario("highway", 0).sim_overrides(),
                               **fixed_speed_overrides(50.0)})
    assert fixed.truck.speed_mps == pytest.approx(50.0 / 3.6)
    assert fixed.truck.traffic_accel_mps2 == 0.0
    with pytest.raises(ValueError, match="speed_kmh"):
        fixed_speed_overrides(float("nan"))


def test_highway_setup_has_no_speed_prior_and_the_truck_arrives_on_time() -> None:
    sc = sample_scenario("highway", 4)
    sim = load_sim_config(**{**sc.sim_overrides(), **fixed_speed_overrides(50.0)})
    setup = build_setup(sim)
    assert setup.mission.use_speed_prior is False
    assert setup.mission.estimator_config().prior_speed_mps is None
    track = static_knowledge(setup.sim).track
    s0 = setup.sim.truck.start_s_m
    assert s0 >= 0.0
    # the truck at its nominal speed reaches the hover point after the lead time (9 s)
    arrive, _ = track.point_at(s0 + sim.truck.speed_mps * 9.0)
    assert np.asarray(setup.mission.hover_point_w_m) == pytest.approx(arrive, abs=1e-6)
    # the paper's families keep the known-speed assumption
    paper = build_setup(load_sim_config(**sample_scenario("outdoor", 4).sim_overrides()))
    assert paper.mission.use_speed_prior is True
    assert paper.mission.truck_speed_prior_mps == pytest.approx(15.0 / 3.6)
    assert build_setup(sim, speed_prior=True).mission.use_speed_prior is True


def test_campaign_speed_options() -> None:
    assert parse_speeds_kmh("5,10, 15") == (5.0, 10.0, 15.0)
    with pytest.raises(argparse.ArgumentTypeError, match="--speeds-kmh"):
        parse_speeds_kmh("5,fast")
    assert checked_speeds_kmh("highway", 50.0, None) == (50.0,)
    assert checked_speeds_kmh("outdoor", None, None) == ()
    with pytest.raises(ValueError, match=r"--speed-kmh: 30 km/h exceeds the 26.5 km/h"):
        checked_speeds_kmh("stress", 30.0, None)
    with pytest.raises(ValueError, match="--speeds-kmh"):
        checked_speeds_kmh("highway", None, (5.0, -1.0))


def _results() -> pd.DataFrame:
    # ibvs: 10 km/h 3/4 landed (1 crash), 50 km/h 1/2; pbvs: 50 km/h 0/2
    return pd.DataFrame({
        "method": ["ibvs"] * 6 + ["pbvs"] * 2,
        "outcome": ["landed", "landed", "landed", "crashed", "landed", "timeout",
                    "aborted", "timeout"],
        "truck_speed_mps": [11.0 / 3.6] * 4 + [40.0 / 3.6] * 4,
        "truck_speed_at_detection_mps": [np.nan] * 4 + [47.6 / 3.6] * 2 + [np.nan] * 2,
        "fixed_speed_kmh": [np.nan] * 6 + [50.0, 52.0],
    })


def test_trial_speed_precedence_and_bins_with_wilson_intervals(tmp_path: Path) -> None:
    df = _results()
    sp = trial_speed_kmh(df)
    assert sp.tolist() == pytest.approx([11.0] * 4 + [47.6, 47.6, 50.0, 52.0])
    t = success_by_speed(df)
    assert t[["method", "speed_kmh", "trials", "landed", "crashed"]].values.tolist() == [
        ["ibvs", 10.0, 4, 3, 1], ["ibvs", 50.0, 2, 1, 0], ["pbvs", 50.0, 2, 0, 0]]
    lo, hi = wilson_interval(3, 4)
    assert t.loc[0, "ci_low"] == pytest.approx(lo) and t.loc[0, "ci_high"] == pytest.approx(hi)
    md = write_speed_sweep(df, tmp_path, "test")
    assert (tmp_path / "speed_sweep.png").stat().st_size > 1000
    text = md.read_text()
    assert "| ibvs | 10 | 4 | 3 | 1 | 75.0% |" in text
    assert "| pbvs | 50 | 2 | 0 | 0 | 0.0% |" in text
    assert success_by_speed(df.iloc[:0]).empty
    with pytest.raises(ValueError, match="bin_kmh"):
        success_by_speed(df, 0.0)


def test_compare_joins_another_campaign(tmp_path: Path) -> None:
    df = _results()
    df[df["method"] == "pbvs"].to_parquet(tmp_path / "results.parquet")
    both = with_compared(df[df["method"] == "ibvs"], "ibvs", [tmp_path])
    assert sorted(both["method"].unique()) == ["ibvs", "pbvs"] and len(both) == 8
    with pytest.raises(ValueError, match="--compare"):
        with_compared(df, "ibvs", [tmp_path / "missing"])
