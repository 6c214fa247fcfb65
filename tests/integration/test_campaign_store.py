"""The campaign machinery on a toy trial: seeds, streaming parts, resume after a kill."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from deckland.eval.campaign import (
    InlineExecutor,
    LocalExecutor,
    ResultStore,
    run_campaign,
    trial_seed,
)


def toy_trial(trial: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    if trial == 3:
        raise RuntimeError("boom")
    return {"outcome": "landed" if rng.random() < 0.8 else "crashed", "x": float(rng.normal())}


def test_trial_seeds_are_stable_and_distinct() -> None:
    seeds = [trial_seed(7, i) for i in range(1000)]
    assert len(set(seeds)) == 1000
    assert seeds == [trial_seed(7, i) for i in range(1000)]
    assert trial_seed(7, 0) != trial_seed(8, 0)
    with pytest.raises(ValueError, match="seed"):
        trial_seed(-1, 0)


def test_inline_and_process_executors_agree_and_errors_are_rows(tmp_path: Path) -> None:
    a = run_campaign(toy_trial, 12, 5, tmp_path / "a", {"family": "toy"}, InlineExecutor())
    b = run_campaign(toy_trial, 12, 5, tmp_path / "b", {"family": "toy"}, LocalExecutor(2))
    pd.testing.assert_frame_equal(a, b)
    assert list(a["trial"]) == list(range(12))
    assert a.loc[3, "outcome"] == "error" and "boom" in a.loc[3, "error"]
    on_disk = pd.read_parquet(tmp_path / "a" / "results.parquet")
    pd.testing.assert_frame_equal(on_disk, a)


def test_resume_skips_done_trials_and_refuses_another_campaign(tmp_path: Path) -> None:
    calls: list[int] = []

    def counting(trial: int, seed: int) -> dict:
        calls.append(trial)
        return {"outcome": "landed"}

    run_campaign(counting, 5, 1, tmp_path, {"family": "toy"}, InlineExecutor())
    df = run_campaign(counting, 8, 1, tmp_path, {"family": "toy"}, InlineExecutor())
    assert calls == [0, 1, 2, 3, 4, 5, 6, 7]
    assert len(df) == 8
    with pytest.raises(ValueError, match="another campaign"):
        run_campaign(counting, 8, 2, tmp_path, {"family": "toy"}, InlineExecutor())
    with pytest.raises(ValueError, match="trials"):
        run_campaign(counting, 0, 1, tmp_path / "z", {"family": "toy"}, InlineExecutor())


def test_corrupt_part_is_redone(tmp_path: Path) -> None:
    run_campaign(toy_trial, 4, 1, tmp_path, {"family": "toy"}, InlineExecutor())
    (tmp_path / "parts" / "trial_000002.parquet").write_bytes(b"not parquet")
    store = ResultStore(tmp_path, {"family": "toy", "seed": 1})
    assert store.done() == {0, 1, 3}


SCRIPT = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from deckland.eval.campaign import LocalExecutor, run_campaign

    def slow(trial, seed):
        time.sleep(0.05)
        return {"outcome": "landed", "x": float(np.random.default_rng(seed).normal())}

    if __name__ == "__main__":
        run_campaign(slow, int(sys.argv[2]), 11, sys.argv[1], {"family": "slow"}, LocalExecutor(2))
    """
)


def test_kill_mid_campaign_then_resume_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    script = tmp_path / "camp.py"
    script.write_text(SCRIPT)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, str(script), str(out), "60"], start_new_session=True
    )
    parts = out / "parts"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if parts.is_dir() and len(list(parts.glob("*.parquet"))) >= 8:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(list(parts.glob("*.parquet")))
    assert 8 <= n_before < 60, "the kill must land mid-campaign"
    subprocess.run([sys.executable, str(script), str(out), "60"], check=True)
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df["trial"]) == list(range(60))
    # Same rows as an uninterrupted run.
    fresh = tmp_path / "fresh"
    subprocess.run([sys.executable, str(script), str(fresh), "60"], check=True)
    pd.testing.assert_frame_equal(df, pd.read_parquet(fresh / "results.parquet"))
    assert not list(parts.glob("*.tmp*")), "a killed writer's temporary file was left behind"


def _campaign_cli(out: Path, trials: int) -> list[str]:
    return [sys.executable, "-m", "deckland.cli", "campaign", "--family", "faults", "--trials",
            str(trials), "--workers", "1", "--duration-s", "2", "--out", str(out), "--json"]


def test_killed_faults_campaign_resumes_without_losing_or_rerunning_a_trial(
        tmp_path: Path) -> None:
    n = 6
    out = tmp_path / "faults"
    proc = subprocess.Popen(_campaign_cli(out, n), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parts = out / "parts"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if parts.is_dir() and len(list(parts.glob("*.parquet"))) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts.glob("*.parquet")}
    assert 2 <= len(before) < n, "the kill must land mid-campaign"
    subprocess.run(_campaign_cli(out, n), check=True, capture_output=True)
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts.glob("*.parquet")}
    assert {k: after[k] for k in before} == before, "a finished trial was run again"
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df["trial"]) == list(range(n))
    assert list(df["fault_name"]) == ["camera_freeze", "black_frames", "overexposed_frames",
                                      "frame_drop_burst", "frame_time_jitter", "laser_stuck"]
    fresh = tmp_path / "fresh"
    subprocess.run(_campaign_cli(fresh, n), check=True, capture_output=True)
    other = pd.read_parquet(fresh / "results.parquet")
    pd.testing.assert_frame_equal(df.drop(columns="wall_time_s"),
                                  other.drop(columns="wall_time_s"))
    assert "## Per fault" in (out / "report.md").read_text()
