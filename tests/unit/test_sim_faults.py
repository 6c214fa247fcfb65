"""Fault injection: validation, sampling, each fault's effect on its sensor or actuator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.messages import CameraFrame, GimbalAngles, Odometry
from deckland.sim.faults import (
    CATALOG,
    START_DELAY_MAX_S,
    FaultAnchor,
    FaultInjector,
    FaultName,
    FaultSpec,
    FrameEffect,
    fault_names,
    sample_fault,
)

SIM0 = FaultAnchor.SIM_START


def injector(name: str, start: float = 1.0, duration: float | None = None, seed: int = 0,
             **params: float) -> FaultInjector:
    info = CATALOG[FaultName(name)]
    dur = info.duration_s[0] if duration is None else duration
    return FaultInjector(FaultSpec.make(name, start, dur, SIM0, **params),
                         np.random.default_rng(seed))


def odom(t: float = 0.0) -> Odometry:
    return Odometry(t, np.array([1.0, 2.0, 5.0]), np.array([4.0, 0.0, -0.5]), 0.01, 0.02, 3.1)


# --- validation -------------------------------------------------------------------------------

def test_unknown_fault_and_parameters_are_named() -> None:
    with pytest.raises(ValueError, match=r"unknown fault 'camera_melt' \(known: camera_freeze"):
        FaultSpec.make("camera_melt", 1.0, 1.0)
    with pytest.raises(ValueError, match="odom_position_jump: unknown parameter 'jump_ft'"):
        FaultSpec.make("odom_position_jump", 1.0, 2.0, jump_ft=3.0, direction_rad=0.0)
    with pytest.raises(ValueError, match="odom_position_jump: missing parameter 'direction_rad'"):
        FaultSpec.make("odom_position_jump", 1.0, 2.0, jump_m=3.0)
    with pytest.raises(ValueError, match=r"odom_position_jump: jump_m=7.0 outside \[1, 5\]"):
        FaultSpec.make("odom_position_jump", 1.0, 2.0, jump_m=7.0, direction_rad=0.0)
    with pytest.raises(ValueError, match=r"frame_drop_burst: duration_s=3.0 outside \[0.2, 2\]"):
        FaultSpec.make("frame_drop_burst", 1.0, 3.0)
    with pytest.raises(ValueError, match=r"wind_gust_burst: gust_mps=nan outside"):
        FaultSpec.make("wind_gust_burst", 1.0, 1.5, gust_mps=math.nan, direction_rad=0.0)
    with pytest.raises(ValueError, match="start_s=-1"):
        FaultSpec.make("gimbal_stuck", -1.0, 2.0)
    with pytest.raises(TypeError, match="gain must be a number"):
        FaultSpec.make("overexposed_frames", 1.0, 1.0, gain="bright")  # type: ignore[arg-type]


def test_the_issue_ranges_are_the_catalog_ranges() -> None:
    assert CATALOG[FaultName.FRAME_DROP_BURST].duration_s == (0.2, 2.0)
    assert CATALOG[FaultName.ODOM_POSITION_JUMP].params["jump_m"] == (1.0, 5.0)
    assert CATALOG[FaultName.COMMAND_LATENCY_SPIKE].params["extra_latency_s"] == (0.1, 0.5)
    assert CATALOG[FaultName.WIND_GUST_BURST].params["gust_mps"] == (5.0, 10.0)
    assert CATALOG[FaultName.WIND_GUST_BURST].duration_s == (1.0, 2.0)
    assert set(CATALOG) == set(FaultName) and len(fault_names()) == 18
    assert CATALOG[FaultName.ODOM_SLOW_DRIFT].detectability.value == "undetectable"


@pytest.mark.parametrize("name", fault_names())
def test_sampling_is_seeded_and_within_range(name: str) -> None:
    info = CATALOG[FaultName(name)]
    specs = [sample_fault(name, np.random.default_rng(k)) for k in range(60)]
    assert specs[3] == sample_fault(name, np.random.default_rng(3))
    for s in specs:
        assert s.name is FaultName(name) and s.anchor is FaultAnchor.DECK_IN_VIEW
        assert 0.0 <= s.start_s <= START_DELAY_MAX_S
        assert info.duration_s[0] <= s.duration_s <= info.duration_s[1]
        assert [k for k, _ in s.params] == list(info.params)
        for k, v in s.params:
            assert info.params[k][0] <= v <= info.params[k][1]
    if name == "compass_step":
        steps = np.array([s.param("step_rad") for s in specs])
        assert np.all(np.abs(steps) >= 0.1) and (steps > 0).any() and (steps < 0).any()
    assert len({s.start_s for s in specs}) == 60


# --- one fault, one effect --------------------------------------------------------------------

def test_window_and_anchor() -> None:
    inj = FaultInjector(FaultSpec.make("gimbal_stuck", 1.5, 2.0), np.random.default_rng(0))
    assert inj.needs_anchor and not inj.gimbal_stuck(10.0)
    inj.observe_deck_in_view(7.0, False)
    assert inj.needs_anchor
    inj.observe_deck_in_view(8.0, True)
    inj.observe_deck_in_view(9.0, True)  # the first sighting counts
    assert (inj.start_t_s, inj.end_t_s) == (9.5, 11.5)
    assert [inj.gimbal_stuck(t) for t in (9.49, 9.5, 11.49, 11.5)] == [False, True, True, False]
    none = FaultInjector(None, np.random.default_rng(0))
    o = odom()
    assert none.odometry(1.0, o) is o and not none.needs_anchor


def test_odometry_faults_shift_exactly_what_they_name() -> None:
    o = odom(2.0)
    jump = injector("odom_position_jump", 1.0, 2.0, jump_m=3.0, direction_rad=math.pi / 2)
    j = jump.odometry(2.0, o)
    np.testing.assert_allclose(j.position_w_m, [1.0, 5.0, 5.0], atol=1e-12)
    np.testing.assert_array_equal(j.velocity_w_mps, o.velocity_w_mps)
    assert jump.odometry(3.0, o) is o and jump.odometry(0.99, o) is o
    bias = injector("odom_velocity_bias", 1.0, 2.0, bias_mps=0.5, direction_rad=math.pi)
    np.testing.assert_allclose(bias.odometry(2.0, o).velocity_w_mps, [3.5, 0.0, -0.5], atol=1e-12)
    drift = injector("odom_slow_drift", 1.0, 10.0, drift_rate_mps=0.1, direction_rad=0.0)
    np.testing.assert_allclose(drift.odometry(5.0, o).position_w_m, [1.4, 2.0, 5.0], atol=1e-12)
    step = injector("compass_step", 1.0, 5.0, step_rad=0.3)
    y = step.odometry(2.0, o).yaw_rad
    assert y == pytest.approx(3.4 - 2 * math.pi)  # wrapped into [-pi, pi]
    drop = injector("odom_dropout", 1.0, 0.5)
    assert [drop.drops_odometry(t) for t in (0.9, 1.0, 1.49, 1.5)] == [False, True, True, False]


def test_laser_faults() -> None:
    r = np.array([4.8, 5.5, 5.6])
    stuck = injector("laser_stuck", 1.0, 2.0, stuck_value_m=7.0)
    assert stuck.lasers(1.0, r, 0.2)[0] == 4.8  # stuck at the onset's reading
    np.testing.assert_array_equal(stuck.lasers(2.0, np.array([1.0, 2.0, 3.0]), 0.2), [4.8, 2, 3])
    assert stuck.lasers(3.0, np.array([1.0, 2.0, 3.0]), 0.2)[0] == 1.0
    blind = injector("laser_stuck", 1.0, 2.0, stuck_value_m=7.0)
    assert blind.lasers(1.0, np.array([np.nan, 1.0, 1.0]), 0.2)[0] == 7.0  # no onset reading
    dead = injector("laser_dead", 1.0, 10.0)
    out = dead.lasers(5.0, r, 0.2)
    assert math.isnan(out[0]) and list(out[1:]) == [5.5, 5.6] and r[0] == 4.8
    spikes = injector("laser_spikes", 0.0, 2.0, spike_probability=0.4)
    reads = np.array([spikes.lasers(0.5, r, 0.2) for _ in range(2000)])
    hit = reads != r
    assert np.all((reads[hit] >= 0.2) & (reads[hit] <= 1.2))
    # binomial(6000, 0.4): 4 sigma = 152
    assert abs(int(hit.sum()) - 2400) < 152


def frame(seq: int, value: int) -> CameraFrame:
    return CameraFrame(np.full((4, 6), value, np.uint8), 0.1 * seq, GimbalAngles(), seq)


def test_camera_faults() -> None:
    freeze = injector("camera_freeze", 1.0, 1.0)
    assert freeze.frozen_frame(0.9, frame(9, 90)).seq == 9
    for k, t in ((10, 1.0), (11, 1.5)):
        f = freeze.frozen_frame(t, frame(k, 100 + k))
        assert freeze.frame_effect(t) is FrameEffect.FREEZE
        assert f.seq == k and f.t_s == pytest.approx(0.1 * k) and np.all(f.image == 90)
    assert np.all(freeze.frozen_frame(2.0, frame(20, 7)).image == 7)
    drop = injector("frame_drop_burst", 1.0, 0.5)
    assert [drop.frame_effect(t) for t in (0.9, 1.2, 1.6)] == [
        FrameEffect.NONE, FrameEffect.DROP, FrameEffect.NONE]
    for name, kw in (("black_frames", {"grey_level": 5.0}), ("overexposed_frames", {"gain": 4.0}),
                     ("moving_occluder", {"size_frac": 1.0, "darkness": 0.5,
                                          "direction_rad": 0.0}),
                     ("distractor_deck", {"along_m": 3.0, "lateral_m": 2.0})):
        inj = injector(name, 1.0, None, **kw)
        assert inj.frame_effect(1.1) is FrameEffect.PIXELS and inj.frame_effect(0.9) is (
            FrameEffect.NONE)
    jit = injector("frame_time_jitter", 0.0, 5.0, jitter_sigma_s=0.05)
    stamps = np.array([jit.frame_stamp(1.0) for _ in range(4000)]) - 1.0
    assert abs(stamps.mean()) < 4 * 0.05 / math.sqrt(4000)
    assert stamps.std() == pytest.approx(0.05, rel=0.05)
    assert jit.frame_stamp(6.0) == 6.0


def test_command_wind_and_gimbal_faults() -> None:
    lat = injector("command_latency_spike", 1.0, 1.0, extra_latency_s=0.3)
    assert [lat.extra_command_delay_s(t) for t in (0.5, 1.5, 2.5)] == [0.0, 0.3, 0.0]
    gust = injector("wind_gust_burst", 1.0, 1.5, gust_mps=6.0, direction_rad=math.pi / 2)
    np.testing.assert_allclose(gust.wind(1.2, (1.0, 0.0, 0.0)), (1.0, 6.0, 0.0), atol=1e-12)
    assert gust.wind(3.0, (1.0, 0.0, 0.0)) == (1.0, 0.0, 0.0)
    stuck = injector("gimbal_stuck", 1.0, 1.0)
    assert not stuck.gimbal_stuck(0.5) and stuck.gimbal_stuck(1.5)
