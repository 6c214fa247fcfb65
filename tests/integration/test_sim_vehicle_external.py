"""`deckland sim-vehicle --external-autopilot`: the world around another process's vehicle.

A second `deckland sim-vehicle --dialect ardupilot` process stands in for ArduPilot's SITL. A
scripted pymavlink client (the companion's part) flies it through the proxy: take-off and a
GUIDED velocity are forwarded to the autopilot; the proxy's DISTANCE_SENSOR (ray-cast in the
proxy's world from the pose the autopilot reports) answers under the autopilot's ids; a gimbal
command is consumed by the proxy and its GIMBAL_DEVICE_ATTITUDE_STATUS follows; the camera
stream, rendered from the reported pose, is read with OpenCV.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("pymavlink", reason="needs the mavlink extra (pip install deckland[mavlink])")

from _sim_vehicle_procs import Client, connect, free_port, sim_vehicle


def _read_frame(url: str, out: list[np.ndarray]) -> None:
    cap = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
    try:
        for _ in range(5):
            ok, img = cap.read()
            if ok:
                out.append(img)
    finally:
        cap.release()


def test_external_autopilot_proxy(tmp_path: Path) -> None:
    ap_port, port, cam_port = free_port(), free_port(), free_port()
    cam_url = f"http://127.0.0.1:{cam_port}/cam.mjpg"
    with sim_vehicle("--dialect", "ardupilot", "--mavlink", f"tcpin:127.0.0.1:{ap_port}",
                     "--camera-url", "none", "--no-truck", "--duration-s", "80",
                     log_path=tmp_path / "autopilot.log"), \
         sim_vehicle("--external-autopilot", f"tcp:127.0.0.1:{ap_port}", "--mavlink",
                     f"tcpin:127.0.0.1:{port}", "--camera-url", cam_url, "--duration-s", "80",
                     # no truck: it starts once the climb ends and, passing under the UAV,
                     # would make the down range below the truck's roof (or none) by chance
                     "--no-truck", log_path=tmp_path / "proxy.log"):
        time.sleep(2.0)  # let the autopilot listen before the proxy connects
        c = Client(connect(port))
        hb = c.wait_for("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 30.0)
        assert hb is not None and hb.autopilot == 3
        # streams the world provides (answered by the proxy) and the autopilot's own
        for msg_id, us in ((132, 50000), (285, 50000), (32, 20000)):
            assert c.command(511, msg_id, us) == 0
        assert c.command(176, 1, 4) == 0  # GUIDED, forwarded
        assert c.command(400, 1) == 0
        assert c.command(22, 0, 0, 0, 0, 0, 0, 4.0) == 0
        c.pump(6.0)
        lp = c.latest["LOCAL_POSITION_NED"]
        assert -lp.z == pytest.approx(4.0, abs=0.4)
        down = [m for m in c.seen[-300:] if m.get_type() == "DISTANCE_SENSOR" and m.id == 0]
        assert down and all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in down)
        # ray-cast from the reported pose: body height minus the 10 cm mount, +-0.5 m
        # (the autopilot's estimate drifts against the truth the world sees); a dropout (2% of
        # the readings) is sent as max_distance + 1 cm, no return (the MAVLink convention)
        returns = [m for m in down if m.current_distance <= m.max_distance]
        assert len(returns) >= 0.8 * len(down)
        assert returns[-1].current_distance / 100.0 == pytest.approx(-lp.z - 0.1, abs=0.6)
        # the gimbal command is the world's: acknowledged, and reported
        assert c.command(1000, -30.0, 0.0, math.nan, math.nan, 0) == 0
        c.pump(1.5)
        q = c.latest["GIMBAL_DEVICE_ATTITUDE_STATUS"].q
        pitch_up = math.asin(max(-1.0, min(1.0, 2.0 * (q[0] * q[2] - q[3] * q[1]))))
        assert math.degrees(pitch_up) == pytest.approx(-30.0, abs=1.0)
        # a velocity through the proxy is flown by the autopilot
        c.stream_velocity(1.5, 0.0, 0.0, 4.0)
        assert c.latest["LOCAL_POSITION_NED"].vx == pytest.approx(1.5, abs=0.25)
        # the camera stream of the world, read by OpenCV's FFMPEG back-end
        frames: list[np.ndarray] = []
        reader = threading.Thread(target=_read_frame, args=(cam_url, frames), daemon=True)
        reader.start()
        t_end = time.monotonic() + 15.0
        while reader.is_alive() and time.monotonic() < t_end:
            c.velocity(0.0, 0.0, 0.0)
            c.pump(0.05)
        reader.join(timeout=1.0)
        assert frames, "no frame read from the MJPEG stream"
        assert frames[0].shape[:2] == (360, 640)
        assert float(np.std(frames[0])) > 5.0  # a rendered scene, not a blank image
