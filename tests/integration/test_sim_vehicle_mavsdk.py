"""MAVSDK (the PX4 project's SDK, native 4.x binding) flies `deckland sim-vehicle --dialect px4`.

A client nobody here wrote: its action plugin arms and takes off (NAV_TAKEOFF with NaN
arguments -> MIS_TAKEOFF_ALT 2.5 m), its offboard plugin streams velocity set-points and starts
OFFBOARD, its telemetry plugin reads position, velocity, flight mode, armed and landed state;
then it lands. Asserts: altitude reached (2.5 +- 0.4 m), HOLD after take-off, OFFBOARD entered,
the commanded 1.5 m/s north followed as PX4 SIH does (settling ~6 % short: 1.41 +- 0.15 m/s, east
within 0.2 m/s), the flight mode back to HOLD when offboard stops, and after LAND: on the
ground and disarmed.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk", reason="needs MAVSDK-Python 4.x (the test extra)")

from _sim_vehicle_procs import free_port, sim_vehicle  # noqa: E402


def _wait(pred: object, timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(0.1)
    return False


def test_mavsdk_flies_px4_offboard_velocity(tmp_path: Path) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    port = free_port()
    with sim_vehicle("--dialect", "px4", "--mavlink", f"tcpin:127.0.0.1:{port}",
                     "--camera-url", "none", "--duration-s", "90",
                     log_path=tmp_path / "vehicle.log"):
        time.sleep(1.0)
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            for _ in range(50):  # the vehicle's server may not listen yet
                if int(sdk.add_any_connection(f"tcpout://127.0.0.1:{port}")) == 0:
                    break
                time.sleep(0.3)
            system = sdk.first_autopilot(30.0)
            assert system is not None, "no autopilot found by MAVSDK"
            tel, act, off = Telemetry(system), Action(system), Offboard(system)
            assert _wait(lambda: tel.landed_state() == LandedState.ON_GROUND, 10.0)
            assert not tel.armed()

            act.arm()
            assert _wait(tel.armed, 3.0)
            act.takeoff()
            assert _wait(lambda: tel.in_air(), 5.0)
            assert _wait(lambda: tel.flight_mode() == FlightMode.HOLD
                         and abs(tel.position_velocity_ned().velocity.down_m_s) < 0.2, 15.0)
            pv = tel.position_velocity_ned()
            assert -pv.position.down_m == pytest.approx(2.5, abs=0.4)
            north0 = pv.position.north_m

            off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            time.sleep(1.5)  # PX4 accepts OFFBOARD once set-points have streamed ~1 s
            off.start()
            assert _wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
            off.set_velocity_ned(VelocityNedYaw(1.5, 0.0, 0.0, 0.0))
            time.sleep(6.0)
            v = tel.position_velocity_ned().velocity
            assert v.north_m_s == pytest.approx(1.5 * 0.94, abs=0.15)
            assert abs(v.east_m_s) < 0.2
            assert tel.position_velocity_ned().position.north_m - north0 > 5.0

            off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            time.sleep(1.0)
            off.stop()
            assert _wait(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0)
            act.land()
            assert _wait(lambda: tel.landed_state() == LandedState.LANDING, 3.0)
            assert _wait(lambda: not tel.armed(), 20.0)
            assert tel.landed_state() == LandedState.ON_GROUND
            assert -tel.position_velocity_ned().position.down_m < 1.0
        finally:
            sdk.destroy()
