"""Helpers of the sim-vehicle integration tests: free ports, processes, pymavlink clients."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

DECKLAND = [sys.executable, "-m", "deckland.cli"]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A loopback port free right now (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def sim_vehicle(*args: str, log_path: Path | None = None) -> Iterator[subprocess.Popen[str]]:
    """Run ``deckland sim-vehicle ARGS`` and always kill it afterwards."""
    err = open(log_path, "w") if log_path is not None else subprocess.DEVNULL
    proc = subprocess.Popen([*DECKLAND, "-v", "sim-vehicle", *args], stdout=subprocess.PIPE,
                            stderr=err, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        if log_path is not None:
            err.close()  # type: ignore[union-attr]


def wait_http(port: int, timeout_s: float = 30.0) -> None:
    """Wait until the vehicle's camera server answers (it starts after the MAVLink server)."""
    import urllib.error
    import urllib.request

    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/probe", timeout=1.0)
            return
        except urllib.error.HTTPError:
            return  # 404: serving
        except OSError:
            time.sleep(0.2)
    raise TimeoutError(f"no camera server on port {port} after {timeout_s} s")


def mavutil() -> Any:
    """pymavlink's mavutil with MAVLink 2."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as mu

    return mu


def connect(port: int, timeout_s: float = 30.0, **kw: Any) -> Any:
    """A pymavlink TCP client of the vehicle, retried until the server listens."""
    mu = mavutil()
    t0 = time.monotonic()
    while True:
        try:
            return mu.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1,
                                         source_component=191, dialect="ardupilotmega",
                                         retries=0, **kw)
        except OSError:
            if time.monotonic() - t0 > timeout_s:
                raise
            time.sleep(0.2)


class Client:
    """A small scripted MAVLink client (the companion's part in these tests)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.mav = conn.mav
        self.latest: dict[str, Any] = {}
        self.seen: list[Any] = []

    def pump(self, seconds: float = 0.0) -> None:
        """Receive everything for ``seconds`` (at least once), keeping the latest per type."""
        t_end = time.monotonic() + seconds
        while True:
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            while m is not None:
                self.latest[m.get_type()] = m
                self.seen.append(m)
                m = self.conn.recv_match(blocking=False)
            if time.monotonic() >= t_end:
                return

    def heartbeat(self) -> None:
        """Send the companion's HEARTBEAT."""
        self.mav.heartbeat_send(18, 8, 0, 0, 0)

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        """COMMAND_LONG to (1, 1); the ACK's result (None if no ACK came)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.command_long_send(1, 1, command, 0, *p)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            self.latest[m.get_type()] = m
            self.seen.append(m)
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                return int(m.result)
        return None

    def velocity(self, vn: float, ve: float, vd: float, yaw_rate: float = 0.0,
                 mask: int = 1479, frame: int = 1) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED velocity set-point."""
        self.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, 0, 0, 0, vn, ve, vd,
                                                    0, 0, 0, 0, yaw_rate)

    def stream_velocity(self, vn: float, ve: float, vd: float, seconds: float) -> None:
        """Stream a velocity at 30 Hz for ``seconds``, receiving meanwhile."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.velocity(vn, ve, vd)
            self.pump(1.0 / 30.0)

    def wait_for(self, kind: str, cond: Any, timeout_s: float) -> Any:
        """The first ``kind`` message satisfying ``cond`` within the timeout (else None)."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.1)
            if m is not None:
                self.latest[kind] = m
                if cond(m):
                    return m
        return None
