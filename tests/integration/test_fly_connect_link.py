"""The companion adapter against a scripted pymavlink autopilot over loopback UDP.

Each test runs the real session (the real mission, no camera) in a thread against
``tests/mavlink_peer.ScriptedAutopilot`` and asserts on what the peer received.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

pytest.importorskip("pymavlink")

import itertools

from deckland.adapters.fly_connect import build_mission
from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.dialect import Autopilot
from deckland.adapters.mavlink.link import MavlinkConnectionError, MavlinkLink
from deckland.adapters.mavlink.safety import ReleaseReason, SupervisorState
from deckland.adapters.mavlink.session import (
    FlightSession,
    SessionConfig,
    SessionOutcome,
    SessionResult,
)
from deckland.adapters.site import SiteConfig
from mavlink_peer import PX4_LOITER, PX4_POSCTL, PeerState, ScriptedAutopilot


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Flight:
    peer: ScriptedAutopilot
    session: FlightSession
    thread: threading.Thread
    stop: threading.Event
    out: dict[str, SessionResult]

    def result(self, timeout_s: float = 10.0) -> SessionResult:
        self.thread.join(timeout_s)
        assert not self.thread.is_alive(), "session did not end"
        time.sleep(0.1)  # the last messages reach the peer
        return self.out["result"]

    def wait_engaged(self, timeout_s: float = 5.0) -> float:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.session.supervisor.state is SupervisorState.ENGAGED:
                return time.monotonic()
            time.sleep(0.01)
        raise AssertionError(f"never engaged: {self.session.supervisor.state}")


def start_flight(
    px4: bool = True, duration_s: float = 8.0, key: bytes | None = None, **peer_kw: Any
) -> Flight:
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", signing_key=key, clock=time.monotonic)
    peer = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", px4=px4, signing_key=key,
                             **peer_kw).start()
    lock, initial = link.wait_for_autopilot(3.0)
    site = SiteConfig()
    pilot, _ = build_mission(site.mission_config(), site)
    session = FlightSession(link, lock, pilot, config=SessionConfig(duration_s=duration_s),
                            initial=initial, clock=time.monotonic)
    stop = threading.Event()
    out: dict[str, SessionResult] = {}

    def run() -> None:
        try:
            out["result"] = session.run(stop=stop.is_set)
        finally:
            link.close()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return Flight(peer, session, th, stop, out)


@pytest.fixture
def flights() -> Iterator[list[Flight]]:
    made: list[Flight] = []
    yield made
    for f in made:
        f.stop.set()
        f.thread.join(5.0)
        f.peer.stop()


def test_no_heartbeat_names_the_url() -> None:
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    link = MavlinkLink(url)
    t0 = time.monotonic()
    with pytest.raises(MavlinkConnectionError, match=f"no autopilot HEARTBEAT on {url}"):
        link.wait_for_autopilot(0.4)
    assert 0.35 < time.monotonic() - t0 < 2.0
    link.close()


def test_cli_no_heartbeat_exit_code_names_url(capsys: pytest.CaptureFixture[str]) -> None:
    from deckland.cli import main

    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    assert main(["fly", "--connect", url, "--heartbeat-timeout-s", "0.3", "--json"]) == 2
    assert url in capsys.readouterr().err


@pytest.mark.parametrize("px4", [True, False])
def test_dialect_recognised_and_gcs_heartbeat_ignored(px4: bool) -> None:
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    gcs = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", system=255, component=190,
                            telemetry_on=False)
    gcs.send_buf(gcs.conn.mav.heartbeat_encode(ids.MAV_TYPE_GCS, ids.MAV_AUTOPILOT_INVALID,
                                               0, 0, 4).pack(gcs.conn.mav))
    peer = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", px4=px4).start()
    try:
        lock, _ = link.wait_for_autopilot(3.0)
        assert (lock.system, lock.component) == (1, 1)
        assert lock.dialect.autopilot is (Autopilot.PX4 if px4 else Autopilot.ARDUPILOT)
        assert link.counters.foreign >= 1  # the GCS heartbeat came first and was not locked
    finally:
        peer.stop()
        gcs.stop()
        link.close()


def test_px4_streams_setpoints_then_engages_in_offboard(flights: list[Flight]) -> None:
    f = start_flight(px4=True, duration_s=3.0)
    flights.append(f)
    f.wait_engaged()
    res = f.result()
    sps = f.peer.setpoints
    assert len(sps) > 40
    assert {s.type_mask for s in sps} == {ids.TYPE_MASK_VELOCITY_YAW_RATE}
    assert {s.frame for s in sps} == {ids.MAV_FRAME_LOCAL_NED}
    gaps = [b.t_s - a.t_s for a, b in itertools.pairwise(sps)]
    assert max(gaps) < 0.1  # never below 10 Hz
    rate = (len(sps) - 1) / (sps[-1].t_s - sps[0].t_s)
    assert 25.0 < rate < 35.0  # the control rate
    # the interval requests went out (ArduPilot streams nothing until asked)
    asked = {int(p[0]) for _, c, p in f.peer.commands if c == ids.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert {ids.MSG_LOCAL_POSITION_NED, ids.MSG_ATTITUDE, ids.MSG_DISTANCE_SENSOR} <= asked
    assert res.outcome is SessionOutcome.TIMEOUT and res.reason is ReleaseReason.STOPPED
    # end of the flight: deckland hands the vehicle to position hold
    modes = [p for _, c, p in f.peer.commands if c == ids.MAV_CMD_DO_SET_MODE]
    assert modes and modes[-1][1:3] == (4.0, 3.0)


def test_ardupilot_waits_for_guided_and_never_arms(flights: list[Flight]) -> None:
    # LOITER: the pilot has not switched to GUIDED
    f = start_flight(px4=False, duration_s=1.5, state=PeerState(custom_mode=5))
    flights.append(f)
    res = f.result()
    assert f.peer.setpoints == []  # ArduPilot: nothing is streamed while waiting
    cmds = {c for _, c, _ in f.peer.commands}
    assert ids.MAV_CMD_COMPONENT_ARM_DISARM not in cmds and ids.MAV_CMD_NAV_TAKEOFF not in cmds
    assert res.outcome is SessionOutcome.TIMEOUT
    assert f.session.params.get("GUID_TIMEOUT") == pytest.approx(3.0)


def test_pilot_mode_change_stops_commanding_within_one_tick(flights: list[Flight]) -> None:
    f = start_flight(px4=True, duration_s=6.0)
    flights.append(f)
    f.wait_engaged()
    time.sleep(0.5)
    assert f.peer.setpoints_after(time.monotonic() - 0.2), "mission set-points flowing"
    t_switch = f.peer.set_mode(PX4_POSCTL)
    res = f.result()
    late = f.peer.setpoints_after(t_switch)
    # at most the set-point already on its way when the heartbeat left, and within one tick
    assert len(late) <= 1
    assert all(s.t_s - t_switch < 1.0 / 30.0 + 0.01 for s in late)
    assert res.reason is ReleaseReason.PILOT_MODE_CHANGE and "POSCTL" in res.detail
    assert res.outcome is SessionOutcome.ABORTED
    # deckland never takes the vehicle back: no mode request after the pilot's switch
    assert not [c for t, c, _ in f.peer.commands if t > t_switch and c == ids.MAV_CMD_DO_SET_MODE]


def test_telemetry_loss_zero_velocity_then_stop_after_2s(flights: list[Flight]) -> None:
    f = start_flight(px4=True, duration_s=10.0)
    flights.append(f)
    f.wait_engaged()
    time.sleep(0.6)
    moving = f.peer.setpoints_after(time.monotonic() - 0.2)
    assert any(abs(s.vn) + abs(s.ve) + abs(s.vd) > 0.05 for s in moving)
    f.peer.telemetry_on = False
    t_loss = time.monotonic()
    res = f.result()
    after = f.peer.setpoints_after(t_loss + 0.4)
    assert after, "zero velocity is commanded during the loss"
    assert all(s.vn == 0.0 and s.ve == 0.0 and s.vd == 0.0 and s.yaw_rate == 0.0 for s in after)
    assert max(s.t_s for s in after) < t_loss + 2.0 + 0.15
    assert min(s.t_s for s in after) < t_loss + 0.6
    assert res.reason is ReleaseReason.TELEMETRY_LOST and res.outcome is SessionOutcome.ABORTED


def test_rejected_command_aborts_safely(flights: list[Flight]) -> None:
    # both gimbal commands rejected: the fallback is tried, then the mission aborts
    f = start_flight(px4=True, duration_s=6.0, ack_results={
        ids.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: ids.MAV_RESULT_DENIED,
        ids.MAV_CMD_DO_MOUNT_CONTROL: ids.MAV_RESULT_UNSUPPORTED,
    })
    flights.append(f)
    res = f.result()
    cmds = [c for _, c, _ in f.peer.commands]
    assert ids.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW in cmds and ids.MAV_CMD_DO_MOUNT_CONTROL in cmds
    assert res.reason is ReleaseReason.COMMAND_REJECTED and res.outcome is SessionOutcome.ABORTED
    assert any("DO_MOUNT_CONTROL" in r for r in res.rejected_commands)
    t_rej = max(t for t, c, _ in f.peer.commands if c == ids.MAV_CMD_DO_MOUNT_CONTROL)
    hold = [p for t, c, p in f.peer.commands if c == ids.MAV_CMD_DO_SET_MODE and t >= t_rej]
    assert hold and hold[0][1:3] == (4.0, 3.0)  # AUTO.LOITER requested
    assert f.peer.state.custom_mode == PX4_LOITER
    assert len(f.peer.setpoints_after(t_rej + 0.1)) == 0


def test_arm_rejected_with_arm_and_takeoff_aborts(flights: list[Flight]) -> None:
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    peer = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", px4=False,
                             ack_results={ids.MAV_CMD_COMPONENT_ARM_DISARM: ids.MAV_RESULT_DENIED})
    peer.state.armed = False
    peer.state.landed_state = ids.MAV_LANDED_STATE_ON_GROUND
    peer.state.d = 0.0
    peer.state.custom_mode = 0
    peer.start()
    try:
        lock, initial = link.wait_for_autopilot(3.0)
        site = SiteConfig()
        pilot, _ = build_mission(site.mission_config(), site)
        session = FlightSession(link, lock, pilot, initial=initial,
                                config=SessionConfig(duration_s=5.0, arm_and_takeoff=True))
        res = session.run()
    finally:
        peer.stop()
        link.close()
    assert res.reason is ReleaseReason.COMMAND_REJECTED and "ARM" in res.detail
    assert not peer.state.armed
    assert ids.MAV_CMD_NAV_TAKEOFF not in {c for _, c, _ in peer.commands}


class _TouchdownPilot:
    """Flies forward for a few ticks, then reports touchdown (the mission's motors_off)."""

    def __init__(self, ticks: int = 15) -> None:
        self.n = 0
        self.ticks = ticks

    def update(self, observation: Any) -> Any:
        from deckland.messages import Command, VelocityCommand

        self.n += 1
        return Command(VelocityCommand(1.0, 0.0, 0.0, 0.0, motors_off=self.n > self.ticks))


@pytest.mark.parametrize(("px4", "refuse_disarm"), [(True, False), (False, False), (True, True),
                                                   (False, True)])
def test_touchdown_stops_the_motors(px4: bool, refuse_disarm: bool) -> None:
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}")
    acks = {ids.MAV_CMD_COMPONENT_ARM_DISARM: ids.MAV_RESULT_DENIED} if refuse_disarm else {}
    peer = ScriptedAutopilot(f"udpout:127.0.0.1:{port}", px4=px4, ack_results=acks).start()
    try:
        lock, initial = link.wait_for_autopilot(3.0)
        session = FlightSession(link, lock, _TouchdownPilot(), initial=initial,
                                config=SessionConfig(duration_s=6.0))
        res = session.run()
        time.sleep(0.1)
    finally:
        peer.stop()
        link.close()
    arm = [p for _, c, p in peer.commands if c == ids.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm and arm[0][:2] == (0.0, 21196.0)  # forced disarm at touchdown
    t_td = min(t for t, c, _ in peer.commands if c == ids.MAV_CMD_COMPONENT_ARM_DISARM)
    assert not peer.setpoints_after(t_td + 0.05)  # no set-point after touchdown
    if not refuse_disarm:
        assert res.outcome is SessionOutcome.LANDED and res.disarm_observed
    else:
        # the fallback: PX4 NAV_LAND (the peer disarms on it), ArduPilot LAND mode
        cmds = [(c, p) for _, c, p in peer.commands]
        if px4:
            assert any(c == ids.MAV_CMD_NAV_LAND for c, _ in cmds)
            assert res.outcome is SessionOutcome.LANDED
        else:
            assert (ids.MAV_CMD_DO_SET_MODE, (1.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0)) in [
                (c, tuple(p)) for c, p in cmds]
