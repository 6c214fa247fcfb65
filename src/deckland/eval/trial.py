"""One trial: a scenario wired to the simulator and a landing method (the composition root).

This is where the simulator's static knowledge (camera calibration, mount, track map, deck size,
vehicle limits) becomes the mission's configuration, and where the truth recorded by the
simulator becomes the trial's metrics. The mission itself never sees the simulator.

Set-up of every trial (MBZIRC 2017 Challenge 1 as flown by Keipour et al.): the hover point is
on the track map ``hover_after_straight_start_m`` into the long straight of the figure 8, the UAV
starts ``start_offset_m`` from it at the hover height, and the truck starts far enough up the
road to reach the hover point ``lead_time_s`` after take-off.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from deckland.messages import Command, DeckDetection, Observation
from deckland.mission.config import MissionConfig
from deckland.mission.controller import (
    DeckTrackerLike,
    MissionController,
    MissionPilot,
    MissionState,
)
from deckland.mission.onboard import ComputeLatencyTracker, ComputeModel
from deckland.mission.recording import RecordingTracker
from deckland.sim.config import SimConfig, load_sim_config
from deckland.sim.contact import ContactOutcome
from deckland.sim.faults import CATALOG, FaultSpec
from deckland.sim.knowledge import road_map_points, static_knowledge
from deckland.sim.runner import SimResult, run_simulation
from deckland.sim.stages import Stage, StageTimer
from deckland.sim.world import SegmentKind, Track
from deckland.vision import DeckTracker

if TYPE_CHECKING:  # imported where a log is made: a trial alone does not need pandas
    import pandas as pd


class Method(Enum):
    """Landing method flown in a trial."""

    IBVS = "ibvs"  # the paper's image-based visual servoing
    PBVS = "pbvs"  # position-based follow-then-descend baseline (deckland.baselines.pbvs)


class Outcome(Enum):
    """How a trial ended (the ``outcome`` column and ``--json`` key)."""

    LANDED = "landed"
    ABORTED = "aborted"
    CRASHED = "crashed"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class TrialSetup:
    """A scenario ready to fly: the simulator's config and the mission's.

    Attributes:
        sim: Simulator configuration (truth side).
        mission: Mission configuration (what the UAV knows before take-off).
        hover_s_m: Arc length of the hover point on the track, metres.
        compute: Onboard compute-time model of the detector (none by default).
        fault: A fault the simulator injects in its sensors and actuators (none by default).
    """

    sim: SimConfig
    mission: MissionConfig
    hover_s_m: float
    compute: ComputeModel = field(default_factory=ComputeModel)
    fault: FaultSpec | None = None


@dataclass(frozen=True)
class FaultRecord:
    """What an injected fault did in one trial (the ``fault_*`` columns).

    Attributes:
        name: Fault name.
        params: ``key=value`` parameters (units in the keys).
        delay_s: Start after the deck first came into view, seconds.
        duration_s: Duration, seconds.
        start_s: Simulated start, seconds (None: never started, the deck never came into view).
        end_s: Scheduled simulated end, seconds (may lie after the end of the trial).
        injected: Whether the fault started before the trial ended.
        state_at_start: Mission state at the first tick at or after the start ('none' if none).
        state_at_end: Mission state at the first tick at or after the end, or at the last tick
            if the trial ended first ('none' if the fault never started).
        detectability: Whether the mission can notice it (see :class:`Detectability`).
    """

    name: str
    params: str
    delay_s: float
    duration_s: float
    start_s: float | None
    end_s: float | None
    injected: bool
    state_at_start: str
    state_at_end: str
    detectability: str

    def as_row(self) -> dict[str, Any]:
        """Flat ``fault_*`` columns."""
        return {f"fault_{k}": v for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class TrialResult:
    """The metrics of one trial (truth-based: computed here, never by the mission).

    Attributes:
        outcome: How the trial ended.
        time_to_land_s: From the mission's first deck detection to touchdown, seconds.
        touchdown_offset_m: Horizontal distance UAV centre to deck centre at touchdown, metres.
        touchdown_rel_speed_mps: UAV speed relative to the deck at touchdown, m/s.
        first_detection_t_s: Time of the first deck detection, seconds.
        trigger_t_s: Time the vehicle-passing trigger fired, seconds.
        tries: Landing attempts started.
        sim_time_s: Simulated time, seconds.
        wall_time_s: Wall-clock time of the run, seconds.
        seed: Trial seed.
        truck_speed_mps: Nominal vehicle speed, m/s.
        crash_cause: Simulator's crash cause (``none`` unless crashed).
        mission_state: Mission state at the end.
        touchdown_dx_m: Touchdown point along the deck's forward axis from its centre, metres.
        touchdown_dy_m: Touchdown point along the deck's left axis from its centre, metres.
        attempt_time_to_land_s: From the start (trigger) of the attempt that landed to
            touchdown, seconds; equals about ``time_to_land_s`` when the first attempt lands.
        touchdown_vz_mps: Vertical speed relative to the deck at touchdown (positive down), m/s.
        touchdown_slip_mps: Horizontal speed relative to the deck at touchdown, m/s.
        abort_reasons: Why each attempt was aborted, in order (``AbortReason`` values joined
            by commas; empty without an abort).
    """

    outcome: Outcome
    time_to_land_s: float | None
    touchdown_offset_m: float | None
    touchdown_rel_speed_mps: float | None
    first_detection_t_s: float | None
    trigger_t_s: float | None
    tries: int
    sim_time_s: float
    wall_time_s: float
    seed: int
    truck_speed_mps: float
    crash_cause: str
    mission_state: str
    touchdown_dx_m: float | None = None
    touchdown_dy_m: float | None = None
    attempt_time_to_land_s: float | None = None
    touchdown_vz_mps: float | None = None
    touchdown_slip_mps: float | None = None
    fault: FaultRecord | None = None
    abort_reasons: str = ""

    def summary(self) -> dict[str, Any]:
        """The ``deckland fly --json`` object (keys fixed by issue 5).

        With an injected fault the ``fault_*`` columns of :class:`FaultRecord` are added.
        """
        out = {
            "outcome": self.outcome.value,
            "time_to_land_s": self.time_to_land_s,
            "touchdown_offset_m": self.touchdown_offset_m,
            "touchdown_rel_speed_mps": self.touchdown_rel_speed_mps,
            "first_detection_t_s": self.first_detection_t_s,
            "tries": self.tries,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "seed": self.seed,
            "truck_speed_mps": self.truck_speed_mps,
        }
        if self.fault is not None:
            out.update(self.fault.as_row())
        return out

    def as_row(self) -> dict[str, Any]:
        """One flat row for a campaign's results table (None becomes NaN)."""
        row = self.summary()
        row["trigger_t_s"] = self.trigger_t_s
        row["crash_cause"] = self.crash_cause
        row["mission_state"] = self.mission_state
        row["touchdown_dx_m"] = self.touchdown_dx_m
        row["touchdown_dy_m"] = self.touchdown_dy_m
        row["touchdown_vz_mps"] = self.touchdown_vz_mps
        row["touchdown_slip_mps"] = self.touchdown_slip_mps
        row["attempt_time_to_land_s"] = self.attempt_time_to_land_s
        row["abort_reasons"] = self.abort_reasons
        if self.fault is not None:
            row.update(self.fault.as_row())
        return {k: (math.nan if v is None else v) for k, v in row.items()}


