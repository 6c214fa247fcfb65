"""The mission with PX4's and ArduPilot's velocity responses, and with onboard compute latency."""

from __future__ import annotations

import numpy as np
import pytest

from deckland.eval.trial import Outcome, build_setup, run_trial, with_onboard_options
from deckland.sim.config import load_sim_config


@pytest.mark.parametrize("response", ["px4", "ardupilot"])
def test_slow_autopilot_lands_on_the_first_try(response: str) -> None:
    """Three seeds with each autopilot's slower velocity response: every one lands on its first
    try, within the limits, in a median of at most 6 s (issue 11's median target) and none
    over 7 s (ArduPilot's seed 1 takes 6.5-6.8 s: one trial alone sits at the bound)."""
    setup = build_setup(load_sim_config(multirotor__velocity_response=response))
    # the mission is given the preset's step figures (63 % rise time, settled gain)
    assert setup.mission.velocity_response_tau_s > 0.8
    times = []
    for seed in (1, 2, 3):
        run = run_trial(setup, seed=seed, duration_s=30.0)
        r = run.result
        assert r.outcome is Outcome.LANDED, r
        assert r.tries == 1
        assert r.time_to_land_s is not None and r.time_to_land_s <= 7.0
        times.append(r.time_to_land_s)
        assert r.touchdown_offset_m is not None and r.touchdown_offset_m < 0.55
        df = run.to_dataframe()
        cmd = df[["cmd_vx_mps", "cmd_vy_mps", "cmd_vz_mps"]].to_numpy()
        assert np.all(np.isfinite(cmd))
        assert np.all(
            np.hypot(cmd[:, 0], cmd[:, 1]) <= setup.sim.multirotor.max_horizontal_speed_mps)
    assert float(np.median(times)) <= 6.0


def test_fixed_compute_latency_is_deterministic_and_delays_detections() -> None:
    setup = with_onboard_options(build_setup(), compute_latency_s=0.1)
    a = run_trial(setup, seed=2, duration_s=20.0)
    b = run_trial(setup, seed=2, duration_s=20.0)
    assert a.result.summary() | {"wall_time_s": 0} == b.result.summary() | {"wall_time_s": 0}
    assert a.result.outcome is Outcome.LANDED, a.result
    df = a.to_dataframe()
    # a detection reaches the mission at least 0.1 s after its frame was exposed
    det_t = np.array([d.t_s for d in a.detections])
    assert det_t.size > 10
    assert np.all(np.diff(det_t) >= 0.1 - 1e-9)  # the busy detector skips frames
    servo = df[df["mission_state"] == "servo"]
    assert servo["mission_detected"].mean() < 0.4  # about one tick in four has a new result
