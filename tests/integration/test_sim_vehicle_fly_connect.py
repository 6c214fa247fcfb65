"""The whole path through `--external-autopilot`: `deckland fly --connect` lands on the world of
`deckland sim-vehicle`, whose vehicle is flown by another process standing in for an external
SITL autopilot.

Over loopback MAVLink (TCP) and the MJPEG camera, on the default 15 km/h scenario: a truck-less
`sim-vehicle --dialect ardupilot` stands in for ArduPilot's SITL (its physics flies the UAV; the
proxy's world has the truck and the deck, placed by the stand-in's SIM_STATE as by a real
SITL's); the proxy's truth says landed on the deck (offset < 0.5 m, relative speed within the
contact limits), and the companion reports landed too (it sees the descent stop on the deck:
the proxy reports the vehicle riding on it, which the truck-less SITL physics cannot). The
direct dialects are flown over five seeds each by `test_e2e_mavlink.py`.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("pymavlink", reason="needs the mavlink extra (pip install deckland[mavlink])")
if importlib.util.find_spec("deckland.adapters.fly_connect") is None:
    pytest.skip("deckland fly --connect (branch companion) is not in this tree yet",
                allow_module_level=True)

from _sim_vehicle_procs import DECKLAND, free_port, sim_vehicle, wait_http


@pytest.mark.parametrize("dialect", ["external-ardupilot"])
def test_fly_connect_lands_on_sim_vehicle(dialect: str, tmp_path: Path) -> None:
    port, cam, ap_port = free_port(), free_port(), free_port()
    cam_url = f"http://127.0.0.1:{cam}/camera.mjpg"
    if dialect.startswith("external-"):
        standin = sim_vehicle("--dialect", dialect.removeprefix("external-"), "--no-truck",
                              "--mavlink", f"tcpin:127.0.0.1:{ap_port}", "--camera-url", "none",
                              "--duration-s", "100", log_path=tmp_path / "standin.log")
        args = ["--external-autopilot", f"tcp:127.0.0.1:{ap_port}"]
    else:
        standin = contextlib.nullcontext()
        args = ["--dialect", dialect]
    with standin, sim_vehicle(*args, "--mavlink", f"tcpin:127.0.0.1:{port}",
                              "--camera-url", cam_url, "--json", "--duration-s", "100", "--out",
                              str(tmp_path / "vehicle"),
                              log_path=tmp_path / "vehicle.log") as vehicle:
        wait_http(cam)
        companion = subprocess.run(
            [*DECKLAND, "fly", "--connect", f"tcp:127.0.0.1:{port}", "--camera", cam_url,
             "--arm-and-takeoff", "--json", "--no-video", "--out", str(tmp_path / "companion"),
             "--heartbeat-timeout-s", "30"],
            capture_output=True, text=True, timeout=110)
        assert companion.returncode == 0, companion.stderr[-2000:]
        out, _ = vehicle.communicate(timeout=30)
    truth = json.loads(out.strip().splitlines()[-1])
    flown = json.loads(companion.stdout.strip().splitlines()[-1])
    assert truth["outcome"] == "landed", truth
    assert truth["touchdown_offset_m"] < 0.5
    assert truth["touchdown_rel_speed_mps"] < 2.5
    assert flown["outcome"] == "landed"
