"""Velocity-response presets: 2 m/s steps from hover against the SITL figures of issue 9."""

from __future__ import annotations

import math

import pytest

from deckland.cli import main
from deckland.sim.config import MultirotorConfig, load_sim_config
from deckland.sim.dynamics import Multirotor
from deckland.sim.velocity_response import (
    ARDUPILOT_HORIZONTAL,
    SCurveShaper,
    VelocityResponse,
    parse_velocity_response,
    scurve_accel_target,
)

DT_S = 1.0 / 300.0


def step_response(response: str, times_s: tuple[float, ...], step_mps: float = 2.0,
                  axis: int = 0, yaw_rad: float = 0.0) -> list[float]:
    """World-frame velocity along ``axis`` after a heading-frame x step (no command latency)."""
    uav = Multirotor(MultirotorConfig(velocity_response=response, initial_yaw_rad=yaw_rad))
    out: list[float] = []
    k = 0
    for t in times_s:
        while k * DT_S < t - 1e-9:
            cmd = (step_mps, 0.0, 0.0, 0.0) if axis < 2 else (0.0, 0.0, step_mps, 0.0)
            uav.step(DT_S, cmd, False, (0.0, 0.0, 0.0))
            k += 1
        out.append(uav.v[axis])
    return out


@pytest.mark.parametrize(
    ("response", "times_s", "measured_mps"),
    [
        # issue 9: the embedded M100-class model as it was
        ("m100", (0.5, 1.0, 2.0, 4.0), (1.30, 1.84, 1.96, 1.99)),
        # ArduPilot copter SITL, GUIDED, mask 1479
        ("ardupilot", (0.5, 1.0, 2.0, 4.0), (0.39, 1.48, 1.90, 2.01)),
        # PX4 SITL, SIH quadrotor, OFFBOARD, mask 1479
        ("px4", (0.5, 1.0, 2.0, 4.0, 8.0), (0.62, 1.20, 1.53, 1.74, 1.88)),
    ],
)
def test_step_response_matches_sitl(response: str, times_s: tuple[float, ...],
                                    measured_mps: tuple[float, ...]) -> None:
    got = step_response(response, times_s)
    for t, g, m in zip(times_s, got, measured_mps, strict=True):
        assert g == pytest.approx(m, abs=0.1), f"{response} at {t} s: {g:.3f} vs {m}"


def test_px4_settles_about_six_percent_short() -> None:
    (v,) = step_response("px4", (30.0,))
    assert v == pytest.approx(0.94 * 2.0, abs=0.02)


def test_presets_are_yaw_invariant() -> None:
    """The shaping acts on the world-frame vector: a rotated step gives the same speed."""
    a = step_response("ardupilot", (0.5, 1.0, 2.0), axis=0)
    yaw = math.radians(30.0)
    m = Multirotor(MultirotorConfig(velocity_response="ardupilot", initial_yaw_rad=yaw))
    speeds = []
    k = 0
    for t in (0.5, 1.0, 2.0):
        while k * DT_S < t - 1e-9:
            m.step(DT_S, (2.0, 0.0, 0.0, 0.0), False, (0.0, 0.0, 0.0))
            k += 1
        speeds.append(math.hypot(m.v[0], m.v[1]))
        assert math.atan2(m.v[1], m.v[0]) == pytest.approx(yaw, abs=1e-6)
    assert speeds == pytest.approx(a, abs=1e-9)


def test_ardupilot_vertical_uses_its_acceleration_limit() -> None:
    """Vertical S-curve: 1 m/s^2 limit, so 2 m/s of climb takes more than 2 s."""
    v1, v2, v4 = step_response("ardupilot", (1.0, 2.0, 4.0), axis=2)
    assert v1 < 1.0
    assert v2 < 1.9
    assert v4 == pytest.approx(2.0, abs=0.05)
    # PX4: vertical left to the embedded loop, identical to m100
    assert step_response("px4", (0.5, 1.0), axis=2) == step_response("m100", (0.5, 1.0), axis=2)


def test_scurve_respects_its_jerk_and_acceleration_limits() -> None:
    s = SCurveShaper(ARDUPILOT_HORIZONTAL, ARDUPILOT_HORIZONTAL)
    prev_a = 0.0
    max_a = max_j = 0.0
    for _ in range(3000):
        s.shape((5.0, 0.0, 0.0), DT_S, 2.5)
        max_a = max(max_a, abs(s.a[0]))
        max_j = max(max_j, abs(s.a[0] - prev_a) / DT_S)
        prev_a = s.a[0]
    assert max_a <= ARDUPILOT_HORIZONTAL.max_accel_mps2 + 1e-9
    assert max_j <= ARDUPILOT_HORIZONTAL.max_jerk_mps3 + 1e-6
    assert s.v[0] == pytest.approx(5.0, abs=1e-3)  # settles on the set-point
    assert scurve_accel_target(0.0, ARDUPILOT_HORIZONTAL) == 0.0
    # braking bound: sqrt(2 J e)
    e = 0.1
    assert scurve_accel_target(e, ARDUPILOT_HORIZONTAL) <= math.sqrt(
        2 * ARDUPILOT_HORIZONTAL.max_jerk_mps3 * e) + 1e-12


def test_m100_default_is_unshaped_and_parsing() -> None:
    assert MultirotorConfig().velocity_response is VelocityResponse.M100
    assert MultirotorConfig(velocity_response="PX4").velocity_response is VelocityResponse.PX4  # type: ignore[arg-type]
    cfg = load_sim_config(multirotor__velocity_response="ardupilot")
    assert cfg.multirotor.velocity_response is VelocityResponse.ARDUPILOT
    assert parse_velocity_response(VelocityResponse.PX4) is VelocityResponse.PX4


def test_unknown_response_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"multirotor\.velocity_response.*'betaflight'"):
        load_sim_config(multirotor__velocity_response="betaflight")
    with pytest.raises(ValueError, match=r"multirotor\.velocity_response.*'dji'"):
        MultirotorConfig(velocity_response="dji")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"multirotor\.velocity_response"):
        MultirotorConfig(velocity_response=3)  # type: ignore[arg-type]


@pytest.mark.parametrize("command", ["fly", "campaign"])
def test_cli_unknown_autopilot_response_names_the_option(
        command: str, capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--family", "outdoor", "--trials", "1"] if command == "campaign" else []
    assert main([command, *extra, "--autopilot-response", "inav", "--no-video"
                 if command == "fly" else "--json"]) == 2
    err = capsys.readouterr().err
    assert "--autopilot-response" in err and "inav" in err
