"""Fuzzed observations never give a non-finite or out-of-limit command (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deckland.camera import PinholeCamera
from deckland.messages import CameraFrame, DeckDetection, GimbalAngles, Observation, Odometry
from deckland.mission.config import MissionConfig
from deckland.mission.controller import MissionController, MissionState

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])
CONFIG = MissionConfig()
LIMITS = CONFIG.vehicle_limits()

weird = st.one_of(
    st.floats(-100.0, 100.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300, -1e300]),
)
sane = st.floats(-20.0, 20.0)
maybe = st.one_of(sane, weird)


@st.composite
def detections(draw: st.DrawFn) -> DeckDetection | Exception | None:
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return None
    if kind == 1:
        return RuntimeError("tracker fault")
    c = np.array([draw(st.floats(-2000, 2000)), draw(st.floats(-2000, 2000))])
    ax = np.array([draw(st.floats(0.5, 3000)), draw(st.floats(0.5, 3000))])
    if kind == 2:  # degenerate ellipse axes
        ax = np.array([draw(st.floats(1e-9, 1.0)), 0.0 + draw(st.floats(1e-9, 1.0))])
    feats = c + np.array([[0, 0], [-1, -1], [1, -1], [1, 1], [-1, 1]]) * ax / 2
    g = None if draw(st.booleans()) else GimbalAngles(0.0, draw(maybe), 0.0)
    return DeckDetection(draw(maybe) if kind == 3 else 0.0, c, ax, draw(st.floats(-720, 720)),
                         draw(st.floats(0, 1)), feats, g)


class FuzzTracker:
    def __init__(self) -> None:
        self.next: DeckDetection | Exception | None = None

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        if isinstance(self.next, Exception):
            raise self.next
        return self.next

    def reset(self) -> None:
        pass


@st.composite
def ticks(draw: st.DrawFn):
    odom = None
    if draw(st.integers(0, 3)) > 0:
        odom = Odometry(draw(maybe), np.array([draw(maybe), draw(maybe), draw(maybe)]),
                        np.array([draw(maybe), draw(maybe), draw(maybe)]),
                        draw(maybe), draw(maybe), draw(maybe))
    ranges = np.array([draw(maybe), draw(maybe), draw(maybe)])
    frame = None
    if draw(st.booleans()):
        frame = CameraFrame(np.zeros((2, 2), np.uint8), draw(maybe),
                            GimbalAngles(draw(maybe), draw(maybe), draw(maybe)))
    return (draw(maybe), odom, ranges, draw(maybe), frame,
            GimbalAngles(0.0, draw(maybe), 0.0), draw(detections()))


def check(state: MissionState, v, g) -> None:
    a = v.as_array()
    assert np.all(np.isfinite(a))
    assert math.hypot(a[0], a[1]) <= LIMITS.max_horizontal_speed_mps + 1e-9
    assert abs(a[2]) <= LIMITS.max_vertical_speed_mps + 1e-9
    assert abs(a[3]) <= LIMITS.max_yaw_rate_radps + 1e-9
    assert math.isfinite(g.pitch_rad)
    assert LIMITS.min_gimbal_pitch_rad <= g.pitch_rad <= LIMITS.max_gimbal_pitch_rad
    assert not v.motors_off or state is MissionState.LANDED


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(start=st.sampled_from(list(MissionState)), seq=st.lists(ticks(), min_size=1, max_size=25))
def test_fuzzed_observations_give_finite_limited_commands(start: MissionState, seq) -> None:
    tracker = FuzzTracker()
    mc = MissionController(CONFIG, CAM, B_T_C_M, tracker)
    mc._enter(start, 0.0)  # start anywhere in the state machine (test-only shortcut)
    for t, odom, ranges, laser_t, frame, gimbal, det in seq:
        tracker.next = det
        state, v, g = mc.update(Observation(t, odom, ranges, laser_t, frame, gimbal))
        check(state, v, g)
        tm = mc.telemetry
        assert tm is not None and tm.state is state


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
