"""pymavlink against `deckland sim-vehicle --dialect px4` over a UDP pair (udpout -> udpin).

Asserts PX4's behaviour as issue 9 measured it: default streams without asking, ODOMETRY
available, COM_OF_LOSS_T = 1 s readable, OFFBOARD refused before ~1 s of set-points and accepted
after, and the failsafe out of OFFBOARD to AUTO LOITER when set-points stop for COM_OF_LOSS_T.
"""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink", reason="needs the mavlink extra (pip install deckland[mavlink])")

from _sim_vehicle_procs import Client, free_port, mavutil, sim_vehicle

OFFBOARD = 6 << 16
AUTO_LOITER = (4 << 16) | (3 << 24)


def test_px4_over_udp_streams_offboard_and_failsafe(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    conn = mavutil().mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                        source_component=191, dialect="ardupilotmega")
    with sim_vehicle("--dialect", "px4", "--mavlink", f"udpout:127.0.0.1:{port}",
                     "--camera-url", "none", "--start", "hovering", "--duration-s", "40",
                     log_path=tmp_path / "vehicle.log"):
        c = Client(conn)
        hb = c.wait_for("HEARTBEAT", lambda m: True, 20.0)
        assert hb is not None and hb.autopilot == 12 and hb.custom_mode == AUTO_LOITER
        assert hb.base_mode & 128  # hovering: armed
        c.heartbeat()
        c.pump(1.5)  # PX4 streams its defaults unasked
        kinds = {m.get_type() for m in c.seen}
        assert {"LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE"} <= kinds
        assert c.command(511, 331, 20000) == 0  # ODOMETRY available on PX4
        c.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        pv = c.wait_for("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T", 3.0)
        assert pv is not None and pv.param_value == pytest.approx(1.0)
        # OFFBOARD needs set-points streamed first
        assert c.command(176, 1, 6) == 2
        c.stream_velocity(0.0, 0.0, 0.0, 0.4)
        assert c.command(176, 1, 6) == 2
        c.stream_velocity(0.0, 0.0, 0.0, 0.9)
        assert c.command(176, 1, 6) == 0
        c.stream_velocity(1.0, 0.0, 0.0, 2.0)
        assert c.latest["HEARTBEAT"].custom_mode == OFFBOARD
        # after 2 s PX4 SIH reaches 1.53 / 2 of a step: 0.77 m/s of the 1 m/s commanded
        lp, od = c.latest["LOCAL_POSITION_NED"], c.latest["ODOMETRY"]
        assert lp.vx == pytest.approx(0.77, abs=0.15) and abs(lp.vy) < 0.15
        # ODOMETRY's velocity is in the body frame: same speed, rotated by the heading
        assert math.hypot(od.vx, od.vy) == pytest.approx(math.hypot(lp.vx, lp.vy), abs=0.1)
        # set-points stop: still OFFBOARD before COM_OF_LOSS_T, position hold after
        t_stop = time.monotonic()
        hb = c.wait_for("HEARTBEAT", lambda m: m.custom_mode != OFFBOARD, 3.0)
        assert hb is not None and hb.custom_mode == AUTO_LOITER
        assert time.monotonic() - t_stop > 0.7
