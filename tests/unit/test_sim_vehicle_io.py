"""sim-vehicle I/O pieces: telemetry encoding, message handling, streams, MJPEG, CLI errors.

Oracles: MAVLink's documented conventions (cm, orientation codes, pitch positive up), the
contract's ids and results, analytic rotations, OpenCV decoding what the server encodes.
"""

from __future__ import annotations

import math
import os
import threading
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from deckland.adapters.mavlink.link import load_signing_key
from deckland.adapters.sim_vehicle.autopilot import Autopilot, EstimatedState
from deckland.adapters.sim_vehicle.dialect import ARDUPILOT, PX4, FlightMode
from deckland.adapters.sim_vehicle.link import StreamScheduler
from deckland.adapters.sim_vehicle.mjpeg import MjpegServer, parse_camera_url
from deckland.adapters.sim_vehicle.telemetry import (
    VehicleView,
    build_messages,
    gimbal_quaternion,
    laser_quaternion_frd,
)
from deckland.cli import main
from deckland.frames import flu_to_frd
from deckland.sim.sensors import laser_directions_b

pymavlink = pytest.importorskip("pymavlink", reason="needs the mavlink extra")


def _mav() -> object:
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    return mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _quat_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _view(lasers: tuple[float, float, float] = (4.0, math.nan, 60.0)) -> VehicleView:
    return VehicleView(12.345, 3, True, 4, 2, (1.0, 2.0, -5.0), (0.5, 0.0, 0.0),
                       (0.0, 0.0, 0.3), 0.0, np.array(lasers), 0.2, 50.0, math.radians(30),
                       math.radians(-45.0), 0.0)


def test_laser_quaternions_point_the_sensor_x_axis_along_the_beams() -> None:
    tilt = math.radians(30.0)
    dirs = laser_directions_b(tilt)
    for i in range(3):
        beam = _quat_matrix(laser_quaternion_frd(i, tilt)) @ np.array([1.0, 0.0, 0.0])
        np.testing.assert_allclose(beam, flu_to_frd(dirs[i]), atol=1e-12)


def test_gimbal_quaternion_pitch_positive_up() -> None:
    # pitch -90 deg (down): the camera's x axis points along +z of FRD (down)
    x = _quat_matrix(gimbal_quaternion(math.radians(-90.0), 0.0)) @ np.array([1.0, 0, 0])
    np.testing.assert_allclose(x, (0.0, 0.0, 1.0), atol=1e-12)


def test_distance_sensors_in_cm_and_no_return_beyond_max() -> None:
    msgs = build_messages(_mav(), 132, _view())
    assert [m.id for m in msgs] == [0, 1, 2]
    assert [m.orientation for m in msgs] == [25, 100, 100]
    assert msgs[0].current_distance == 400 and msgs[0].min_distance == 20
    assert msgs[1].current_distance > msgs[1].max_distance == 5000  # NaN: no return
    assert msgs[2].current_distance == 6000 > msgs[2].max_distance  # out of range
    assert msgs[0].time_boot_ms == 12345


def test_heartbeat_attitude_mount_and_odometry() -> None:
    mav = _mav()
    hb = build_messages(mav, 0, _view())[0]
    assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 4)
    assert hb.base_mode & 128 and hb.base_mode & 1
    ms = build_messages(mav, 158, _view())[0]
    assert ms.pointing_a == -4500
    od = build_messages(mav, 331, _view())[0]
    # yaw 0.3 rad: the NED velocity (0.5, 0, 0) is forward-left in the body frame
    assert od.vx == pytest.approx(0.5 * math.cos(0.3), abs=1e-6)
    assert od.vy == pytest.approx(-0.5 * math.sin(0.3), abs=1e-6)
    assert (od.frame_id, od.child_frame_id) == (1, 12)


def _handler(spec: object) -> tuple[object, Autopilot, StreamScheduler]:
    from deckland.adapters.sim_vehicle.handler import MessageHandler

    ap = Autopilot(spec, mode=FlightMode.HOLD)  # type: ignore[arg-type]
    streams = StreamScheduler(ap.spec.default_streams_hz, {30, 32, 331, 132})
    return MessageHandler(ap, streams, _mav(), _view), ap, streams


_STATE = EstimatedState((0.0, 0.0, -0.25), (0.0, 0.0, 0.0), 0.0, True)


def test_odometry_refused_by_ardupilot_accepted_by_px4() -> None:
    h, _, streams = _handler(ARDUPILOT)
    assert h.command(511, (331, 20000, 0, 0, 0, 0, 0), 0.0, _STATE)[0].value == 2
    assert 331 not in streams.period_s
    h, _, streams = _handler(PX4)
    assert h.command(511, (331, 20000, 0, 0, 0, 0, 0), 0.0, _STATE)[0].value == 0
    assert streams.period_s[331] == pytest.approx(0.02)


def test_unknown_command_unsupported_and_bad_arm_param_denied() -> None:
    h, ap, _ = _handler(PX4)
    assert h.command(31000, (0,) * 7, 0.0, _STATE)[0].value == 3
    assert h.command(400, (math.nan, 0, 0, 0, 0, 0, 0), 0.0, _STATE)[0].value == 2
    assert not ap.armed