#: Mission settings on an endless road (the highway, issue 11): the intercept guidance with a
#: moving start (facing the traffic, the camera 45 deg down watching the vehicle approach,
#: the detector on every frame), a longer catch-up.
ENDLESS_ROAD_MISSION: dict[str, Any] = {
    "intercept_guidance": True,
    "face_traffic": True,
    "wait_gimbal_pitch_rad": math.radians(30.0),
    "hover_height_m": 7.0,
    "idle_detection_stride": 1,
    "catch_up_timeout_s": 10.0,
    "approach_detection": True,
    "estimator_position_sigma_m": 0.4,
    "estimator_accel_sigma_mps2": 2.5,
    # traffic accelerates and brakes at +-0.5 m/s^2 for seconds: the deck's filter estimates
    # the acceleration (a constant-velocity one lags by ~0.3 m/s, and its blind prediction
    # drifts off the deck by a t^2 / 2 more)
    "estimator_jerk_sigma_mps3": 2.0,
    "velocity_trim_gain_per_s": 1.0,
    # the servo's integral action on the offset from the deck: at 30-60 km/h the residual
    # compass bias (a degree or two) rotates the feed-forward by 0.2-0.5 m/s sideways, which the
    # proportional IBVS alone holds as a steady 0.3-0.5 m offset (the blind final declines it)
    "offset_trim_gain_per_s2": 1.0,
    # at highway speed the deck's velocity turns with the road's curves and changes with the
    # traffic while it is unseen: a larger drift margin before a blind touchdown (0.25 m/s let
    # 2 of 20 landings at 50 km/h end on the deck's edge; 0.5 turns them into safe aborts)
    "blind_drift_mps": 0.5,
    # ... and at least the deck filter's velocity sigma (an accelerating vehicle's velocity is
    # known to a metre per second: no blind descent on it)
    "blind_drift_sigma_factor": 1.0,
    # ... and not while the UAV still swings across the deck (2 of 30 family trials committed
    # at 0.6-0.7 m/s sideways relative to the deck, and landed on its edge)
    "blind_max_relative_speed_mps": 0.4,
    # the vehicle never comes back to the hover point: an abort climbs with the deck and
    # re-acquires it
    "abort_follow_deck": True,
    # low and centred, keep descending: the servo's own descent slows near the landing pose
    # and at highway speed the deck drifts out of view before the lidar's landing height
    "servo_final_descent_mps": 1.0,
    # a ring that leaves the frame (below about 1 m) is fitted to its inner arcs only: its
    # centre drifts; its detections count with three times the filter's position sigma
    "cut_ring_sigma_scale": 3.0,
}


