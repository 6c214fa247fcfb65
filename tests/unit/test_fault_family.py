"""The ``faults`` family: outdoor conditions plus one fault, round-robin; its report table."""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pandas as pd
import pytest

from deckland.cli import main
from deckland.eval.campaign import trial_seed
from deckland.eval.report import fault_summary, fault_table
from deckland.eval.scenarios import (
    FAULT_FAMILY,
    fault_for_trial,
    sample_fault_for,
    sample_scenario,
)
from deckland.sim.faults import FaultName, fault_names


def test_a_faults_trial_is_the_outdoor_trial_of_the_same_seed() -> None:
    for seed in (0, 7, 123456789):
        f, o = sample_scenario(FAULT_FAMILY, seed), sample_scenario("outdoor", seed)
        assert f.family == "faults"
        assert dataclasses.replace(f, family="outdoor") == o
        assert sample_fault_for("outdoor", seed) is None


def test_round_robin_gives_every_fault_at_least_30_of_600() -> None:
    counts = Counter(fault_for_trial(i) for i in range(600))
    assert set(counts) == set(FaultName)
    assert min(counts.values()) == 33 and max(counts.values()) == 34


def test_a_campaign_trial_is_replayed_by_its_seed_and_fault_name() -> None:
    for trial in range(40):
        seed = trial_seed(0, trial)
        spec = sample_fault_for(FAULT_FAMILY, seed, trial=trial)
        assert spec is not None and spec.name is fault_for_trial(trial)
        assert spec == sample_fault_for(FAULT_FAMILY, seed, fault=spec.name.value)
    # seed alone: the (seed mod 18)-th fault
    by_seed = sample_fault_for(FAULT_FAMILY, 39)
    assert by_seed is not None and by_seed.name is list(FaultName)[39 % 18]
    # different seeds, different draws of the same fault
    a = sample_fault_for(FAULT_FAMILY, 1, fault="wind_gust_burst")
    b = sample_fault_for(FAULT_FAMILY, 2, fault="wind_gust_burst")
    assert a is not None and b is not None and a.params != b.params


def test_bad_fault_requests_are_named() -> None:
    with pytest.raises(ValueError, match="unknown fault 'lava'"):
        sample_fault_for(FAULT_FAMILY, 1, fault="lava")
    with pytest.raises(ValueError, match="only the 'faults' family"):
        sample_fault_for("outdoor", 1, fault="camera_freeze")
    with pytest.raises(ValueError, match="seed"):
        sample_fault_for(FAULT_FAMILY, -3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["campaign", "--family", "faults", "--trials", "2", "--fault", "lava"],
         "--fault: fault: unknown fault 'lava'"),
        (["campaign", "--family", "outdoor", "--trials", "2", "--fault", "camera_freeze"],
         "--fault: needs --family faults"),
        (["fly", "--family", "faults", "--fault", "lava"], "--fault: fault: unknown fault"),
        (["fly", "--fault", "laser_dead"], "--fault: needs --family faults"),
    ],
)
def test_cli_rejects_bad_fault_options(argv: list[str], message: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_fault_table_matches_a_hand_count() -> None:
    rows = [
        # fault, outcome, cause, mission state at the end, tries, time, injected, start, end
        ("camera_freeze", "landed", "none", "touchdown", 1, 5.0, True, "servo", "touchdown"),
        ("camera_freeze", "landed", "none", "touchdown", 2, 61.0, True, "servo", "abort"),
        ("camera_freeze", "crashed", "deck_edge", "touchdown", 1, np.nan, True, "servo",
         "touchdown"),
        ("camera_freeze", "crashed", "none", "touchdown", 1, np.nan, True, "blind_final",
         "touchdown"),
        ("camera_freeze", "timeout", "none", "wait_for_vehicle", 2, np.nan, True, "servo",
         "abort"),
        ("camera_freeze", "timeout", "none", "servo", 2, np.nan, False, "none", "none"),
        ("laser_dead", "aborted", "none", "failed", 2, np.nan, True, "servo", "abort"),
    ]
    df = pd.DataFrame(rows, columns=["fault_name", "outcome", "crash_cause", "mission_state",
                                     "tries", "time_to_land_s", "fault_injected",
                                     "fault_state_at_start", "fault_state_at_end"])
    s = {r["fault"]: r for r in fault_summary(df)}
    assert list(s) == ["camera_freeze", "laser_dead"]  # catalog order
    c = s["camera_freeze"]
    assert (c["trials"], c["injected"], c["landed"], c["landed_first_try"]) == (6, 5, 2, 1)
    assert (c["safe_aborts"], c["crashes"], c["off_deck"], c["unsafe_timeouts"]) == (1, 1, 1, 1)
    assert c["median_time_to_land_s"] == 33.0 and c["median_first_try_time_to_land_s"] == 5.0
    assert c["state_at_start"] == "servo (80%)" and c["state_at_end"] == "touchdown (60%)"
    assert s["laser_dead"]["safe_aborts"] == 1 and s["laser_dead"]["detectability"] == "detectable"
    table = fault_table(df)
    assert ("| camera_freeze | 6 | 5 | 2 (33%; 1) | 1 | 1 | 1 | 1 | 33.00 (5.00) | servo (80%) |"
            in table)
    assert fault_table(df.drop(columns="fault_name")) == ""
    assert len(fault_names()) == 18
