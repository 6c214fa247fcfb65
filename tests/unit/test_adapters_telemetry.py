"""Telemetry decoding from pymavlink-encoded messages; the [site] defaults; the supervisor."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")
os.environ.setdefault("MAVLINK20", "1")

from deckland.adapters.mavlink.dialect import Dialect, FlightMode, px4_custom_mode
from deckland.adapters.mavlink.link import Received, require_mavutil
from deckland.adapters.mavlink.safety import (
    Output,
    ReleaseReason,
    SafetySupervisor,
    SupervisorState,
    VehicleStatus,
)
from deckland.adapters.mavlink.telemetry import (
    LaserMapping,
    TelemetryConfig,
    TelemetryState,
)
from deckland.adapters.site import SiteConfig, load_fly_config


def _mav():  # type: ignore[no-untyped-def]
    m = require_mavutil().mavlink
    return m.MAVLink(None, srcSystem=1, srcComponent=1)


def _decoded(mav, msg):  # type: ignore[no-untyped-def]
    """Encode with pymavlink and decode again (what the link hands on)."""
    return mav.decode(bytearray(msg.pack(mav)))


def test_local_position_attitude_lasers_gimbal_to_observation() -> None:
    mav = _mav()
    tel = TelemetryState(Dialect.from_heartbeat(12))
    msgs = [
        mav.heartbeat_encode(2, 12, 129, px4_custom_mode(6), 4),
        mav.local_position_ned_encode(1000, 10.0, 20.0, -5.0, 1.0, 2.0, 0.5),
        mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0, 0, 0),
        mav.distance_sensor_encode(1000, 20, 5000, 480, 0, 0, 25, 0),
        mav.distance_sensor_encode(1000, 20, 5000, 5500, 0, 1, 100, 0),  # beyond max: none
        mav.distance_sensor_encode(1000, 20, 5000, 577, 0, 2, 100, 0),
        mav.gimbal_device_attitude_status_encode(
            0, 0, 1000, 32, (math.cos(-0.4), 0.0, math.sin(-0.4), 0.0), math.nan, math.nan,
            math.nan, 0),
    ]
    for i, m in enumerate(msgs):
        tel.ingest(Received(10.0 + 0.001 * i, _decoded(mav, m)))
    assert tel.mode is not None and tel.mode.kind is FlightMode.COMPANION and tel.armed
    obs = tel.observation(10.05)
    od = obs.odometry
    assert od is not None
    np.testing.assert_allclose(od.position_w_m, [20.0, 10.0, 5.0], atol=1e-6)
    assert od.t_s == pytest.approx(10.001)
    assert od.yaw_rad == pytest.approx(math.pi / 2 - 0.3, abs=1e-6)
    assert obs.laser_ranges_m[0] == 4.8 and math.isnan(obs.laser_ranges_m[1])
    assert obs.laser_ranges_m[2] == 5.77
    assert obs.gimbal.pitch_rad == pytest.approx(0.8, abs=1e-6)  # 2 * 0.4 rad, down
    # stale: missing data
    later = tel.observation(11.0)
    assert later.odometry is None and np.all(np.isnan(later.laser_ranges_m))
    assert math.isnan(later.gimbal.pitch_rad)


def test_out_of_order_and_reboot_by_boot_time() -> None:
    mav = _mav()
    tel = TelemetryState(Dialect.from_heartbeat(3))
    tel.ingest(Received(1.0, _decoded(mav, mav.local_position_ned_encode(5000, 1, 2, -3, 0, 0, 0))))
    tel.ingest(Received(1.01, _decoded(mav, mav.local_position_ned_encode(4990, 9, 9, -9, 0, 0,
                                                                          0))))
    assert tel.counters.stale_order == 1
    assert tel._latest.local is not None and tel._latest.local[1].x == 1.0
    # a reboot: the boot clock starts again near zero
    tel.ingest(Received(1.02, _decoded(mav, mav.local_position_ned_encode(100, 7, 7, -7, 0, 0,
                                                                          0))))
    assert tel.counters.reboots == 1 and tel._latest.local[1].x == 7.0


def test_lasers_by_configured_id_and_by_orientation() -> None:
    mav = _mav()
    tel = TelemetryState(Dialect.from_heartbeat(12), TelemetryConfig(laser_sensor_ids=(7, 8, 9)))
    tel.ingest(Received(0.0, _decoded(mav, mav.distance_sensor_encode(1, 20, 5000, 300, 0, 7, 25,
                                                                      0))))
    tel.ingest(Received(0.0, _decoded(mav, mav.distance_sensor_encode(2, 20, 5000, 300, 0, 0, 25,
                                                                      0))))
    assert tel.counters.unmapped_lasers == 1
    assert tel.ranges(0.0)[0][0] == 3.0
    by_orient = TelemetryState(Dialect.from_heartbeat(12),
                               TelemetryConfig(laser_mapping=LaserMapping.ORIENTATION))
    by_orient.ingest(Received(0.0, _decoded(mav, mav.distance_sensor_encode(
        1, 20, 5000, 250, 0, 42, 25, 0))))
    assert by_orient.ranges(0.0)[0][0] == 2.5
    with pytest.raises(ValueError, match="laser_sensor_ids"):
        TelemetryConfig(laser_sensor_ids=(1, 1, 2))


def test_site_defaults_equal_the_simulated_vehicles_site() -> None:
    from deckland.eval.trial import build_setup
    from deckland.mission.config import MissionConfig
    from deckland.sim.config import load_sim_config
    from deckland.sim.knowledge import static_knowledge

    setup = build_setup(load_sim_config())
    know = static_knowledge(setup.sim)
    site = SiteConfig()
    mine = site.mission_config(MissionConfig())
    for name in MissionConfig.__dataclass_fields__:
        a, b = getattr(mine, name), getattr(setup.mission, name)
        if isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12), name
        elif isinstance(a, tuple):  # (x, y) pairs, and the road map's points
            np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float),
                                       rtol=1e-12, atol=1e-12, err_msg=name)
        else:
            assert a == b, name
    assert site.camera == know.camera
    assert site.b_t_c_m == pytest.approx(know.b_t_c_m)
    assert site.control_hz == know.control_hz
    assert mine.laser_mount_z_m == pytest.approx(know.b_t_l_m[2])


def test_site_toml(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text("[site]\nhover_north_m = 3.0\nhover_east_m = 4.0\nroad_course_deg = 90.0\n"
                 "[servo]\nibvs_gain = 2.0\n")
    mission, _site = load_fly_config(p)
    assert mission.hover_point_w_m == (4.0, 3.0)
    assert mission.road_direction_rad == pytest.approx(0.0, abs=1e-12)  # east
    assert mission.ibvs_gain == 2.0
    p.write_text("[map]\nhover_height_m = 6.0\n")
    with pytest.raises(ValueError, match=r"hover_height_m.*\[site\]"):
        load_fly_config(p)
    p.write_text("[site]\nhover_norht_m = 1.0\n")
    with pytest.raises(ValueError, match="hover_norht_m"):
        load_fly_config(p)
    p.write_text("[site]\ncontrol_hz = 5.0\n")
    with pytest.raises(ValueError, match="control_hz"):
        load_fly_config(p)


def _status(t: float, mode: FlightMode | None = FlightMode.COMPANION, pos_age: float = 0.0,
            armed: bool = True) -> VehicleStatus:
    return VehicleStatus(t, mode, "X", armed, True, 0.1, pos_age, 0.1)


def test_supervisor_rules() -> None:
    sup = SafetySupervisor(Dialect.from_heartbeat(12))
    assert sup.step(_status(0.0, FlightMode.HOLD)).output is Output.ZERO_VELOCITY  # PX4 waits
    assert sup.step(_status(0.1)).output is Output.MISSION
    assert sup.step(_status(0.2, pos_age=0.5)).output is Output.ZERO_VELOCITY
    assert sup.state is SupervisorState.HOLDING
    assert sup.step(_status(0.3)).output is Output.MISSION  # telemetry back
    assert sup.step(_status(1.0, pos_age=0.4)).output is Output.ZERO_VELOCITY
    assert sup.step(_status(2.55, pos_age=1.95)).output is Output.ZERO_VELOCITY
    assert sup.step(_status(2.65, pos_age=2.05)).output is Output.NOTHING
    assert sup.reason is ReleaseReason.TELEMETRY_LOST
    ap = SafetySupervisor(Dialect.from_heartbeat(3))
    assert ap.step(_status(0.0, FlightMode.HOLD)).output is Output.NOTHING  # ArduPilot waits
    assert ap.step(_status(0.1)).output is Output.MISSION
    assert ap.step(_status(0.2, FlightMode.MANUAL)).output is Output.NOTHING
    assert ap.reason is ReleaseReason.PILOT_MODE_CHANGE
    assert ap.step(_status(0.3)).output is Output.NOTHING  # never re-engages


def test_signing_key_file(tmp_path: Path) -> None:
    from deckland.adapters.mavlink.link import load_signing_key

    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert load_signing_key(raw) == bytes(range(32))
    hexed = tmp_path / "hex.key"
    hexed.write_text(bytes(range(32)).hex() + "\n")
    assert load_signing_key(hexed) == bytes(range(32))
    bad = tmp_path / "bad.key"
    bad.write_text("too short")
    with pytest.raises(ValueError, match="32 raw bytes or 64 hex"):
        load_signing_key(bad)


def test_companion_options_need_connect(capsys: pytest.CaptureFixture[str]) -> None:
    from deckland.cli import main

    assert main(["fly", "--camera", "0", "--no-video"]) == 2
    assert "--camera: only with --connect URL" in capsys.readouterr().err
    assert main(["fly", "--connect", "udpin:127.0.0.1:9", "--family", "x"]) == 2
    assert "not with --connect" in capsys.readouterr().err


def test_non_finite_telemetry_is_dropped_and_counted() -> None:
    mav = _mav()
    tel = TelemetryState(Dialect.from_heartbeat(12))
    tel.ingest(Received(1.0, _decoded(mav, mav.local_position_ned_encode(10, 1, 2, -3, 0, 0, 0))))
    tel.ingest(Received(1.0, _decoded(mav, mav.attitude_encode(10, 0, 0, 0, 0, 0, 0))))
    tel.ingest(Received(1.01, _decoded(mav, mav.local_position_ned_encode(
        20, math.nan, 2, -3, 0, 0, 0))))
    tel.ingest(Received(1.01, _decoded(mav, mav.attitude_encode(20, math.inf, 0, 0, 0, 0, 0))))
    assert tel.counters.bad_values == 2
    od = tel.odometry(1.02)
    assert od is not None and np.all(np.isfinite(od.position_w_m))
    np.testing.assert_allclose(od.position_w_m, [2.0, 1.0, 3.0])
