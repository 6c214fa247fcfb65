"""End to end over MAVLink: ``deckland sim-vehicle`` and ``deckland fly --connect`` in two
processes over loopback, both dialects, the default 15 km/h scenario, seeds 0-4.

Issue 9's CI target: landed (the simulated vehicle's truth) in >= 4 of 5 seeds per dialect,
median time to land <= 6.0 s (the companion's ``--json``: from the mission's first detection
to the touchdown it commanded, as ``deckland fly`` measures it), no crash. Each flight is real
time (about 25 s); flights run two at a time when the machine has 4 or more cores.
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pymavlink")

SEEDS = (0, 1, 2, 3, 4)
FLIGHT_S = 45.0


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _last_json(text: str) -> dict[str, Any]:
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return dict(json.loads(line))
    raise AssertionError(f"no JSON line in output:\n{text[-2000:]}")


def fly_pair(dialect: str, seed: int, out: Path) -> dict[str, Any]:
    """One flight: the simulated vehicle and the companion, each in its own process."""
    mav_port, cam_port = _free_tcp_port(), _free_tcp_port()
    cam = f"http://127.0.0.1:{cam_port}/camera.mjpg"
    exe = [sys.executable, "-m", "deckland.cli"]
    vehicle = subprocess.Popen(
        [*exe, "sim-vehicle", "--dialect", dialect, "--mavlink", f"tcpin:127.0.0.1:{mav_port}",
         "--camera-url", cam, "--seed", str(seed), "--duration-s", str(FLIGHT_S + 15.0),
         "--json", "--out", str(out / "vehicle")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        time.sleep(2.0)  # the vehicle's servers come up
        companion = subprocess.run(
            [*exe, "fly", "--connect", f"tcp:127.0.0.1:{mav_port}", "--camera", cam,
             "--arm-and-takeoff", "--duration-s", str(FLIGHT_S), "--json",
             "--out", str(out / "companion")],
            capture_output=True, text=True, timeout=FLIGHT_S + 60.0,
        )
        assert companion.returncode == 0, companion.stderr[-3000:]
        v_out, v_err = vehicle.communicate(timeout=30.0)
    finally:
        if vehicle.poll() is None:
            vehicle.terminate()
            try:
                vehicle.wait(10.0)
            except subprocess.TimeoutExpired:
                vehicle.kill()
    assert vehicle.returncode == 0, v_err[-3000:]
    return {"seed": seed, "dialect": dialect, "vehicle": _last_json(v_out),
            "companion": _last_json(companion.stdout),
            "log": out / "companion" / "log.parquet"}


@pytest.mark.parametrize("dialect", ["px4", "ardupilot"])
def test_sim_vehicle_and_companion_land(dialect: str, tmp_path: Path) -> None:
    workers = 2 if (os.cpu_count() or 1) >= 4 else 1
    with ThreadPoolExecutor(workers) as pool:
        runs = list(pool.map(lambda s: fly_pair(dialect, s, tmp_path / f"seed{s}"), SEEDS))
    for r in runs:
        assert r["log"].is_file()
        assert (r["log"].parent / "report.png").is_file()
    outcomes = [r["vehicle"]["outcome"] for r in runs]
    ttl = [r["companion"]["time_to_land_s"] for r in runs
           if r["vehicle"]["outcome"] == "landed" and r["companion"]["time_to_land_s"] is not None]
    table = [(r["seed"], r["vehicle"]["outcome"], r["companion"]["outcome"],
              r["companion"]["release_reason"], r["companion"]["mission_state"],
              r["companion"]["time_to_land_s"], r["vehicle"]["time_to_land_s"]) for r in runs]
    print(f"{dialect}: (seed, vehicle outcome, companion outcome, release reason, mission "
          "state, companion ttl, truth ttl)", table)
    assert "crashed" not in outcomes, table
    assert outcomes.count("landed") >= 4, table
    # the companion agrees with the vehicle's truth about every landing it reports
    for r in runs:
        if r["companion"]["outcome"] == "landed":
            assert r["vehicle"]["outcome"] == "landed", table
    assert statistics.median(ttl) <= 6.0, table
