"""A scripted MAVLink autopilot for tests (loopback only; not product code).

It behaves as far as the companion adapter needs: HEARTBEAT with the dialect's autopilot id and
custom mode, LOCAL_POSITION_NED + ATTITUDE (+ ODOMETRY for PX4) at 50 Hz, three
DISTANCE_SENSOR and GIMBAL_DEVICE_ATTITUDE_STATUS at 30 Hz, EXTENDED_SYS_STATE, COMMAND_ACK for
every COMMAND_LONG (results scriptable), PARAM_VALUE for the set-point timeout, and a kinematic
vehicle that follows velocity set-points. It records every set-point it receives with its
receive time (``time.monotonic()``) so tests can assert on what the adapter commanded.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from deckland.adapters.mavlink import ids
from deckland.adapters.mavlink.dialect import px4_custom_mode

PX4_OFFBOARD = px4_custom_mode(6)
PX4_POSCTL = px4_custom_mode(3)
PX4_LOITER = px4_custom_mode(4, 3)
AP_GUIDED = 4
AP_LOITER = 5


@dataclass
class ReceivedSetpoint:
    """A SET_POSITION_TARGET_LOCAL_NED as the peer got it."""

    t_s: float
    vn: float
    ve: float
    vd: float
    yaw_rate: float
    type_mask: int
    frame: int


@dataclass
class PeerState:
    """The scripted vehicle (NED)."""

    n: float = -10.0
    e: float = 8.0
    d: float = -5.0
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    yaw: float = 0.0  # NED yaw, rad
    yaw_rate: float = 0.0
    armed: bool = True
    landed_state: int = ids.MAV_LANDED_STATE_IN_AIR
    custom_mode: int = PX4_OFFBOARD
    range_down_cm: int = 500


@dataclass
class ScriptedAutopilot:
    """Runs in a thread; ``start()`` / ``stop()``.

    Attributes:
        url: Its pymavlink connection string (e.g. ``udpout:127.0.0.1:PORT``).
        px4: PX4 dialect (else ArduPilot).
        ack_results: MAV_CMD -> MAV_RESULT to answer (default accepted).
        signing_key: Sign outgoing messages with this key.
        telemetry_on: Whether telemetry (and heartbeats) are sent.
        follow_setpoints: Integrate received velocity set-points.
    """

    url: str
    px4: bool = True
    ack_results: dict[int, int] = field(default_factory=dict)
    signing_key: bytes | None = None
    telemetry_on: bool = True
    follow_setpoints: bool = True
    system: int = 1
    component: int = 1
    state: PeerState = field(default_factory=PeerState)
    setpoints: list[ReceivedSetpoint] = field(default_factory=list)
    commands: list[tuple[float, int, tuple[float, ...]]] = field(default_factory=list)
    sent_positions: list[tuple[float, float, float, float]] = field(default_factory=list)
    raw_sent: list[tuple[str, bytes]] = field(default_factory=list)
    record_raw: bool = False
    param_value: float = 3.0

    def __post_init__(self) -> None:
        if not self.px4 and self.state.custom_mode == PX4_OFFBOARD:
            self.state.custom_mode = AP_GUIDED
        self.conn: Any = mavutil.mavlink_connection(
            self.url, source_system=self.system, source_component=self.component,
            dialect="ardupilotmega",
        )
        if self.signing_key is not None:
            self.conn.setup_signing(self.signing_key, sign_outgoing=True, link_id=1,
                                    allow_unsigned_callback=lambda *_: False)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.boot_t0 = time.monotonic()
        self.heartbeat_period_s = 0.25

    # --- control from the test -------------------------------------------------------------

    def start(self) -> ScriptedAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.conn.close()

    def set_mode(self, custom_mode: int) -> float:
        """Switch mode and send a heartbeat at once; returns the send time."""
        with self._lock:
            self.state.custom_mode = custom_mode
            self._heartbeat()
            return time.monotonic()

    def setpoints_after(self, t_s: float) -> list[ReceivedSetpoint]:
        with self._lock:
            return [s for s in self.setpoints if s.t_s > t_s]

    def send_buf(self, buf: bytes) -> None:
        with self._lock:
            self.conn.write(buf)

    # --- the loop --------------------------------------------------------------------------

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_t0) * 1000)

    def _send(self, name: str, msg: Any) -> None:
        self.conn.mav.send(msg)  # packs (and signs) with the next sequence number
        if self.record_raw:
            self.raw_sent.append((name, bytes(msg.get_msgbuf())))

    def _heartbeat(self) -> None:
        st = self.state
        base = ids.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            ids.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
        ap = ids.MAV_AUTOPILOT_PX4 if self.px4 else ids.MAV_AUTOPILOT_ARDUPILOTMEGA
        self._send("HEARTBEAT", self.conn.mav.heartbeat_encode(2, ap, base, st.custom_mode, 4))

    def _telemetry(self) -> None:
        st = self.state
        mav = self.conn.mav
        tb = self._boot_ms()
        self._send("LOCAL_POSITION_NED",
                   mav.local_position_ned_encode(tb, st.n, st.e, st.d, st.vn, st.ve, st.vd))
        self.sent_positions.append((time.monotonic(), st.n, st.e, st.d))
        self._send("ATTITUDE", mav.attitude_encode(tb, 0.0, 0.0, st.yaw, 0.0, 0.0, st.yaw_rate))

    def _sensors(self) -> None:
        st = self.state
        mav = self.conn.mav
        tb = self._boot_ms()
        for sid, orient in ((0, 25), (1, 100), (2, 100)):
            self._send("DISTANCE_SENSOR", mav.distance_sensor_encode(
                tb, 20, 5000, st.range_down_cm if sid == 0 else 577, 0, sid, orient, 0))
        q = (math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0)  # pitch -90 deg (down)
        self._send("GIMBAL_DEVICE_ATTITUDE_STATUS", mav.gimbal_device_attitude_status_encode(
            0, 0, tb, ids.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, q, math.nan, math.nan,
            math.nan, 0))

    def _handle(self, msg: Any, now: float) -> None:
        t = msg.get_type()
        st = self.state
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append(ReceivedSetpoint(now, msg.vx, msg.vy, msg.vz, msg.yaw_rate,
                                                   msg.type_mask, msg.coordinate_frame))
            if self.follow_setpoints and st.armed:
                st.vn, st.ve, st.vd, st.yaw_rate = msg.vx, msg.vy, msg.vz, msg.yaw_rate
        elif t == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            self.commands.append((now, msg.command, params))
            result = self.ack_results.get(msg.command, ids.MAV_RESULT_ACCEPTED)
            if result == ids.MAV_RESULT_ACCEPTED:
                if msg.command == ids.MAV_CMD_DO_SET_MODE:
                    st.custom_mode = (px4_custom_mode(int(msg.param2), int(msg.param3))
                                      if self.px4 else int(msg.param2))
                elif msg.command == ids.MAV_CMD_COMPONENT_ARM_DISARM:
                    st.armed = msg.param1 > 0.5
                elif msg.command == ids.MAV_CMD_NAV_LAND:
                    st.armed = False
                    st.landed_state = ids.MAV_LANDED_STATE_ON_GROUND
            self._send("COMMAND_ACK", self.conn.mav.command_ack_encode(msg.command, result))
        elif t == "PARAM_REQUEST_READ":
            pid = msg.param_id
            self._send("PARAM_VALUE", self.conn.mav.param_value_encode(
                pid.encode() if isinstance(pid, str) else pid, self.param_value, 9, 1, 0))

    def _run(self) -> None:
        last_hb = last_tel = last_sens = last_ext = -1.0
        last_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                try:
                    while True:
                        m = self.conn.recv_msg()
                        if m is None:
                            break
                        self._handle(m, time.monotonic())
                except OSError:
                    pass
                dt = now - last_t
                last_t = now
                st = self.state
                st.n += st.vn * dt
                st.e += st.ve * dt
                st.d += st.vd * dt
                st.yaw += st.yaw_rate * dt
                if self.telemetry_on:
                    if now - last_hb >= self.heartbeat_period_s:
                        last_hb = now
                        self._heartbeat()
                    if now - last_tel >= 0.02:
                        last_tel = now
                        self._telemetry()
                    if now - last_sens >= 1 / 30:
                        last_sens = now
                        self._sensors()
                    if now - last_ext >= 0.25:
                        last_ext = now
                        self._send("EXTENDED_SYS_STATE",
                                   self.conn.mav.extended_sys_state_encode(0, st.landed_state))
            self._stop.wait(0.002)