def long_straight_start_s(track: Track) -> float:
    """Arc length where the longest straight of the track begins, metres."""
    best = max(
        (seg for seg in track.segments if seg.kind is SegmentKind.STRAIGHT),
        key=lambda seg: seg.length_m,
    )
    return float(best.s0_m)


def build_setup(
    sim: SimConfig | None = None,
    mission: MissionConfig | None = None,
    *,
    hover_after_straight_start_m: float = 2.0,
    start_offset_m: tuple[float, float] = (-3.0, 2.0),
    lead_time_s: float = 9.0,
    speed_prior: bool | None = None,
) -> TrialSetup:
    """Compose a trial from a simulator config and base mission parameters.

    Args:
        sim: Simulator configuration; default :func:`load_sim_config` defaults.
        mission: Base mission parameters; map, deck, camera-dependent and vehicle fields are
            overwritten from the simulator's *static knowledge* (map and calibration).
        hover_after_straight_start_m: Hover point distance into the long straight, metres.
        start_offset_m: UAV start relative to the hover point (along, left of the road), metres.
        lead_time_s: Time from take-off until the truck reaches the hover point, seconds.
        speed_prior: Whether the mission is told the vehicle's nominal speed (the paper's
            known-speed assumption); None: told on a closed track (the figure 8), not on an
            endless road (the highway), where the mission measures it. On an endless road the
            mission also flies the intercept guidance (:data:`ENDLESS_ROAD_MISSION`).

    Returns:
        The set-up, with the truck's start and the UAV's initial pose written into ``sim``.
    """
    sim = sim if sim is not None else load_sim_config()
    base = mission if mission is not None else MissionConfig()
    know = static_knowledge(sim)
    track = know.track
    hover_s = (long_straight_start_s(track) + hover_after_straight_start_m) % track.length_m
    truck_start = hover_s - sim.truck.speed_mps * lead_time_s
    if track.closed:
        truck_start %= track.length_m
    else:  # an endless road: hover as many periods down the road as the truck needs
        periods = max(0, math.ceil(-truck_start / track.length_m))
        hover_s += periods * track.length_m
        truck_start += periods * track.length_m
    hover_xy, heading = track.point_at(hover_s)
    d = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-d[1], d[0]])
    start_xy = hover_xy + start_offset_m[0] * d + start_offset_m[1] * n
    sim = dataclasses.replace(
        sim,
        truck=dataclasses.replace(sim.truck, start_s_m=float(truck_start)),
        multirotor=dataclasses.replace(
            sim.multirotor,
            initial_position_w_m=(float(start_xy[0]), float(start_xy[1]), base.hover_height_m),
            initial_yaw_rad=float(heading),
        ),
    )
    ground_z = 0.0
    mission_cfg = dataclasses.replace(
        base,
        hover_point_w_m=(float(hover_xy[0]), float(hover_xy[1])),
        road_direction_rad=float(heading),
        road_map_w_m=road_map_points(track) if base.use_road_map else (),
        road_map_closed=track.closed,
        ground_height_w_m=ground_z,
        deck_height_m=know.deck.height_m,
        deck_circle_diameter_m=know.deck.circle_outer_diameter_m,
        laser_tilt_rad=know.laser_tilt_rad,
        laser_mount_z_m=float(know.b_t_l_m[2]),
        truck_speed_prior_mps=sim.truck.speed_mps,
        use_speed_prior=(base.use_speed_prior and track.closed) if speed_prior is None
        else bool(speed_prior),

        max_horizontal_speed_mps=know.max_horizontal_speed_mps,
        max_vertical_speed_mps=know.max_vertical_speed_mps,
        max_yaw_rate_radps=know.max_yaw_rate_radps,
        velocity_response_tau_s=know.velocity_response_tau_s,
        velocity_response_gain=know.velocity_response_gain,
    )
    if not track.closed:
        mission_cfg = dataclasses.replace(mission_cfg, **ENDLESS_ROAD_MISSION)
    return TrialSetup(sim=sim, mission=mission_cfg, hover_s_m=float(hover_s))