def test_param_read_by_name_and_set() -> None:
    h, ap, _ = _handler(PX4)
    mav = _mav()
    read = mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)
    out = h.handle(read, 0.0, _STATE)
    assert out[0].param_value == pytest.approx(1.0)
    setm = mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
    h.handle(setm, 0.0, _STATE)
    assert ap.setpoint_timeout_s() == 0.5
    assert h.handle(mav.param_request_read_encode(1, 1, b"NOPE", -1), 0.0, _STATE) == []
    # another system's command is not ours
    other = mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert h.handle(other, 0.0, _STATE) == []
    assert h.counters["not_for_us"] == 1


def test_stream_scheduler_intervals() -> None:
    s = StreamScheduler({0: 1.0}, {0, 30})
    assert s.set_interval(30, 100000, 0.0)  # 10 Hz
    n = sum(30 in s.due(k * 0.01) for k in range(100))
    assert n == 10
    assert s.set_interval(30, -1, 1.0) and 30 not in s.period_s
    assert not s.set_interval(999, 1000, 1.0)
    assert not s.set_interval(30, math.nan, 1.0)


def test_signing_key_file_formats(tmp_path: Path) -> None:
    key = bytes(range(32))
    (tmp_path / "raw").write_bytes(key)
    (tmp_path / "hex").write_text(key.hex() + "\n")
    (tmp_path / "bad").write_text("short")
    assert load_signing_key(tmp_path / "raw") == key
    assert load_signing_key(tmp_path / "hex") == key
    with pytest.raises(ValueError, match="--signing-key"):
        load_signing_key(tmp_path / "bad")
    with pytest.raises(ValueError, match="--signing-key"):
        load_signing_key(tmp_path / "missing")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_mjpeg_server_serves_exactly_its_path_and_opencv_reads_it() -> None:
    url = f"http://127.0.0.1:{_free_port()}/cam/a.mjpg"
    server = MjpegServer(url)
    server.start()
    stop = threading.Event()
    rng = np.random.default_rng(0)
    img = (rng.random((360, 640)) * 255).astype(np.uint8)
    img[100:200, 100:300] = 255

    def feed() -> None:
        while not stop.is_set():
            server.publish(img, 0.0)
            stop.wait(1.0 / 30.0)

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    try:
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(url.replace("a.mjpg", "b.mjpg"), timeout=5)
        assert err.value.code == 404
        cap = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
        ok, frame = cap.read()
        cap.release()
        assert ok and frame.shape[:2] == (360, 640)
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        # JPEG quality 90: close to the original
        assert float(np.mean(np.abs(gray.astype(float) - img))) < 12.0
        assert float(np.mean(gray[110:190, 110:290])) > 240.0
    finally:
        stop.set()
        server.close()


def test_camera_url_must_be_http_with_port() -> None:
    with pytest.raises(ValueError, match="--camera-url"):
        parse_camera_url("rtsp://127.0.0.1:8554/x")
    with pytest.raises(ValueError, match="--camera-url"):
        parse_camera_url("http://127.0.0.1/x")
    assert parse_camera_url("http://127.0.0.1:8554/camera.mjpg") == ("127.0.0.1", 8554,
                                                                     "/camera.mjpg")


@pytest.mark.parametrize(("args", "option"), [
    (["--speedup", "0"], "--speedup"),
    (["--speedup", "nan"], "--speedup"),
    (["--seed", "-1"], "--seed"),
    (["--duration-s", "-3"], "--duration-s"),
    (["--family", "nope"], "--family"),
    (["--speed-kmh", "80"], "--speed-kmh"),
    (["--require-signing"], "--require-signing"),
    (["--mavlink", "nonsense"], "--mavlink"),
    (["--camera-url", "ftp://x:1/y", "--mavlink", "udpin:127.0.0.1:0"], "--camera-url"),
])
def test_bad_cli_values_name_the_option(args: list[str], option: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim-vehicle", *args]) == 2
    assert option in capsys.readouterr().err


def test_vehicle_setup_is_the_fly_family_scenario() -> None:
    import dataclasses

    from deckland.commands.sim_vehicle import vehicle_setup
    from deckland.eval.scenarios import sample_scenario
    from deckland.eval.trial import build_setup
    from deckland.sim.config import load_sim_config

    got = vehicle_setup("outdoor", 7, None, None, "ardupilot")
    # = deckland fly --family outdoor --seed 7 --autopilot-response ardupilot
    overrides = sample_scenario("outdoor", 7).sim_overrides()
    want = build_setup(load_sim_config(**overrides, multirotor__velocity_response="ardupilot"))
    assert got.mission == want.mission and got.hover_s_m == want.hover_s_m
    assert got.sim == want.sim
    assert got.sim.multirotor.velocity_response.value == "ardupilot"
    # the response preset is the only difference from the m100 scenario of the same seed
    m100 = build_setup(load_sim_config(**overrides))
    assert dataclasses.replace(got.sim, multirotor=dataclasses.replace(
        got.sim.multirotor, velocity_response=m100.sim.multirotor.velocity_response)) == m100.sim
