import math

import numpy as np
import pandas as pd
import pytest

from deckland.eval.report import campaign_summary, wilson_interval
from deckland.eval.scenarios import FAMILIES, sample_scenario
from deckland.sim.config import load_sim_config


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_sampling_is_deterministic_and_within_documented_ranges(family: str) -> None:
    spec = FAMILIES[family]
    glares = 0
    for seed in range(200):
        s = sample_scenario(family, seed)
        assert s == sample_scenario(family, seed)
        lo, hi = spec.truck_speed_kmh
        assert lo - 1e-9 <= s.truck_speed_mps * 3.6 <= hi + 1e-9
        assert spec.wind_speed_mps[0] <= s.wind_speed_mps <= spec.wind_speed_mps[1]
        assert spec.gust_sigma_mps[0] <= s.gust_sigma_mps <= spec.gust_sigma_mps[1]
        el = math.degrees(s.sun_elevation_rad)
        assert spec.sun_elevation_deg[0] - 1e-9 <= el <= spec.sun_elevation_deg[1] + 1e-9
        assert spec.exposure[0] <= s.exposure <= spec.exposure[1]
        assert spec.command_latency_s[0] <= s.command_latency_s <= spec.command_latency_s[1]
        assert spec.distractor_count[0] <= s.distractor_count <= spec.distractor_count[1]
        glares += s.glare
        if s.glare:
            assert spec.glare_strength[0] <= s.glare_strength <= spec.glare_strength[1]
        load_sim_config(**s.sim_overrides())  # every sample is a valid simulator config
    # The glare frequency matches the family's probability (binomial, 200 draws, 4 sigma).
    p = spec.glare_probability
    assert abs(glares - 200 * p) <= 4 * math.sqrt(200 * p * (1 - p)) + 1e-9
    assert len({sample_scenario(family, k).wind_direction_rad for k in range(20)}) > 1 or (
        spec.wind_speed_mps[1] == 0.0
    )


def test_bad_family_and_seed() -> None:
    with pytest.raises(ValueError, match="family: unknown family 'moon'"):
        sample_scenario("moon", 1)
    with pytest.raises(ValueError, match="seed"):
        sample_scenario("indoor", -1)


def test_summary_matches_a_hand_count() -> None:
    df = pd.DataFrame(
        {
            "outcome": ["landed", "landed", "crashed", "aborted", "landed", "timeout"],
            "time_to_land_s": [5.0, 6.0, np.nan, np.nan, 7.0, np.nan],
            "truck_speed_mps": [15 / 3.6, 15 / 3.6, 15 / 3.6, 30 / 3.6, 30 / 3.6, 30 / 3.6],
            "abort_reasons": ["", "deck_lost", "", "deck_lost,too_fast", "", np.nan],
        }
    )
    s = campaign_summary(df)
    assert s["aborts_by_reason"] == {"deck_lost": 2, "too_fast": 1}
    assert s["trials"] == 6 and s["landed"] == 3 and s["success_rate"] == 0.5
    assert s["by_outcome"] == {"aborted": 1, "crashed": 1, "landed": 3, "timeout": 1}
    assert s["time_to_land_s"]["median"] == 6.0
    assert s["time_to_land_s"]["p10"] == pytest.approx(5.2)
    assert s["by_speed_kmh"]["15"]["landed"] == 2 and s["by_speed_kmh"]["15"]["trials"] == 3
    assert s["by_speed_kmh"]["30"]["success_rate"] == pytest.approx(1 / 3)


def test_wilson_interval_known_values() -> None:
    # 19 of 22 (the paper's outdoor result): Wilson 95% interval 0.666-0.953.
    lo, hi = wilson_interval(19, 22)
    assert lo == pytest.approx(0.6665, abs=5e-4) and hi == pytest.approx(0.9526, abs=5e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=5e-4)


def test_report_with_zero_and_full_success_bins(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from deckland.eval.report import write_campaign_report

    # 0 of 7 is a case where the Wilson lower bound rounds to 5.6e-17, above the 0 % rate.
    assert wilson_interval(0, 7)[0] > 0.0
    n_fail = 7
    df = pd.DataFrame(
        {
            "outcome": ["landed", "landed"] + ["timeout"] * n_fail,
            "time_to_land_s": [4.0, 62.0] + [np.nan] * n_fail,
            "touchdown_offset_m": [0.1, 0.2] + [np.nan] * n_fail,
            "touchdown_rel_speed_mps": [1.4, 1.3] + [np.nan] * n_fail,
            "truck_speed_mps": [15 / 3.6, 15 / 3.6] + [45 / 3.6] * n_fail,
        }
    )
    path = write_campaign_report(df, tmp_path, "zero and full bins")
    text = path.read_text()
    assert "| 15 | 2 | 2 | 100.0% |" in text and "| 45 | 7 | 0 | 0.0% |" in text
    assert (tmp_path / "success_vs_speed.png").stat().st_size > 1000
