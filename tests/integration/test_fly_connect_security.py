"""Security and bad input: forged, unsigned, replayed, unknown, malformed, out-of-order messages.

A second process on the link (another system id, unsigned under signing, replayed signed
packets, forged ACKs and mode changes) must change nothing the adapter does: the observations
equal what the genuine autopilot sent, no forged mode change releases the vehicle, no forged ACK
aborts the mission, and the drops are counted.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pymavlink")

from test_fly_connect_link import Flight, flights, start_flight  # noqa: F401

from deckland.adapters.mavlink.safety import ReleaseReason
from deckland.adapters.mavlink.session import SessionResult

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))

ATTACKER = textwrap.dedent(
    """
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    port, key_hex, wrong_hex, replay_file, duration = sys.argv[1:6]
    url = f"udpout:127.0.0.1:{port}"

    def conn(system, component, key=None, ts=None):
        c = mavutil.mavlink_connection(url, source_system=system, source_component=component,
                                       dialect="ardupilotmega")
        if key is not None:
            c.setup_signing(bytes.fromhex(key), sign_outgoing=True, link_id=0,
                            initial_timestamp=ts)
        return c

    other = conn(2, 1, wrong_hex)              # another system, signed with a wrong key
    unsigned = conn(1, 1)                      # the autopilot's ids, unsigned
    forged = conn(1, 1, wrong_hex)             # the autopilot's ids, wrong key
    old = conn(1, 1, key_hex, ts=1000)         # the right key, a time stamp long past
    replay = [bytes.fromhex(h) for h in json.load(open(replay_file))]
    POSCTL = 3 << 16
    t_end = time.monotonic() + float(duration)
    i = 0
    while time.monotonic() < t_end:
        for c in (other, unsigned, forged, old):
            m = c.mav
            m.heartbeat_send(2, 12, 129, POSCTL, 4)
            m.local_position_ned_send(10**6 + i, 100.0, 100.0, -50.0, 9.0, 9.0, 0.0)
            m.attitude_send(10**6 + i, 0.5, 0.5, 2.0, 0.0, 0.0, 0.0)
            m.distance_sensor_send(10**6 + i, 20, 5000, 60, 0, 0, 25, 0)
            for cmd in (1000, 205, 511, 400):
                m.command_ack_send(cmd, 2)
            m.command_long_send(1, 191, 176, 0, 1, 3, 0, 0, 0, 0, 0)
        if replay:
            unsigned.write(replay[i % len(replay)])
        i += 1
        time.sleep(0.02)
    """
)


def _odometry_matches_genuine(f: Flight, res: SessionResult) -> int:
    """Every logged odometry equals a position the genuine autopilot sent (NED -> ENU)."""
    df = pd.DataFrame(res.records)
    sent = np.array(f.peer.sent_positions)  # (t, n, e, d)
    t0 = f.session._t_start
    checked = 0
    for _, row in df[df["odom_valid"]].iterrows():
        t = row["t_s"] + t0
        window = sent[(sent[:, 0] <= t + 0.05) & (sent[:, 0] >= t - 0.3)]
        assert len(window), "no genuine position before this tick"
        # ENU x = east, y = north, z = -down
        d = np.hypot(window[:, 2] - row["odom_x_m"], window[:, 1] - row["odom_y_m"])
        assert d.min() < 1e-3, f"odometry ({row['odom_x_m']}, {row['odom_y_m']}) never sent"
        assert abs(row["odom_z_m"] + window[np.argmin(d), 3]) < 1e-3
        checked += 1
    return checked


def test_forged_unsigned_and_replayed_messages_change_nothing(
    flights: list[Flight], tmp_path: Path  # noqa: F811
) -> None:
    f = start_flight(px4=True, duration_s=4.5, key=KEY, record_raw=True)
    flights.append(f)
    f.wait_engaged()
    time.sleep(0.5)
    replay = [b.hex() for name, b in f.peer.raw_sent[:200]
              if name in ("LOCAL_POSITION_NED", "HEARTBEAT", "COMMAND_ACK")]
    assert replay
    rf = tmp_path / "replay.json"
    rf.write_text(json.dumps(replay))
    port = f.peer.url.rsplit(":", 1)[1]
    proc = subprocess.Popen(
        [sys.executable, "-c", ATTACKER, port, KEY.hex(), WRONG_KEY.hex(), str(rf), "3.0"]
    )
    try:
        res = f.result(15.0)
    finally:
        proc.wait(10)
    assert proc.returncode == 0
    c = res.link_counters
    assert c["link_unsigned"] > 50
    assert c["link_bad_signature"] > 50
    assert c["link_replayed"] > 50
    # nothing forged got through: no forged mode change, no forged ACK, no forged position
    assert res.reason is ReleaseReason.STOPPED, res.detail
    assert res.rejected_commands == []
    assert _odometry_matches_genuine(f, res) > 100
    df = pd.DataFrame(res.records)
    lasers = df["laser_down_m"].dropna()
    assert (lasers == 5.0).all()  # the genuine 500 cm, never the forged 60 cm
    sps = f.peer.setpoints
    gaps = np.diff([s.t_s for s in sps])
    assert gaps.max() < 0.1  # commanding never paused


def test_other_system_without_signing_is_ignored(flights: list[Flight], tmp_path: Path  # noqa: F811
                                                 ) -> None:
    f = start_flight(px4=True, duration_s=3.5)
    flights.append(f)
    f.wait_engaged()
    rf = tmp_path / "replay.json"
    rf.write_text("[]")
    port = f.peer.url.rsplit(":", 1)[1]
    # without signing only the other system's traffic can be told apart: run just that part
    script = ATTACKER.replace("for c in (other, unsigned, forged, old):", "for c in (other,):")
    proc = subprocess.Popen(
        [sys.executable, "-c", script, port, KEY.hex(), WRONG_KEY.hex(), str(rf), "2.0"]
    )
    try:
        res = f.result(15.0)
    finally:
        proc.wait(10)
    assert res.link_counters["link_foreign"] > 100
    assert res.reason is ReleaseReason.STOPPED and res.rejected_commands == []
    assert _odometry_matches_genuine(f, res) > 50


def test_unknown_malformed_and_out_of_order_are_dropped_and_counted(
    flights: list[Flight]  # noqa: F811
) -> None:
    f = start_flight(px4=True, duration_s=3.0)
    flights.append(f)
    f.wait_engaged()
    mav = f.peer.conn.mav
    with f.peer._lock:
        # unknown message id: a heartbeat frame re-labelled as id 0xABCDE
        hb = bytearray(mav.heartbeat_encode(2, 12, 129, 3 << 16, 4).pack(mav))
        hb[7:10] = (0xABCDE).to_bytes(3, "little")
        # malformed: a position with a broken CRC, and plain garbage
        bad = bytearray(mav.local_position_ned_encode(1, 100.0, 100.0, -9.0, 0, 0, 0).pack(mav))
        bad[-1] ^= 0xFF
        # out of order: a position with an old sequence number (and an old boot time)
        mav.seq = (mav.seq - 10) % 256
        old = mav.local_position_ned_encode(1, 100.0, 100.0, -9.0, 0, 0, 0).pack(mav)
        mav.seq = (mav.seq + 10) % 256
        for buf in (bytes(hb), bytes(bad), b"\x00garbage\x01\x02" * 4, bytes(old)):
            f.peer.conn.write(buf)
    res = f.result()
    c = res.link_counters
    assert c["link_unknown"] >= 1
    assert c["link_malformed"] >= 2
    assert c["link_out_of_order"] >= 1
    assert res.reason is ReleaseReason.STOPPED
    assert _odometry_matches_genuine(f, res) > 30
