"""Fuzzed observations never give a non-finite or out-of-limit command (hypothesis).

The short run of CI; ``benchmarks/fuzz_mission.py`` runs the same strategies for >= 10,000
examples. The strategies live in ``tests/mission_fuzz_support.py``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deckland.messages import Observation, Odometry
from deckland.mission.controller import MissionController, MissionState
from mission_fuzz_support import (
    B_T_C_M,
    CAM,
    CONFIG,
    Case,
    FuzzTracker,
    cases,
    check,
    recordings,
    run_case,
)

RECORDINGS = recordings()


def test_the_recordings_visit_every_mission_state() -> None:
    seen = {s for rec in RECORDINGS for s in rec.states}
    assert seen == set(MissionState)


@settings(max_examples=300, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=cases(RECORDINGS, max_len=25))
def test_fuzzed_observations_give_finite_limited_commands(case: Case) -> None:
    rec = RECORDINGS[case.recording]
    for _, state, v, g in run_case(rec, case.snapshot, case.suffix):
        check(state, v, g)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(jumps=st.lists(st.floats(-50.0, 50.0), min_size=5, max_size=60))
def test_time_jumps_keep_the_mission_clock_monotonic(jumps: list[float]) -> None:
    mc = MissionController(CONFIG, CAM, B_T_C_M, FuzzTracker())
    t = 0.0
    last = mc.clock_s
    for j in jumps:
        t += j
        odom = Odometry(t, np.array([0.0, 0.0, 5.0]), np.zeros(3), 0.0, 0.0, 0.0)
        state, v, g = mc.update(Observation(t, odom, np.full(3, 4.9), t))
        check(state, v, g)
        assert last <= mc.clock_s <= last + CONFIG.max_dt_s + 1e-12
        last = mc.clock_s
