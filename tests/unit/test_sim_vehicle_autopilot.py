"""The simulated vehicle's autopilot core and world, MAVLink-free, on fake time.

Oracles: the issue 9 step responses measured on ArduPilot copter SITL and PX4 SITL SIH, the
dialects' documented defaults (COM_OF_LOSS_T 1 s, GUID_TIMEOUT 3 s, MIS_TAKEOFF_ALT 2.5 m),
and analytic frame conversions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.adapters.sim_vehicle.autopilot import (
    Autopilot,
    CommandResult,
    EstimatedState,
    LandedState,
    VelocityDemand,
)
from deckland.adapters.sim_vehicle.dialect import (
    ARDUPILOT,
    PX4,
    DialectSpec,
    FlightMode,
    dialect_spec,
)
from deckland.adapters.sim_vehicle.session import make_autopilot
from deckland.adapters.sim_vehicle.world import (
    EndReason,
    StartMode,
    VehicleWorld,
    demand_to_command,
)
from deckland.eval.trial import build_setup
from deckland.sim.config import load_sim_config

# issue 9: 2 m/s velocity step from hover, measured
ARDUPILOT_STEP = {0.5: 0.39, 1.0: 1.48, 2.0: 1.90, 4.0: 2.01}
PX4_STEP = {0.5: 0.62, 1.0: 1.20, 2.0: 1.53, 4.0: 1.74, 8.0: 1.88}
RATE_S = 1.0 / 30.0  # the companion's set-point rate


def _world(spec: DialectSpec, start: StartMode = StartMode.GROUND, seed: int = 0
           ) -> tuple[VehicleWorld, Autopilot]:
    setup = build_setup(load_sim_config(multirotor__velocity_response=spec.velocity_response))
    ap = make_autopilot(spec, start)
    w = VehicleWorld(setup, seed, ap, start=start)
    if start is StartMode.HOVERING:
        ap.hold_here(w.estimated_state())
    return w, ap


def _run(w: VehicleWorld, until_s: float, setpoint: tuple[float, float, float] | None = None,
         ap: Autopilot | None = None) -> None:
    t = w.t_s
    while t < until_s - 1e-9:
        t = min(until_s, t + RATE_S)
        if setpoint is not None and ap is not None:
            ap.setpoint(w.t_s, 1, 1479, setpoint, 0.0, 0.0, w.estimated_state())
        w.advance_to(t)


def _takeoff(w: VehicleWorld, ap: Autopilot) -> None:
    s = w.estimated_state()
    if ap.spec is ARDUPILOT:
        assert ap.set_mode(w.t_s, 4, 0, s) is CommandResult.ACCEPTED
    assert ap.arm(w.t_s, True, s) is CommandResult.ACCEPTED
    alt = 5.0 if ap.spec is ARDUPILOT else math.nan
    assert ap.takeoff(w.t_s, alt, w.estimated_state()) is CommandResult.ACCEPTED
    _run(w, w.t_s + 6.0)


def _into_offboard(w: VehicleWorld, ap: Autopilot) -> None:
    _run(w, w.t_s + 1.2, (0.0, 0.0, 0.0), ap)
    main = 6 if ap.spec is PX4 else 4
    assert ap.set_mode(w.t_s, main, 0, w.estimated_state()) is CommandResult.ACCEPTED
    _run(w, w.t_s + 2.0, (0.0, 0.0, 0.0), ap)


@pytest.mark.parametrize(("spec", "figures"), [(ARDUPILOT, ARDUPILOT_STEP), (PX4, PX4_STEP)])
def test_velocity_step_matches_measured_sitl_response(spec: DialectSpec,
                                                      figures: dict[float, float]) -> None:
    w, ap = _world(spec, StartMode.HOVERING)
    _into_offboard(w, ap)
    t0 = w.t_s
    got: dict[float, float] = {}
    for tt in sorted(figures):
        _run(w, t0 + tt, (2.0, 0.0, 0.0), ap)
        got[tt] = w.sim.uav.v[1]  # true north velocity (ENU y)
    for tt, want in figures.items():
        assert abs(got[tt] - want) <= 0.2, (spec.dialect, tt, got[tt], want)


def test_px4_takeoff_climbs_to_mis_takeoff_alt_and_holds_in_auto_loiter() -> None:
    w, ap = _world(PX4)
    assert ap.landed_state(w.estimated_state()) is LandedState.ON_GROUND
    _takeoff(w, ap)
    assert ap.mode is FlightMode.HOLD
    assert ap.custom_mode == (4 << 16) | (3 << 24)  # AUTO LOITER
    est_alt = -w.estimated_state().position_ned_m[2]
    assert est_alt == pytest.approx(2.5, abs=0.25)
    assert ap.landed_state(w.estimated_state()) is LandedState.IN_AIR


def test_px4_offboard_needs_one_second_of_setpoints() -> None:
    w, ap = _world(PX4, StartMode.HOVERING)
    s = w.estimated_state()
    assert ap.set_mode(w.t_s, 6, 0, s) is CommandResult.DENIED  # nothing streamed
    _run(w, w.t_s + 0.5, (0.0, 0.0, 0.0), ap)
    assert ap.set_mode(w.t_s, 6, 0, w.estimated_state()) is CommandResult.DENIED
    _run(w, w.t_s + 0.6, (0.0, 0.0, 0.0), ap)
    assert ap.set_mode(w.t_s, 6, 0, w.estimated_state()) is CommandResult.ACCEPTED
    assert ap.custom_mode == 6 << 16


def test_px4_leaves_offboard_after_com_of_loss_t() -> None:
    w, ap = _world(PX4, StartMode.HOVERING)
    _into_offboard(w, ap)
    _run(w, w.t_s + 2.0, (1.5, 0.0, 0.0), ap)
    t_stop = w.t_s
    _run(w, t_stop + 0.9)
    assert ap.mode is FlightMode.OFFBOARD
    _run(w, t_stop + 1.2)
    assert ap.mode is FlightMode.HOLD  # failsafe to position hold
    _run(w, t_stop + 5.0)
    assert abs(w.sim.uav.v[1]) < 0.2


def test_ardupilot_keeps_velocity_for_guid_timeout_then_hovers_in_guided() -> None:
    w, ap = _world(ARDUPILOT, StartMode.HOVERING)
    _into_offboard(w, ap)
    _run(w, w.t_s + 4.0, (2.0, 0.0, 0.0), ap)
    t_stop = w.t_s
    _run(w, t_stop + 2.8)
    assert w.sim.uav.v[1] == pytest.approx(2.0, abs=0.15)  # still flying the stale command
    _run(w, t_stop + 7.0)
    assert abs(w.sim.uav.v[1]) < 0.2
    assert ap.mode is FlightMode.OFFBOARD and ap.custom_mode == 4  # still GUIDED


def test_guid_timeout_parameter_is_honoured() -> None:
    w, ap = _world(ARDUPILOT, StartMode.HOVERING)
    ap.params["GUID_TIMEOUT"] = 0.5
    _into_offboard(w, ap)
    _run(w, w.t_s + 3.0, (2.0, 0.0, 0.0), ap)
    t_stop = w.t_s
    _run(w, t_stop + 2.5)
    assert abs(w.sim.uav.v[1]) < 0.5


def test_ardupilot_takeoff_only_in_guided_and_armed() -> None:
    w, ap = _world(ARDUPILOT)
    s = w.estimated_state()
    assert ap.takeoff(0.0, 5.0, s) is CommandResult.DENIED  # disarmed
    assert ap.arm(0.0, True, s) is CommandResult.ACCEPTED  # STABILIZE
    assert ap.takeoff(0.0, 5.0, s) is CommandResult.DENIED  # not GUIDED
    assert ap.set_mode(0.0, 4, 0, s) is CommandResult.ACCEPTED
    assert ap.takeoff(0.0, math.nan, s) is CommandResult.DENIED
    assert ap.takeoff(0.0, 5.0, s) is CommandResult.ACCEPTED
    _run(w, 5.0)
    assert -w.estimated_state().position_ned_m[2] == pytest.approx(5.0, abs=0.3)
    assert ap.mode is FlightMode.OFFBOARD  # stays in GUIDED


def test_disarm_in_air_denied_unless_forced_and_arming_after_crash_denied() -> None:
    w, ap = _world(PX4, StartMode.HOVERING)
    s = w.estimated_state()
    assert ap.arm(0.0, False, s) is CommandResult.DENIED
    assert ap.armed
    crashed = EstimatedState(s.position_ned_m, s.velocity_ned_mps, s.yaw_ned_rad, True, False)
    ap2 = Autopilot(PX4)
    assert ap2.arm(0.0, True, crashed) is CommandResult.DENIED
    assert ap.arm(0.0, False, s, force=True) is CommandResult.ACCEPTED
    assert not ap.armed


def test_land_touches_down_and_disarms() -> None:
    w, ap = _world(PX4)
    _takeoff(w, ap)
    assert ap.land(w.t_s, w.estimated_state()) is CommandResult.ACCEPTED
    assert ap.landed_state(w.estimated_state()) is LandedState.LANDING
    _run(w, w.t_s + 12.0)
    assert not ap.armed
    assert ap.landed_state(w.estimated_state()) is LandedState.ON_GROUND
    assert w.end is EndReason.CRASHED  # on the ground, not on the deck (a trial's view)
    assert w.sim.event is not None and w.sim.event.rel_vertical_speed_mps == pytest.approx(
        PX4.land_speed_mps, abs=0.15)


def test_unsupported_masks_and_frames_and_nan_are_ignored_and_counted() -> None:
    w, ap = _world(PX4, StartMode.HOVERING)
    s = w.estimated_state()
    assert not ap.setpoint(0.0, 1, 0, (1.0, 0.0, 0.0), 0.0, 0.0, s)  # position mask
    assert not ap.setpoint(0.0, 6, 1479, (1.0, 0.0, 0.0), 0.0, 0.0, s)  # global frame
    assert not ap.setpoint(0.0, 1, 1479, (math.nan, 0.0, 0.0), 0.0, 0.0, s)
    assert not ap.setpoint(0.0, 1, 1479, (1.0, 0.0, 0.0), 0.0, math.inf, s)
    assert ap.setpoints_rejected == 4
    assert ap.setpoint(0.0, 1, 1479, (1.0, 0.0, 0.0), math.nan, 0.1, s)  # yaw unused
    assert ap.setpoints_accepted == 1


def test_body_offset_frame_rotates_by_heading() -> None:
    ap = Autopilot(PX4, armed=True, mode=FlightMode.OFFBOARD)
    yaw = math.radians(90.0)  # facing east
    s = EstimatedState((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), yaw, False)
    ap.setpoint(0.0, 12, 1479, (1.0, 0.0, 0.0), 0.0, 0.0, s)
    d = ap.update(0.01, s)
    np.testing.assert_allclose(d.velocity_ned_mps, (0.0, 1.0, 0.0), atol=1e-12)


def test_demand_to_command_is_the_ned_enu_heading_conversion() -> None:
    # north 1 m/s while facing north (ENU yaw pi/2): forward in the heading frame
    cmd = demand_to_command(VelocityDemand((1.0, 0.0, -0.5), 0.2, False), math.pi / 2, 1.0)
    v = cmd.velocity
    assert (v.vx_mps, v.vy_mps, v.vz_mps) == pytest.approx((1.0, 0.0, 0.5), abs=1e-12)
    assert v.yaw_rate_radps == pytest.approx(-0.2)  # NED clockwise -> ENU counter-clockwise
    assert cmd.gimbal.pitch_rad == 1.0
    # east 1 m/s while facing north: to the right = -y in FLU
    v = demand_to_command(VelocityDemand((0.0, 1.0, 0.0), 0.0, False), math.pi / 2, 1.0).velocity
    assert (v.vx_mps, v.vy_mps) == pytest.approx((0.0, -1.0), abs=1e-12)


def test_truck_starts_when_flown_from_outside_airborne() -> None:
    w, ap = _world(ARDUPILOT)
    s = w.estimated_state()
    ap.set_mode(0.0, 4, 0, s)
    ap.arm(0.0, True, s)
    ap.takeoff(0.0, 5.0, s)
    _run(w, 0.5)
    assert not w.truck_started  # in GUIDED but still taking off
    _run(w, 5.0)
    assert w.truck_started
    s_before = w.sim.truck.state.s_m
    _run(w, 6.0)
    assert w.sim.truck.state.s_m - s_before == pytest.approx(w.config.truck.speed_mps,
                                                             rel=0.15)


def test_same_seed_same_world() -> None:
    runs = []
    for _ in range(2):
        w, ap = _world(PX4)
        _takeoff(w, ap)
        runs.append(w.to_dataframe())
    assert runs[0].equals(runs[1])


def test_time_does_not_run_backwards_and_nan_time_is_refused() -> None:
    w, _ = _world(PX4)
    w.advance_to(1.0)
    k = w.k
    assert w.advance_to(0.5) == 0 and w.k == k
    with pytest.raises(ValueError, match="t_s"):
        w.advance_to(math.nan)


def test_dialect_modes_round_trip_and_unknown_dialect_named() -> None:
    assert PX4.decode_mode(4, 3) is FlightMode.HOLD
    assert PX4.decode_mode(6, 9) is FlightMode.OFFBOARD  # OFFBOARD has no sub mode
    assert PX4.decode_mode(4, 9) is None
    assert ARDUPILOT.decode_mode(17, 0) is FlightMode.HOLD
    assert ARDUPILOT.custom_mode(FlightMode.HOLD, 17) == 17  # BRAKE as requested
    assert ARDUPILOT.custom_mode(FlightMode.LAND) == 9
    assert PX4.split_custom_mode(PX4.custom_mode(FlightMode.LAND)) == (4, 6)
    with pytest.raises(ValueError, match="dialect"):
        dialect_spec("inav")
