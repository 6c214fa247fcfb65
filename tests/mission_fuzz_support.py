"""Hostile observations for fuzzing ``MissionController`` (CI's property test and the deep fuzz).

Shared by ``tests/property/test_mission_fuzz.py`` (short run) and ``benchmarks/fuzz_mission.py``
(>= 10,000 examples). Only the controller's public API is used: the constructor (with an
injected tracker), ``update``, ``reset``, ``state`` and ``telemetry``.

The mission is brought into every state legitimately: a few whole missions are flown on the
kinematic world of ``tests/unit/test_mission_closed_loop.py`` (a clean landing, a noisy one,
and one whose deck detections vanish in servo on every pass, so that it aborts, retries and
ends FAILED), each tick's observation and tracker answer recorded; the controller is
deep-copied every few ticks of the replay (:class:`Recording`). A fuzz example picks a
snapshot and feeds it a hostile suffix: fully random ticks (NaN/inf, absurd magnitudes, missing
streams), or the recording's next ticks mutated (time going backwards or jumping, streams
dropped, contradictory sensors, absurd or failing detections, a mid-flight ``reset``).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

from deckland.camera import PinholeCamera
from deckland.messages import (
    CameraFrame,
    DeckDetection,
    GimbalAngles,
    GimbalCommand,
    Observation,
    Odometry,
    VelocityCommand,
)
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
    """None, a tracker exception, or a (type-valid) detection with absurd values."""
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
    """Returns (or raises) whatever the fuzzer set in :attr:`next`."""

    def __init__(self) -> None:
        self.next: DeckDetection | Exception | None = None

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        if isinstance(self.next, Exception):
            raise self.next
        return self.next

    def reset(self) -> None:
        pass


Tick = tuple[Any, Odometry | None, np.ndarray, Any, CameraFrame | None, GimbalAngles,
             DeckDetection | Exception | None]


@st.composite
def ticks(draw: st.DrawFn) -> Tick:
    """One fully random tick: ``(t, odometry, ranges, laser_t, frame, gimbal, detection)``."""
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


def violations(state: MissionState, v: VelocityCommand, g: GimbalCommand) -> list[str]:
    """What is wrong with one command (empty: finite and within the vehicle's limits)."""
    a = v.as_array()
    out = []
    if not np.all(np.isfinite(a)) or not math.isfinite(g.pitch_rad):
        out.append(f"non-finite command {a.tolist()} pitch {g.pitch_rad}")
        return out
    if math.hypot(a[0], a[1]) > LIMITS.max_horizontal_speed_mps + 1e-9:
        out.append(f"horizontal speed {math.hypot(a[0], a[1])} > "
                   f"{LIMITS.max_horizontal_speed_mps}")
    if abs(a[2]) > LIMITS.max_vertical_speed_mps + 1e-9:
        out.append(f"vertical speed {a[2]} beyond {LIMITS.max_vertical_speed_mps}")
    if abs(a[3]) > LIMITS.max_yaw_rate_radps + 1e-9:
        out.append(f"yaw rate {a[3]} beyond {LIMITS.max_yaw_rate_radps}")
    if not LIMITS.min_gimbal_pitch_rad <= g.pitch_rad <= LIMITS.max_gimbal_pitch_rad:
        out.append(f"gimbal pitch {g.pitch_rad} outside [{LIMITS.min_gimbal_pitch_rad}, "
                   f"{LIMITS.max_gimbal_pitch_rad}]")
    if v.motors_off and state is not MissionState.LANDED:
        out.append(f"motors off in state {state.value}")
    return out


def check(state: MissionState, v: VelocityCommand, g: GimbalCommand) -> None:
    """Assert one command is finite and within the vehicle's limits."""
    bad = violations(state, v, g)
    assert not bad, "; ".join(bad)


# --- recorded missions and their snapshots -----------------------------------------------------

class ReplayTracker:
    """Answers a recorded mission's frames with the recorded detections, or what it is told.

    While :attr:`override` is unset, a frame exposed at ``t_s`` gets the detection the
    recording's tracker gave for it (None for any other time stamp).
    """

    _UNSET: Any = object()

    def __init__(self, answers: dict[float, DeckDetection | None]) -> None:
        self.answers = answers
        self.override: DeckDetection | Exception | None = self._UNSET

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        o = self.override
        if o is self._UNSET:
            return self.answers.get(t_s)
        if isinstance(o, Exception):
            raise o
        return o  # type: ignore[no-any-return]

    def reset(self) -> None:
        pass


@dataclass
class Recording:
    """One whole mission flown on the kinematic world, replayable from any snapshot.

    Attributes:
        name: What was flown.
        observations: Every tick's observation.
        states: The mission's state after every tick.
        tracker: The replay tracker the snapshots share.
        snapshots: ``(tick index, controller before that tick)`` every ``stride`` ticks.
    """

    name: str
    observations: list[Observation]
    states: list[MissionState]
    tracker: ReplayTracker
    snapshots: list[tuple[int, MissionController]] = field(default_factory=list)

    def controller_at(self, i: int) -> tuple[int, MissionController]:
        """A fresh copy of snapshot ``i``: ``(tick index, controller)``."""
        k, mc = self.snapshots[i]
        return k, copy.deepcopy(mc, memo={id(self.tracker): self.tracker})


class _BlindInServo:
    """Wraps the geometric tracker: no detection once the mission has been in SERVO 0.3 s
    (``low``: once it is in SERVO below 1.2 m above the deck)."""

    def __init__(self, inner: Any, clock: list[float], low: bool = False) -> None:
        self.inner = inner
        self.mc: MissionController | None = None
        self.clock = clock
        self.low = low
        self.servo_since: float | None = None

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        mc = self.mc
        if self.low:
            tel = mc.telemetry if mc is not None else None
            if (mc is not None and mc.state is MissionState.SERVO and tel is not None
                    and tel.height_above_deck_m < 1.2):
                return None
        elif mc is not None and mc.state is MissionState.SERVO:
            if self.servo_since is None:
                self.servo_since = self.clock[0]
            if self.clock[0] - self.servo_since > 0.3:
                return None
        else:
            self.servo_since = None
        det: DeckDetection | None = self.inner.update(image, t_s)
        return det

    def reset(self) -> None:
        self.inner.reset()


def _kinematic() -> Any:
    here = Path(__file__).resolve().parent / "unit"
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    import test_mission_closed_loop as kin

    return kin


def record_mission(name: str, stride: int = 3, t_max_s: float = 150.0) -> Recording:
    """Fly one mission on the kinematic world and record it.

    ``clean`` (exact detections), ``noisy`` (the simulator's sensor imperfections), ``blind``:
    deck detections vanish 0.3 s into SERVO on every pass and the truck comes back 25 m up the
    road after each abort, so the mission aborts, retries from the hover point (not following
    the deck: ``abort_follow_deck`` off) and ends FAILED; ``blind_low``: they vanish in SERVO
    below 1.2 m above the deck (the blind final).
    """
    config = replace(CONFIG, abort_follow_deck=False) if name == "blind" else CONFIG
    kin = _kinematic()
    world = kin.KinematicWorld() if name == "clean" else kin.NoisyWorld(seed=7)
    clock = [0.0]
    geo = kin.GeometricTracker(world)
    answers: dict[float, DeckDetection | None] = {}
    tracker: Any = (_BlindInServo(geo, clock, low=name == "blind_low")
                    if name.startswith("blind") else geo)

    class _Recorder:
        def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
            det: DeckDetection | None = tracker.update(image, t_s)
            answers[t_s] = det
            return det

        def reset(self) -> None:
            tracker.reset()

    mc = MissionController(config, CAM, B_T_C_M, _Recorder())
    if isinstance(tracker, _BlindInServo):
        tracker.mc = mc
    observations: list[Observation] = []
    states: list[MissionState] = []
    prev = mc.state
    while world.t_s < t_max_s:
        # A new picture every frame: a repeated one is a frozen camera to the mission.
        image = np.full((2, 2), len(observations) % 251, np.uint8)
        clock[0] = world.t_s
        odom, ranges = world.observe()
        t_exp, pitch = (world.exposure() if isinstance(world, kin.NoisyWorld)
                        else (world.t_s, world.gimbal_pitch_rad))
        obs = Observation(world.t_s, odom, ranges, world.t_s,
                          CameraFrame(image, t_exp, GimbalAngles(0.0, pitch, 0.0)),
                          GimbalAngles(0.0, world.gimbal_pitch_rad, 0.0))
        state, v, g = mc.update(obs)
        observations.append(obs)
        states.append(state)
        if name == "blind" and prev is MissionState.ABORT and state is not MissionState.ABORT:
            world.truck_x0_m = -25.0 - world.truck_speed_mps * world.t_s  # the next pass
        prev = state
        world.step(v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps, g.pitch_rad, v.motors_off)
        if state.terminal and len(states) > 1 and states[-2].terminal:
            break
    replay = ReplayTracker(answers)
    rec = Recording(name, observations, states, replay)
    mc2 = MissionController(config, CAM, B_T_C_M, replay)
    for i, obs in enumerate(observations):
        if i % stride == 0:
            rec.snapshots.append((i, copy.deepcopy(mc2, memo={id(replay): replay})))
        state, _, _ = mc2.update(obs)
        assert state is states[i], f"{name}: the replay diverged at tick {i}"
    return rec


def recordings() -> list[Recording]:
    """The four recorded missions (about 3 s of CPU to build)."""
    return [record_mission(n) for n in ("clean", "noisy", "blind", "blind_low")]


# --- hostile suffixes of a recording -----------------------------------------------------------

#: Mutations of a recorded tick.
MUTATIONS = (
    "replay", "time_back", "time_jump", "time_nan", "odom_none", "odom_nan", "odom_absurd",
    "odom_stale", "laser_nan", "laser_zero", "laser_absurd", "laser_shape", "frame_none",
    "frame_time", "gimbal_nan", "det_absurd", "det_none", "det_raise", "contradict_low",
    "contradict_high", "random", "reset",
)


@dataclass(frozen=True)
class Step:
    """One hostile tick: a mutation of the recording's next tick, with its random values."""

    mutation: str
    value: float = 0.0
    tick: Tick | None = None  # for "random"
    detection: DeckDetection | Exception | None = None  # for "det_absurd"


@st.composite
def steps(draw: st.DrawFn) -> Step:
    """One hostile tick."""
    m = draw(st.sampled_from(MUTATIONS))
    if m == "random":
        return Step(m, tick=draw(ticks()))
    if m == "det_absurd":
        return Step(m, detection=draw(detections()))
    return Step(m, draw(st.one_of(st.floats(-1e3, 1e3), weird)))


def mutate(obs: Observation, s: Step) -> tuple[Observation, Any]:
    """The observation a hostile step delivers and the tracker override (``_UNSET``: replay)."""
    unset = ReplayTracker._UNSET
    v = s.value
    fin = v if math.isfinite(v) else 1.0
    o = obs.odometry
    m = s.mutation
    if m == "time_back":
        return replace(obs, t_s=obs.t_s - abs(fin) - 1e-3), unset
    if m == "time_jump":
        return replace(obs, t_s=obs.t_s + abs(fin) + 0.2), unset
    if m == "time_nan":
        return replace(obs, t_s=v if not math.isfinite(v) else math.nan), unset
    if m == "odom_none":
        return replace(obs, odometry=None), unset
    if m == "odom_nan" and o is not None:
        p = np.array(o.position_w_m, dtype=float)
        p[int(abs(fin)) % 3] = math.nan
        return replace(obs, odometry=replace(o, position_w_m=p, yaw_rad=v)), unset
    if m == "odom_absurd" and o is not None:
        return replace(obs, odometry=replace(
            o, position_w_m=np.asarray(o.position_w_m) + fin * 1e3,
            velocity_w_mps=np.full(3, fin * 10.0), roll_rad=fin, pitch_rad=-fin)), unset
    if m == "odom_stale" and o is not None:
        return replace(obs, odometry=replace(o, t_s=o.t_s - abs(fin) - 5.0)), unset
    if m == "laser_nan":
        return replace(obs, laser_ranges_m=np.full(3, v)), unset
    if m == "laser_zero":
        return replace(obs, laser_ranges_m=np.zeros(3)), unset
    if m == "laser_absurd":
        return replace(obs, laser_ranges_m=np.array([fin * 1e6, -fin, 1e-12])), unset
    if m == "laser_shape":
        return replace(obs, laser_ranges_m=np.full(int(abs(fin)) % 5 + 4, 1.0)), unset
    if m == "frame_none":
        return replace(obs, frame=None), unset
    if m == "frame_time" and obs.frame is not None:
        return replace(obs, frame=replace(obs.frame, t_s=obs.frame.t_s + v)), unset
    if m == "gimbal_nan":
        g = GimbalAngles(v, math.nan, -v)
        frame = None if obs.frame is None else replace(obs.frame, gimbal=g)
        return replace(obs, gimbal=g, frame=frame), unset
    if m == "det_absurd":
        return obs, s.detection
    if m == "det_none":
        return obs, None
    if m == "det_raise":
        return obs, RuntimeError("tracker fault")
    if m == "contradict_low" and o is not None:  # the lasers say touchdown, odometry says high
        return replace(obs, laser_ranges_m=np.full(3, 0.25),
                       odometry=replace(o, position_w_m=np.asarray(o.position_w_m)
                                        + np.array([0.0, 0.0, 8.0]))), unset
    if m == "contradict_high" and o is not None:  # the lasers see nothing below a low UAV
        return replace(obs, laser_ranges_m=np.full(3, 30.0),
                       odometry=replace(o, position_w_m=np.asarray(o.position_w_m)
                                        * np.array([1.0, 1.0, 0.0]))), unset
    return obs, unset


def run_case(rec: Recording, snapshot: int, suffix: list[Step]
             ) -> Iterator[tuple[MissionState, MissionState, VelocityCommand, GimbalCommand]]:
    """Drive snapshot ``snapshot`` of ``rec`` through ``suffix``.

    Yields ``(state before, state after, velocity command, gimbal command)`` per tick.
    """
    k, mc = rec.controller_at(snapshot)
    n = len(rec.observations)
    tr = rec.tracker
    for i, s in enumerate(suffix):
        obs = rec.observations[min(k + i, n - 1)]
        before = mc.state
        if s.mutation == "reset":
            mc.reset()
        if s.mutation == "random" and s.tick is not None:
            t, odom, ranges, laser_t, frame, gimbal, det = s.tick
            obs = Observation(t, odom, ranges, laser_t, frame, gimbal)
            tr.override = det
        else:
            obs, tr.override = mutate(obs, s)
        try:
            state, v, g = mc.update(obs)
        finally:
            tr.override = ReplayTracker._UNSET
        tel = mc.telemetry
        assert tel is not None and tel.state is state, "telemetry disagrees with the state"
        yield before, state, v, g


@dataclass(frozen=True)
class Case:
    """One fuzz example: a recording, one of its snapshots and a hostile suffix."""

    recording: int
    snapshot: int
    suffix: list[Step]


def snapshot_index(recs: list[Recording]) -> dict[MissionState, list[tuple[int, int]]]:
    """``(recording, snapshot)`` pairs by the mission state at the snapshot's tick."""
    out: dict[MissionState, list[tuple[int, int]]] = {}
    for r, rec in enumerate(recs):
        for j, (_, mc) in enumerate(rec.snapshots):
            out.setdefault(mc.state, []).append((r, j))
    return out


def cases(recs: list[Recording], max_len: int = 40, min_len: int = 1
          ) -> st.SearchStrategy[Case]:
    """Examples spread evenly over the mission states the recordings pass through."""
    index = snapshot_index(recs)
    states = sorted(index, key=lambda s: s.value)

    @st.composite
    def case(draw: st.DrawFn) -> Case:
        state = draw(st.sampled_from(states))
        r, j = draw(st.sampled_from(index[state]))
        return Case(r, j, draw(st.lists(steps(), min_size=min_len, max_size=max_len)))

    return case()