def with_onboard_options(
    setup: TrialSetup,
    compute_latency_s: float = 0.0,
    compute_slowdown: float | None = None,
    compensate_latency: bool = True,
) -> TrialSetup:
    """``setup`` with an onboard compute-time model and the latency compensation switched.

    Raises:
        ValueError: On a negative latency, a slowdown below 1, or both given (the message
            names the option).
    """
    compute = ComputeModel(compute_latency_s, compute_slowdown)
    if compute == setup.compute and compensate_latency == setup.mission.compensate_latency:
        return setup
    mission = dataclasses.replace(setup.mission, compensate_latency=compensate_latency)
    return dataclasses.replace(setup, mission=mission, compute=compute)


class TimedRecordingTracker(RecordingTracker):
    """:class:`RecordingTracker` whose time can be charged to the profiling stages.

    Attributes:
        timer: If set, the tracker's time is charged to ``Stage.DETECT`` and the mission's time
            before it to ``Stage.MISSION`` (see :mod:`deckland.sim.stages`).
    """

    def __init__(self, inner: DeckTrackerLike) -> None:
        super().__init__(inner)
        self.timer: StageTimer | None = None

    def before_update(self) -> None:
        """Charge the time since the last lap to the mission."""
        if self.timer is not None:
            self.timer.lap(Stage.MISSION)

    def after_update(self) -> None:
        """Charge the tracker's time to detection."""
        if self.timer is not None:
            self.timer.lap(Stage.DETECT)


