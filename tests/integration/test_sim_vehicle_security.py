"""MAVLink 2 signing on `deckland sim-vehicle --signing-key K --require-signing`.

Unsigned commands, commands signed with another key and a replayed signed packet are dropped
(no ACK, mode unchanged) and counted; commands signed with the key are obeyed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytest.importorskip("pymavlink", reason="needs the mavlink extra (pip install deckland[mavlink])")

from _sim_vehicle_procs import Client, connect, free_port, sim_vehicle

PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
PX4_POSCTL = 3 << 16


def test_require_signing_drops_unsigned_wrong_and_replayed(tmp_path: Path) -> None:
    key = os.urandom(32)
    key_file = tmp_path / "key.hex"
    key_file.write_text(key.hex())
    port = free_port()
    with sim_vehicle("--dialect", "px4", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--start", "hovering", "--signing-key",
                     str(key_file), "--require-signing", "--duration-s", "60",
                     "--out", str(tmp_path / "out")) as proc:
        c = Client(connect(port))
        hb = c.wait_for("HEARTBEAT", lambda m: True, 20.0)
        assert hb is not None and hb.custom_mode == PX4_LOITER
        # telemetry is signed
        assert c.conn.mav.signing.sig_count > 0
        # unsigned: ignored
        assert c.command(176, 1, 4, 6, timeout_s=1.5) is None
        # signed with another key: ignored
        c.conn.setup_signing(os.urandom(32), sign_outgoing=True, link_id=0)
        assert c.command(176, 1, 4, 6, timeout_s=1.5) is None
        c.pump(0.5)
        assert c.latest["HEARTBEAT"].custom_mode == PX4_LOITER
        # signed with the key: obeyed; keep the packed bytes of one to replay later
        c.conn.setup_signing(key, sign_outgoing=True, link_id=0)
        msg = c.mav.command_long_encode(1, 1, 176, 0, 1, 3, 0, 0, 0, 0, 0)  # POSCTL
        c.mav.send(msg)
        replay = bytes(msg.get_msgbuf())
        assert c.wait_for("COMMAND_ACK", lambda m: m.command == 176, 3.0).result == 0
        assert c.command(176, 1, 4, 6) == 0  # LAND
        c.pump(0.6)
        assert c.latest["HEARTBEAT"].custom_mode == PX4_LAND
        c.conn.write(replay)  # replayed POSCTL: its timestamp is stale
        c.pump(1.2)
        assert c.latest["HEARTBEAT"].custom_mode == PX4_LAND
        proc.terminate()
        proc.wait(timeout=15)
    counters = json.loads((tmp_path / "out" / "summary.json").read_text())["report"]["counters"]
    assert counters["signing_reject"] >= 1  # the unsigned command
    assert counters["signing_bad"] >= 2  # wrong key, replay
