"""pymavlink's mavutil flies `deckland sim-vehicle --dialect ardupilot` in GUIDED (two processes).

Asserts what issue 9 measured on ArduPilot copter SITL: only HEARTBEAT until asked, ODOMETRY
refused, SET_MESSAGE_INTERVAL honoured, GUID_TIMEOUT = 3 s readable, take-off in GUIDED to
param7 metres, a 2 m/s GUIDED velocity followed, the last velocity kept for GUID_TIMEOUT after
set-points stop and then a hover still in GUIDED, DISTANCE_SENSOR in cm with orientation 25 for
down, DO_MOUNT_CONTROL reported by MOUNT_STATUS, LAND then disarmed on the ground; malformed
bytes are ignored and counted.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink", reason="needs the mavlink extra (pip install deckland[mavlink])")

from _sim_vehicle_procs import Client, connect, free_port, sim_vehicle

GUIDED, LAND = 4, 9


def test_pymavlink_flies_ardupilot_guided(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "truth"
    with sim_vehicle("--dialect", "ardupilot", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--duration-s", "80", "--json", "--out", str(out),
                     log_path=tmp_path / "vehicle.log") as proc:
        c = Client(connect(port))
        hb = c.wait_for("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 20.0)
        assert hb is not None and hb.autopilot == 3 and hb.type == 2
        assert hb.get_srcSystem() == 1
        c.heartbeat()
        # ArduPilot streams nothing but HEARTBEAT until asked
        c.pump(1.5)
        assert {m.get_type() for m in c.seen} == {"HEARTBEAT"}
        # ODOMETRY refused; the others accepted
        assert c.command(511, 331, 20000) == 2  # MAV_RESULT_DENIED
        assert c.command(511, 30, 100000) == 0  # ATTITUDE at 10 Hz
        for msg_id, us in ((32, 20000), (245, 250000), (132, 33333), (158, 33333)):
            assert c.command(511, msg_id, us) == 0
        c.seen.clear()
        c.pump(2.0)
        att = [m for m in c.seen if m.get_type() == "ATTITUDE"]
        span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        assert (len(att) - 1) / span_s == pytest.approx(10.0, abs=1.0)
        # GUID_TIMEOUT readable
        c.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
        pv = c.wait_for("PARAM_VALUE", lambda m: m.param_id == "GUID_TIMEOUT", 3.0)
        assert pv is not None and pv.param_value == pytest.approx(3.0)
        # malformed bytes and an unknown message id are ignored (and counted)
        c.conn.write(b"\xfd\x09\x00\x00\x00\x01\x01\xff\xff\xff" + b"\x00" * 20)
        # take-off is refused outside GUIDED, accepted in GUIDED and armed
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 5.0) == 2
        assert c.command(176, 1, GUIDED) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 5.0) == 0
        c.pump(6.0)
        lp = c.latest["LOCAL_POSITION_NED"]
        assert -lp.z == pytest.approx(5.0, abs=0.4)
        ds = [m for m in c.seen[-200:] if m.get_type() == "DISTANCE_SENSOR"]
        down = [m for m in ds if m.id == 0][-1]
        assert down.orientation == 25 and down.max_distance == 5000
        # down laser 10 cm below the body origin, GPS-drifting estimate: within 0.8 m
        assert down.current_distance / 100.0 == pytest.approx(-lp.z, abs=0.8)
        assert {m.id for m in ds} == {0, 1, 2}
        # a 2 m/s northward GUIDED velocity (mask 1479, LOCAL_NED) is followed
        north0 = lp.x
        c.stream_velocity(2.0, 0.0, 0.0, 5.0)
        lp = c.latest["LOCAL_POSITION_NED"]
        assert lp.vx == pytest.approx(2.0, abs=0.2) and abs(lp.vy) < 0.3
        assert lp.x - north0 > 6.0
        # set-points stop: the last velocity is kept for GUID_TIMEOUT (3 s), then it hovers
        c.pump(2.3)
        assert c.latest["LOCAL_POSITION_NED"].vx > 1.6
        c.pump(4.2)
        assert abs(c.latest["LOCAL_POSITION_NED"].vx) < 0.3
        assert c.latest["HEARTBEAT"].custom_mode == GUIDED
        # the mount follows DO_MOUNT_CONTROL (pitch -45 deg, positive up)
        assert c.command(205, -45.0, 0, 0, 0, 0, 0, 2) == 0
        c.pump(1.0)
        assert c.latest["MOUNT_STATUS"].pointing_a == pytest.approx(-4500, abs=100)
        # LAND, then disarmed on the ground
        assert c.command(176, 1, LAND) == 0
        hb = c.wait_for("HEARTBEAT", lambda m: not m.base_mode & 128, 25.0)
        assert hb is not None and hb.custom_mode == LAND
        c.pump(0.6)
        assert c.latest["EXTENDED_SYS_STATE"].landed_state == 1  # ON_GROUND
        stdout, _ = proc.communicate(timeout=20)
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "crashed"  # landed on the ground, not on the deck
    assert math.isfinite(summary["sim_time_s"]) and summary["seed"] == 0
    report = json.loads((out / "summary.json").read_text())["report"]
    assert report["counters"]["malformed_or_unknown"] >= 1
    assert (out / "log.parquet").is_file()


def test_unsupported_setpoint_masks_are_ignored(tmp_path: Path) -> None:
    port = free_port()
    with sim_vehicle("--dialect", "ardupilot", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--start", "hovering", "--duration-s", "30",
                     "--out", str(tmp_path)) as proc:
        c = Client(connect(port))
        assert c.wait_for("HEARTBEAT", lambda m: True, 20.0) is not None
        assert c.command(511, 32, 20000) == 0
        assert c.command(176, 1, GUIDED) == 0
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:  # position set-points (mask 0b110111111000)
            c.velocity(3.0, 0.0, 0.0, mask=3576)
            c.pump(0.05)
        assert abs(c.latest["LOCAL_POSITION_NED"].vx) < 0.3
        proc.terminate()
        proc.wait(timeout=15)
    report = json.loads((tmp_path / "summary.json").read_text())["report"]
    assert report["counters"]["setpoints_ignored"] >= 20


def test_companion_can_reconnect_after_hanging_up(tmp_path: Path) -> None:
    port = free_port()
    with sim_vehicle("--dialect", "ardupilot", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--duration-s", "30"):
        first = Client(connect(port))
        assert first.wait_for("HEARTBEAT", lambda m: True, 20.0) is not None
        first.conn.close()
        time.sleep(0.5)
        second = Client(connect(port))
        assert second.wait_for("HEARTBEAT", lambda m: True, 5.0) is not None
        assert second.command(511, 30, 100000) == 0


def test_speedup_runs_the_world_faster_than_the_wall_clock(tmp_path: Path) -> None:
    port = free_port()
    with sim_vehicle("--dialect", "ardupilot", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--speedup", "3", "--duration-s", "60"):
        c = Client(connect(port))
        assert c.wait_for("HEARTBEAT", lambda m: True, 20.0) is not None
        assert c.command(511, 2, 200000) == 0  # SYSTEM_TIME at 5 Hz (world time)
        first = c.wait_for("SYSTEM_TIME", lambda m: True, 3.0)
        t0 = time.monotonic()
        c.pump(3.0)
        last = c.latest["SYSTEM_TIME"]
        wall = time.monotonic() - t0
        world = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        assert world / wall == pytest.approx(3.0, rel=0.12)
