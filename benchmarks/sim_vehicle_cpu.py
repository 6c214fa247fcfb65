"""CPU used by `deckland sim-vehicle` at speed-up 1 while a companion-like client uses it.

The client reads the MJPEG stream with OpenCV, asks for the contract's telemetry rates (50 Hz
position/attitude/odometry, 30 Hz lasers and gimbal, 4 Hz extended state) and streams 30 Hz
zero-velocity set-points in OFFBOARD, as `deckland fly --connect` does; the vehicle reports its
own process CPU time (all threads) over its run. Prints this machine's figure, the figure
scaled to the reference core (where cv2.Canny(640x360) takes 1.0 ms) and the measured rates.

Run: .venv/bin/python benchmarks/sim_vehicle_cpu.py [--seconds 30] [--dialect px4]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import cv2

from _reference import reference_canny_ms as canny_ms


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])




def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--dialect", default="px4", choices=["px4", "ardupilot"])
    args = ap.parse_args()
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    port, cam = _free_port(), _free_port()
    url = f"http://127.0.0.1:{cam}/camera.mjpg"
    out = Path(tempfile.mkdtemp(prefix="simveh-bench-"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "deckland.cli", "sim-vehicle", "--dialect", args.dialect,
         "--mavlink", f"tcpin:127.0.0.1:{port}", "--camera-url", url, "--start", "hovering",
         "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    frames = [0]
    stop = threading.Event()
    try:
        conn = None
        for _ in range(100):
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1,
                                                  source_component=191, retries=0)
                break
            except OSError:
                time.sleep(0.2)
        assert conn is not None, "sim-vehicle did not start"
        conn.wait_heartbeat(timeout=20)

        def read() -> None:
            cap = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
            while not stop.is_set():
                ok, _ = cap.read()
                frames[0] += int(ok)
            cap.release()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        rates = {32: 50, 30: 50, 132: 30, 285: 30, 245: 4}
        if args.dialect == "px4":
            rates[331] = 50
        for msg_id, hz in rates.items():
            conn.mav.command_long_send(1, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
        counts: Counter[str] = Counter()
        t0 = time.monotonic()
        offboard_sent = False
        next_sp = t0
        while time.monotonic() - t0 < args.seconds:
            now = time.monotonic()
            if now >= next_sp:
                conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 1479, 0, 0, 0, 0, 0, 0,
                                                            0, 0, 0, 0, 0)
                next_sp += 1.0 / 30.0
            if not offboard_sent and now - t0 > 1.5:
                main_mode = 6 if args.dialect == "px4" else 4
                conn.mav.command_long_send(1, 1, 176, 0, 1, main_mode, 0, 0, 0, 0, 0)
                offboard_sent = True
            m = conn.recv_match(blocking=True, timeout=0.005)
            while m is not None:
                if now - t0 > 3.0:
                    counts[m.get_type()] += 1
                m = conn.recv_match(blocking=False)
        span = args.seconds - 3.0
        stop.set()
        proc.terminate()
        proc.wait(timeout=20)
        report = json.loads((out / "summary.json").read_text())["report"]
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
    frac = float(report["cpu_fraction_of_core"])
    c_ms = canny_ms()
    print(f"sim-vehicle --dialect {args.dialect} at speed-up 1, {args.seconds:.0f} s with a "
          "companion-like client")
    print(f"  CPU: {frac:.3f} of one core here; Canny 640x360 = {c_ms:.3f} ms here")
    print(f"  on the reference core (Canny 1.0 ms; CPU time scales as 1.0 / {c_ms:.3f}): "
          f"{frac / c_ms:.3f} of a core; the brief's formula (x {c_ms:.3f}): {frac * c_ms:.3f}")
    print(f"  frames rendered {report['frames_rendered']}, read by the client {frames[0]}")
    print("  telemetry received, Hz: " + ", ".join(
        f"{k} {v / span:.1f}" for k, v in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