class RecordingPilot(MissionPilot):
    """:class:`MissionPilot` that also logs the mission's telemetry every tick."""

    def __init__(self, mission: MissionController) -> None:
        super().__init__(mission)
        self.records: list[dict[str, Any]] = []
        self.timer: StageTimer | None = None

    def update(self, observation: Observation) -> Command:
        """One control tick; the mission's telemetry is appended to :attr:`records`."""
        cmd = super().update(observation)
        tm = self.timer
        if tm is not None:
            tm.lap(Stage.MISSION)
        tel = self.mission.telemetry
        if tel is not None:
            self.records.append(tel.as_record())
        if tm is not None:
            tm.lap(Stage.LOGGING)
        return cmd


@dataclass
class TrialRun:
    """Everything one trial produced: metrics, the simulator's records, the mission's log."""

    result: TrialResult
    sim: SimResult
    mission_log: list[dict[str, Any]]
    detections: list[DeckDetection]
    setup: TrialSetup

    def to_dataframe(self) -> pd.DataFrame:
        """Per control tick: truth, observations and commands beside the mission's telemetry.

        With an injected fault, ``fault_active`` marks the ticks inside its window.
        """
        import pandas as pd

        df = self.sim.to_dataframe()
        if self.mission_log and len(self.mission_log) == len(df):
            df = pd.concat([df, pd.DataFrame(self.mission_log)], axis=1)
        if self.sim.fault is not None:
            t = df["t_s"].to_numpy(dtype=float)
            df["fault_active"] = (t >= self.sim.fault_start_s) & (t < self.sim.fault_end_s)
        return df


#: Simulated time added after the truck's second pass of the hover point, seconds.
RETRY_MARGIN_S = 20.0


def default_duration_s(setup: TrialSetup, lead_time_s: float = 9.0) -> float:
    """A time limit that leaves room for one retry: the truck's next lap plus a margin.

    An abort sends the UAV back to the hover point, where it waits for the vehicle's next pass;
    a shorter limit would call every first-attempt abort a timeout.
    """
    track = static_knowledge(setup.sim).track
    speed = max(setup.sim.truck.speed_mps, 0.5)
    return lead_time_s + track.length_m / speed + RETRY_MARGIN_S


def make_mission(
    setup: TrialSetup, method: Method
) -> tuple[MissionController, TimedRecordingTracker]:
    """The landing controller for ``method`` with a recording deck tracker."""
    know = static_knowledge(setup.sim)
    inner: DeckTrackerLike = DeckTracker()
    if setup.compute.active:
        inner = ComputeLatencyTracker(inner, setup.compute)
    tracker = TimedRecordingTracker(inner)
    if method is Method.IBVS:
        return MissionController(setup.mission, know.camera, know.b_t_c_m, tracker), tracker
    if method is Method.PBVS:
        from deckland.baselines.pbvs import PbvsMissionController

        # the baseline's pose-based final approach leans on every close detection: de-weighting
        # the cut rings (IBVS: 0 crashes in 80 highway trials) gave it 8 crashes in 20 at
        # 50 km/h, against 4 without
        cfg = dataclasses.replace(setup.mission, cut_ring_sigma_scale=1.0)
        return PbvsMissionController(cfg, know.camera, know.b_t_c_m, tracker), tracker
    raise ValueError(f"method: unknown landing method {method!r}")


def _outcome(sim: SimResult, state: MissionState) -> Outcome:
    if sim.outcome is ContactOutcome.LANDED:
        return Outcome.LANDED
    if sim.outcome in (ContactOutcome.CRASHED, ContactOutcome.LANDED_OFF_DECK):
        return Outcome.CRASHED
    if state is MissionState.FAILED:
        return Outcome.ABORTED
    return Outcome.TIMEOUT


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _touchdown_in_deck_axes(sim: SimResult) -> tuple[float | None, float | None]:
    """The UAV's position relative to the deck centre at the last tick, in deck axes."""
    if not sim.ticks:
        return None, None
    last = sim.ticks[-1]
    dx, dy = last.uav_x_m - last.deck_x_m, last.uav_y_m - last.deck_y_m
    c, s = math.cos(last.truck_heading_rad), math.sin(last.truck_heading_rad)
    return c * dx + s * dy, -s * dx + c * dy


