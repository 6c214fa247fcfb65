"""A real campaign through a real Dask scheduler and worker on 127.0.0.1, against local runs."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from deckland.cli import main
from deckland.eval.campaign import DaskExecutor, InlineExecutor, LocalExecutor, run_campaign
from deckland.eval.report import campaign_summary
from deckland.eval.trial import ScenarioTrial

pytest.importorskip("distributed", reason="the Dask executor test needs the 'dask' extra")

TRIAL = ScenarioTrial("outdoor", "ibvs", duration_s=20.0)
VOLATILE = ["wall_time_s"]



@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    tmp = tmp_path_factory.mktemp("dask")
    sched_file = tmp / "scheduler.json"
    bindir = Path(sys.executable).parent
    common = ["--no-dashboard"]
    sched = subprocess.Popen(
        [str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--scheduler-file", str(sched_file), *common],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sched_file.exists(), "the Dask scheduler did not start"
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [str(bindir / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
             "--host", "127.0.0.1", *common],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        yield address
    finally:
        for proc in (worker, sched):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()


def test_dask_results_equal_local_results(dask_cluster: str, tmp_path: Path) -> None:
    manifest = {"family": "outdoor", "method": "ibvs"}
    remote = run_campaign(TRIAL, 2, 9, tmp_path / "dask", manifest, DaskExecutor(dask_cluster))
    local = run_campaign(TRIAL, 2, 9, tmp_path / "local", manifest, InlineExecutor())
    assert list(remote["trial"]) == [0, 1]
    pd.testing.assert_frame_equal(remote.drop(columns=VOLATILE), local.drop(columns=VOLATILE))
    assert set(remote["outcome"]) <= {"landed", "aborted", "crashed", "timeout"}


def test_campaign_cli_json_and_hand_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "camp"
    argv = ["campaign", "--family", "indoor", "--trials", "3", "--seed", "4", "--workers", "2",
            "--out", str(out), "--duration-s", "25", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 3 and sorted(df["trial"]) == [0, 1, 2]
    assert summary["trials"] == 3
    assert summary["landed"] == int((df["outcome"] == "landed").sum())
    assert summary["by_outcome"] == df["outcome"].value_counts().to_dict()
    assert summary == {k: campaign_summary(df)[k] for k in summary}
    for col in ("seed", "scn_truck_speed_mps", "time_to_land_s", "touchdown_offset_m",
                "touchdown_rel_speed_mps", "tries"):
        assert col in df.columns
    assert (out / "report.md").read_text().startswith("# deckland campaign: indoor")
    for png in ("success_vs_speed.png", "time_to_land.png", "touchdown_scatter.png",
                "outcomes.png"):
        assert (out / png).stat().st_size > 1000
    # Re-running the same command resumes: nothing is redone, the table is unchanged.
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    assert main(argv) == 0
    assert {p.name: p.stat().st_mtime_ns for p in (out / "parts").iterdir()} == mtimes
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), df)
    # Local processes give the same per-trial results as in-process runs.
    again = run_campaign(
        ScenarioTrial("indoor", "ibvs", 25.0), 3, 4, tmp_path / "inline",
        {"family": "indoor", "method": "ibvs", "duration_s": 25.0}, LocalExecutor(1),
    )
    pd.testing.assert_frame_equal(again.drop(columns=VOLATILE), df.drop(columns=VOLATILE))


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--family", "indoor", "--trials", "0"], "--trials"),
        (["--family", "moon", "--trials", "2"], "unknown family 'moon'"),
        (["--family", "indoor", "--trials", "2", "--scheduler", "tcp://127.0.0.1:1"], "scheduler"),
    ],
)
def test_campaign_bad_arguments(
    extra: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["campaign", "--out", str(tmp_path / "x"), "--json", *extra]) == 2
    assert match in capsys.readouterr().err
