"""Latency from the last telemetry message of a tick to the set-point on the wire (issue 9).

A loopback pymavlink peer (a separate process, playing a PX4 autopilot in OFFBOARD) sends one
telemetry burst per control tick (LOCAL_POSITION_NED, ATTITUDE, three DISTANCE_SENSOR, gimbal
status; HEARTBEAT and EXTENDED_SYS_STATE now and then) and time-stamps the receipt of each
SET_POSITION_TARGET_LOCAL_NED. Latency = receipt of the set-point - send of the burst's last
message (both ``time.monotonic()``, one clock for both processes). The companion runs the real
session and mission; no camera, so detection is excluded (the target's condition).

Target: p99 <= 5 ms. Also prints the session's own figure (last message read -> set-point
sent) and the CPU time of the mission + encoding per tick, with the Canny reference scaling.

Usage: ``.venv/bin/python benchmarks/mavlink_latency.py [--seconds 20]``
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np

from _reference import reference_canny_ms as canny_ms

PEER = textwrap.dedent(
    """
    import json, math, os, select, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    port, seconds, rate = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                   source_component=1, dialect="ardupilotmega")
    m = c.mav
    OFFB = 6 << 16
    t0 = time.monotonic()
    bursts, recvs = [], []
    n = e = 0.0
    k = 0
    next_t = time.monotonic()
    while time.monotonic() - t0 < seconds:
        now = time.monotonic()
        if now >= next_t:
            tb = int((now - t0) * 1000)
            if k % 10 == 0:
                m.heartbeat_send(2, 12, 129, OFFB, 4)
                m.extended_sys_state_send(0, 2)
            for sid, o in ((0, 25), (1, 100), (2, 100)):
                m.distance_sensor_send(tb, 20, 5000, 500, 0, sid, o, 0)
            q = (math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0)
            m.gimbal_device_attitude_status_send(0, 0, tb, 32, q, math.nan, math.nan,
                                                 math.nan, 0)
            m.attitude_send(tb, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
            m.local_position_ned_send(tb, n, e, -5.0, 0.0, 0.0, 0.0)
            bursts.append(time.monotonic())  # the burst's last message has left
            k += 1
            next_t += 1.0 / rate
        timeout = max(0.0, next_t - time.monotonic())
        select.select([c.fd], [], [], timeout)
        while True:
            msg = c.recv_msg()
            if msg is None:
                break
            t = msg.get_type()
            if t == "SET_POSITION_TARGET_LOCAL_NED":
                recvs.append(time.monotonic())
            elif t == "COMMAND_LONG":
                m.command_ack_send(msg.command, 0)
            elif t == "PARAM_REQUEST_READ":
                m.param_value_send(msg.param_id.encode(), 1.0, 9, 1, 0)
    print(json.dumps({"bursts": bursts, "recvs": recvs}))
    """
)




def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    from deckland.adapters.fly_connect import build_mission
    from deckland.adapters.mavlink.link import MavlinkLink
    from deckland.adapters.mavlink.session import FlightSession, SessionConfig
    from deckland.adapters.site import SiteConfig

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    peer = subprocess.Popen([sys.executable, "-c", PEER, str(port), str(args.seconds + 3), "30"],
                            stdout=subprocess.PIPE, text=True)
    lock, initial = link.wait_for_autopilot(5.0)
    site = SiteConfig()
    pilot, _ = build_mission(site.mission_config(), site)
    session = FlightSession(link, lock, pilot, config=SessionConfig(duration_s=args.seconds),
                            initial=initial)
    cpu: list[float] = []
    tick = session.tick

    def timed_tick() -> bool:
        t = time.thread_time()
        ok = tick()
        cpu.append(time.thread_time() - t)
        return ok

    session.tick = timed_tick  # type: ignore[method-assign]
    res = session.run()
    link.close()
    out, _ = peer.communicate(timeout=30)
    data = json.loads(out.strip().splitlines()[-1])
    bursts = np.array(data["bursts"])
    recvs = np.array(data["recvs"])
    lat = []
    for r in recvs:
        i = int(np.searchsorted(bursts, r)) - 1
        if i >= 0:
            lat.append((r - bursts[i]) * 1000.0)
    lat_a = np.array(lat[30:])  # after the first second (engagement)
    engaged = [row for row in res.records if row["supervisor_state"] == "engaged"]
    own = np.array([row["latency_ms"] for row in engaged if np.isfinite(row["latency_ms"])])
    cpu_ms = np.array(cpu) * 1000.0
    ref = canny_ms()
    print(f"Canny 640x360 median here: {ref:.3f} ms (reference core: 1.0 ms)")
    print(f"set-points received: {len(recvs)}, bursts: {len(bursts)}, engaged ticks: "
          f"{len(engaged)}")
    for name, a in (("peer-measured telemetry->set-point (wall)", lat_a),
                    ("session last-read->sent (wall)", own), ("tick CPU (thread_time)", cpu_ms)):
        p50, p99, mx = np.percentile(a, 50), np.percentile(a, 99), a.max()
        print(f"{name}: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {mx:.3f} ms  | scaled to the "
              f"reference core: p50 {p50 / ref:.3f}, p99 {p99 / ref:.3f}, max {mx / ref:.3f} ms")
    p99 = float(np.percentile(lat_a, 99))
    print(f"target p99 <= 5 ms: {'met' if p99 <= 5.0 else 'NOT met'} ({p99:.2f} ms here)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