def _state_at(records: list[dict[str, Any]], t_s: float) -> str:
    """The mission state at the first tick at or after ``t_s`` (the last tick's if none)."""
    for r in records:
        if float(r["mission_t_s"]) >= t_s:
            return str(r["mission_state"])
    return str(records[-1]["mission_state"]) if records else "none"


def _fault_record(sim: SimResult, records: list[dict[str, Any]]) -> FaultRecord | None:
    """The trial's fault columns from the simulator's fault window and the mission's log."""
    spec = sim.fault
    if spec is None:
        return None
    start, end = sim.fault_start_s, sim.fault_end_s
    injected = math.isfinite(start) and start <= sim.sim_time_s
    return FaultRecord(
        name=spec.name.value,
        params=spec.params_text(),
        delay_s=spec.start_s,
        duration_s=spec.duration_s,
        start_s=_finite_or_none(start),
        end_s=_finite_or_none(end),
        injected=bool(injected),
        state_at_start=_state_at(records, start) if injected else "none",
        state_at_end=_state_at(records, end) if injected else "none",
        detectability=CATALOG[spec.name].detectability.value,
    )


def run_trial(
    setup: TrialSetup,
    seed: int,
    method: Method = Method.IBVS,
    *,
    duration_s: float | None = None,
    record_video: bool = False,
    progress: Callable[[float], None] | None = None,
    stage_timer: StageTimer | None = None,
) -> TrialRun:
    """Fly one trial and compute its metrics from the simulator's truth.

    Args:
        setup: The composed scenario.
        seed: Trial seed (>= 0); same seed, same result.
        method: Landing method.
        duration_s: Simulated time limit, seconds; default :func:`default_duration_s` (room
            for one retry on the vehicle's next lap).
        record_video: Keep every camera frame (for ``camera.mp4``).
        progress: Called with the completed fraction.
        stage_timer: If given, charged per tick with each stage's CPU time (render, sensors,
            the deck tracker, the rest of the mission, physics, logging).
    """
    wall0 = time.perf_counter()
    mission, tracker = make_mission(setup, method)
    pilot = RecordingPilot(mission)
    tracker.timer = pilot.timer = stage_timer
    limit_s = default_duration_s(setup) if duration_s is None else duration_s
    sim = run_simulation(
        setup.sim, pilot, seed, limit_s, record_video=record_video, progress=progress,
        stage_timer=stage_timer, fault=setup.fault,
    )
    outcome = _outcome(sim, mission.state)
    first = _finite_or_none(mission.first_detection_t_s)
    det_times = [d.t_s for d in tracker.detections]
    first_deck = _finite_or_none(det_times[0]) if det_times else None
    landed = outcome is Outcome.LANDED
    touchdown = sim.touchdown_t_s if landed else math.nan
    time_to_land = touchdown - first_deck if landed and first_deck is not None else None
    trigger = mission.last_trigger.t_s if mission.last_trigger is not None else None
    dx, dy = _touchdown_in_deck_axes(sim) if landed else (None, None)
    attempt_time = None
    if landed and pilot.records:
        # The landing attempt began when the mission last entered CATCH_UP (the trigger), or
        # SERVO straight from an abort that followed the deck.
        starts = [
            r["mission_t_s"]
            for prev, r in zip(pilot.records, pilot.records[1:], strict=False)
            if (r["mission_state"] == "catch_up" and prev["mission_state"] != "catch_up")
            or (r["mission_state"] == "servo" and prev["mission_state"] == "abort")
        ]
        if starts:
            attempt_time = touchdown - float(starts[-1])
    result = TrialResult(
        outcome=outcome,
        time_to_land_s=_finite_or_none(time_to_land),
        touchdown_offset_m=_finite_or_none(sim.touchdown_offset_m) if landed else None,
        touchdown_rel_speed_mps=_finite_or_none(sim.touchdown_rel_speed_mps) if landed else None,
        first_detection_t_s=first_deck if first_deck is not None else first,
        trigger_t_s=_finite_or_none(trigger),
        tries=int(mission.tries),
        sim_time_s=float(sim.sim_time_s),
        wall_time_s=time.perf_counter() - wall0,
        seed=int(seed),
        truck_speed_mps=float(setup.sim.truck.speed_mps),
        crash_cause=sim.cause.value,
        mission_state=mission.state.value,
        touchdown_dx_m=dx,
        touchdown_dy_m=dy,
        attempt_time_to_land_s=_finite_or_none(attempt_time),
        touchdown_vz_mps=_finite_or_none(sim.touchdown_rel_vertical_mps) if landed else None,
        touchdown_slip_mps=(
            _finite_or_none(sim.touchdown_rel_horizontal_mps) if landed else None
        ),
        fault=_fault_record(sim, pilot.records),
        abort_reasons=",".join(r.value for r in mission.abort_reasons),
    )
    return TrialRun(result, sim, pilot.records, tracker.detections, setup)


@dataclass(frozen=True)
class ScenarioTrial:
    """A campaign's picklable trial function: ``(trial, seed) -> row`` for one family/method.

    The scenario is sampled from ``(family, seed)``, composed with :func:`build_setup` and flown
    with ``seed``; the row holds the scenario's parameters (``scn_*``) and the trial's metrics.
    """

    family: str
    method: str = Method.IBVS.value
    duration_s: float | None = None
    velocity_response: str = "m100"
    compute_latency_s: float = 0.0
    compute_slowdown: float | None = None
    compensate_latency: bool = True
    fault: str | None = None
    speeds_kmh: tuple[float, ...] = ()

    def __call__(self, trial: int, seed: int) -> dict[str, Any]:
        """Run one trial of the campaign.

        With ``speeds_kmh`` the vehicle's nominal speed is fixed (no traffic profile): trial
        ``i`` drives at ``speeds_kmh[i % len(speeds_kmh)]``; the row's ``fixed_speed_kmh``
        records it (NaN when the family's sampled speed is flown).
        """
        from deckland.eval.scenarios import (
            fixed_speed_overrides,
            sample_fault_for,
            sample_scenario,
        )

        scenario = sample_scenario(self.family, seed)
        fault = sample_fault_for(self.family, seed, trial=trial, fault=self.fault)
        overrides = scenario.sim_overrides()
        fixed = math.nan
        if self.speeds_kmh:
            fixed = float(self.speeds_kmh[trial % len(self.speeds_kmh)])
            overrides.update(fixed_speed_overrides(fixed))
        if self.velocity_response != "m100":
            overrides["multirotor__velocity_response"] = self.velocity_response
        setup = with_onboard_options(
            build_setup(load_sim_config(**overrides)),
            self.compute_latency_s, self.compute_slowdown, self.compensate_latency,
        )
        if fault is not None:
            setup = dataclasses.replace(setup, fault=fault)
        run = run_trial(setup, seed, Method(self.method), duration_s=self.duration_s)
        first = run.result.first_detection_t_s
        return {"method": self.method, **scenario.as_row(), **run.result.as_row(),
                "fixed_speed_kmh": fixed, "speed_prior": bool(setup.mission.use_speed_prior),
                "truck_speed_at_detection_mps": truck_speed_at(run.sim, first)}


def truck_speed_at(sim: SimResult, t_s: float | None) -> float:
    """The vehicle's true speed at the control tick nearest ``t_s``, m/s (NaN without one)."""
    if t_s is None or not sim.ticks or not math.isfinite(t_s):
        return math.nan
    times = np.array([tk.t_s for tk in sim.ticks])
    return float(sim.ticks[int(np.argmin(np.abs(times - t_s)))].truck_speed_mps)
