"""The closed-loop runner: fixed-rate physics, sensors at their own rates, the controller.

Sensors run at their rates and latencies, the controller at the control rate; truth is
recorded beside the observations.

A trial is a pure function of ``(config, controller, seed, duration)``: every random component
draws from its own generator spawned from ``SeedSequence(seed)``, so the same seed gives an
identical :class:`SimResult` (and dataframe).

Per physics step ``k`` (``t = k / physics_hz``):

1. if ``k`` is a sensor's sample step, the sensor samples the current truth (the camera renders
   the frame exposed now) and queues the reading for delivery after its latency;
2. if ``k`` is a control step, readings due by now are delivered, an
   :class:`~deckland.messages.Observation` is built from them (sensor data only), the controller
   is called, its command enters the command delay line, and a :class:`TickRecord` is stored;
3. the truck, wind, multirotor (with the command due now) and gimbal advance by one step;
4. contact rules are checked (:mod:`deckland.sim.contact`).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Protocol

import numpy as np

from deckland.messages import (
    CameraFrame,
    Command,
    Observation,
    Odometry,
)
from deckland.sim.config import SimConfig
from deckland.sim.contact import ContactOutcome, CrashCause
from deckland.sim.fault_images import PixelFaults, deck_in_view
from deckland.sim.faults import FaultSpec, FrameEffect
from deckland.sim.plant import SimWorld, TruthSample
from deckland.sim.render import DeferredFrame, FrameJob, Renderer
from deckland.sim.stages import Stage, StageTimer
from deckland.sim.truck import deck_center_w

if TYPE_CHECKING:  # pandas costs ~0.3 s to import; a trial without logs never needs it
    import pandas as pd

log = logging.getLogger(__name__)


class Controller(Protocol):
    """Anything the simulator can fly: sees only observations, returns commands."""

    def update(self, observation: Observation) -> Command:
        """One control tick."""
        ...


@dataclass(frozen=True)
class TickRecord:
    """One control tick: truth, what the controller observed, and its command (flat, SI).

    Truth columns start with ``uav_``, ``truck_``, ``deck_``, ``wind_``, ``gimbal_``;
    observation columns with ``odom_``, ``laser_``, ``frame_``; command columns with ``cmd_``.
    """

    t_s: float
    uav_x_m: float
    uav_y_m: float
    uav_z_m: float
    uav_vx_mps: float
    uav_vy_mps: float
    uav_vz_mps: float
    uav_roll_rad: float
    uav_pitch_rad: float
    uav_yaw_rad: float
    uav_yaw_rate_radps: float
    truck_x_m: float
    truck_y_m: float
    truck_heading_rad: float
    truck_vx_mps: float
    truck_vy_mps: float
    truck_speed_mps: float
    truck_s_m: float
    deck_x_m: float
    deck_y_m: float
    deck_z_m: float
    deck_vx_mps: float
    deck_vy_mps: float
    wind_x_mps: float
    wind_y_mps: float
    wind_z_mps: float
    gimbal_pitch_rad: float
    odom_valid: bool
    odom_x_m: float
    odom_y_m: float
    odom_z_m: float
    odom_vx_mps: float
    odom_vy_mps: float
    odom_vz_mps: float
    odom_yaw_rad: float
    laser_down_m: float
    laser_left_m: float
    laser_right_m: float
    laser_t_s: float
    frame_arrived: bool
    frame_seq: int
    frame_t_s: float
    cmd_vx_mps: float
    cmd_vy_mps: float
    cmd_vz_mps: float
    cmd_yaw_rate_radps: float
    cmd_motors_off: bool
    cmd_gimbal_pitch_rad: float


_COLUMNS = tuple(f.name for f in fields(TickRecord))


@dataclass
class SimResult:
    """Outcome and records of one simulated trial.

    Attributes:
        outcome: How the flight ended (``NONE`` if it was still flying at the end).
        cause: Crash cause (``NONE`` unless crashed).
        touchdown_t_s: Time of the contact event, seconds (NaN if none).
        touchdown_offset_m: Horizontal distance UAV centre to deck centre at contact, metres.
        touchdown_rel_speed_mps: Speed relative to the contacted surface at contact, m/s.
        touchdown_rel_vertical_mps: Vertical part (positive = descending), m/s.
        touchdown_rel_horizontal_mps: Horizontal part, m/s.
        seed: The trial's seed.
        sim_time_s: Simulated time at the end, seconds.
        ticks: One record per control tick.
        video: ``(t_s, image)`` of every rendered frame when ``record_video`` was set.
        frames_rendered: Number of camera frames exposed (without ``record_video`` each is
            drawn only when the controller reads its image; see :class:`DeferredFrame`).
        wall_time_s: Wall-clock duration of the run, seconds.
        fault: The injected fault (None without one).
        fault_start_s: Simulated start of the fault, seconds (NaN: never anchored, e.g. the
            deck never came into view).
        fault_end_s: Its scheduled end, seconds (may lie after the end of the run).
    """

    outcome: ContactOutcome
    cause: CrashCause
    touchdown_t_s: float
    touchdown_offset_m: float
    touchdown_rel_speed_mps: float
    touchdown_rel_vertical_mps: float
    touchdown_rel_horizontal_mps: float
    seed: int
    sim_time_s: float
    ticks: list[TickRecord] = field(default_factory=list)
    video: list[tuple[float, np.ndarray]] = field(default_factory=list)
    frames_rendered: int = 0
    wall_time_s: float = math.nan
    fault: FaultSpec | None = None
    fault_start_s: float = math.nan
    fault_end_s: float = math.nan

    def to_dataframe(self) -> pd.DataFrame:
        """One row per control tick, flat columns with units in their names."""
        import pandas as pd

        rows = [tuple(getattr(r, c) for c in _COLUMNS) for r in self.ticks]
        return pd.DataFrame.from_records(rows, columns=list(_COLUMNS))


@dataclass
class _Pending:
    """Sensor readings waiting out their latency (private plumbing)."""

    odometry: deque[tuple[int, Odometry]] = field(default_factory=deque)
    lasers: deque[tuple[int, float, np.ndarray]] = field(default_factory=deque)
    frames: deque[tuple[int, CameraFrame]] = field(default_factory=deque)
    commands: deque[tuple[int, Command]] = field(default_factory=deque)


def run_simulation(
    config: SimConfig,
    controller: Controller,
    seed: int,
    duration_s: float,
    *,
    record_video: bool = False,
    stop_on_contact: bool = True,
    progress: Callable[[float], None] | None = None,
    stage_timer: StageTimer | None = None,
    fault: FaultSpec | None = None,
) -> SimResult:
    """Fly ``controller`` in the simulated scenario for ``duration_s`` seconds.

    Args:
        config: Scenario.
        controller: Called at ``config.control_hz`` with an :class:`Observation`.
        seed: Trial seed (>= 0); same seed, same result.
        duration_s: Simulated duration, seconds.
        record_video: Keep every rendered frame in :attr:`SimResult.video`.
        stop_on_contact: End at the first contact event; otherwise a landed UAV rides on the
            deck (magnets hold) and a crashed/off-deck UAV stays where it stopped.
        progress: Called with the completed fraction (0..1) about once per simulated second.
        stage_timer: If given, charged with each stage's CPU time and closed at every control
            tick (see :mod:`deckland.sim.stages`); None (default) times nothing.
        fault: A fault injected in the sensors and actuators (:mod:`deckland.sim.faults`).

    Returns:
        The trial's :class:`SimResult`.

    Raises:
        ValueError: If ``seed`` is negative or ``duration_s`` is not positive.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
    if not (isinstance(duration_s, int | float) and math.isfinite(duration_s)
            and duration_s > 0):
        raise ValueError(f"duration_s: must be a positive number, got {duration_s!r}")
    wall0 = time.perf_counter()
    world = SimWorld(config, int(seed), fault=fault)
    faults = world.faults
    pixel_faults = PixelFaults(fault, config) if fault is not None else None
    dt = config.physics_dt_s
    n_steps = round(duration_s * config.physics_hz)
    k_ctrl = config.steps_per(config.control_hz)
    k_cam = config.steps_per(config.camera.rate_hz)
    k_las = config.steps_per(config.lasers.rate_hz)
    k_odo = config.steps_per(config.odometry.rate_hz)
    lat_cam = round(config.camera.latency_s * config.physics_hz)
    lat_las = round(config.lasers.latency_s * config.physics_hz)
    lat_odo = round(config.odometry.latency_s * config.physics_hz)
    lat_cmd = round(config.multirotor.command_latency_s * config.physics_hz)
    k_blur = max(1, round(config.imaging.exposure_time_s * config.physics_hz))
    gimbal = world.gimbal

    pend = _Pending()
    exposure_start: TruthSample | None = None
    result = SimResult(ContactOutcome.NONE, CrashCause.NONE, math.nan, math.nan, math.nan,
                       math.nan, math.nan, int(seed), 0.0, fault=fault)
    last_odom: Odometry | None = None
    last_laser = np.full(3, np.nan)
    last_laser_t = math.nan
    active_cmd = Command()
    seq = 0
    next_progress = config.physics_hz
    tm = stage_timer
    if tm is not None:
        tm.restart()

    for k in range(n_steps + 1):
        t = k * dt
        need = (k % k_odo == 0 or k % k_las == 0 or k % k_cam == 0 or k % k_ctrl == 0
                or (k + k_blur) % k_cam == 0)
        if need:
            truth = world.truth()
            if (k + k_blur) % k_cam == 0:
                exposure_start = truth
        # 1. sensors sample the truth now
        if k % k_odo == 0:
            odom_now = world.measure_odometry(t, truth)
            if not faults.drops_odometry(t):
                pend.odometry.append((k + lat_odo, odom_now))
        if k % k_las == 0:
            pend.lasers.append((k + lat_las, t, world.measure_lasers(truth, t)))
        if tm is not None:
            tm.lap(Stage.SENSORS)
        if k % k_cam == 0:
            job = world.prepare_frame(truth, exposure_start)
            result.frames_rendered += 1
            cam_frame: CameraFrame
            effect = FrameEffect.NONE
            draw = _drawer(world.renderer, job, tm)
            if fault is not None:
                if faults.needs_anchor:
                    faults.observe_deck_in_view(t, deck_in_view(config, job))
                effect = faults.frame_effect(t)
                op = None
                if effect is FrameEffect.PIXELS and pixel_faults is not None:
                    op = pixel_faults.prepare(t, faults.start_t_s, faults.end_t_s, job)
                if op is not None:
                    draw = _post(draw, op)
            stamp = faults.frame_stamp(t)
            if record_video:
                img = draw()
                cam_frame = CameraFrame(img, stamp, gimbal.measured(truth.gimbal), seq)
            else:  # drawn only if the controller reads it (same pixels, same random draws)
                cam_frame = DeferredFrame(draw, stamp, gimbal.measured(truth.gimbal), seq)
            cam_frame = faults.frozen_frame(t, cam_frame)
            if record_video:
                result.video.append((t, cam_frame.image))
            if effect is not FrameEffect.DROP:
                pend.frames.append((k + lat_cam, cam_frame))
            seq += 1
            if tm is not None:
                tm.lap(Stage.RENDER)
        # 2. control tick
        if k % k_ctrl == 0:
            faults.announce(t)
            while pend.odometry and pend.odometry[0][0] <= k:
                last_odom = pend.odometry.popleft()[1]
            while pend.lasers and pend.lasers[0][0] <= k:
                _, last_laser_t, last_laser = pend.lasers.popleft()
            frame: CameraFrame | None = None
            while pend.frames and pend.frames[0][0] <= k:
                frame = pend.frames.popleft()[1]
            obs = Observation(t, last_odom, last_laser.copy(), last_laser_t, frame,
                              gimbal.measured(truth.gimbal))
            if tm is not None:
                tm.lap(Stage.SENSORS)
            cmd = controller.update(obs)
            if tm is not None:
                tm.lap(Stage.MISSION)
            if not isinstance(cmd, Command):
                raise TypeError(f"controller.update: must return a Command, got {cmd!r}")
            extra = faults.extra_command_delay_s(t)
            pend.commands.append((k + lat_cmd + round(extra * config.physics_hz), cmd))
            result.ticks.append(_record(t, world, truth.w_R_b, last_odom, last_laser,
                                        last_laser_t, frame, cmd))
            if tm is not None:
                tm.lap(Stage.LOGGING)
                tm.end_tick()
        if world.event is not None and stop_on_contact:
            break
        if k == n_steps:
            break
        # 3. advance the world, 4. contact
        while pend.commands and pend.commands[0][0] <= k:
            active_cmd = pend.commands.popleft()[1]
        ev = world.advance(dt, active_cmd, (k + 1) * dt)
        if ev is not None:
            result.outcome, result.cause = ev.outcome, ev.cause
            result.touchdown_t_s = world.event_t_s
            result.touchdown_offset_m = ev.offset_m
            result.touchdown_rel_speed_mps = ev.rel_speed_mps
            result.touchdown_rel_vertical_mps = ev.rel_vertical_speed_mps
            result.touchdown_rel_horizontal_mps = ev.rel_horizontal_speed_mps
            log.debug("contact at t=%.3f s: %s (%s)", result.touchdown_t_s,
                      ev.outcome.value, ev.cause.value)
        if progress is not None and k >= next_progress:
            progress(min(1.0, k / n_steps))
            next_progress += config.physics_hz
        if tm is not None:
            tm.lap(Stage.PHYSICS)
    result.sim_time_s = result.ticks[-1].t_s if result.ticks else 0.0
    result.fault_start_s, result.fault_end_s = faults.start_t_s, faults.end_t_s
    result.wall_time_s = time.perf_counter() - wall0
    if progress is not None:
        progress(1.0)
    return result


def _drawer(renderer: Renderer, job: FrameJob, timer: StageTimer | None
            ) -> Callable[[], np.ndarray]:
    """The deferred draw of one frame; with a timer, its time is charged to ``RENDER``."""
    if timer is None:
        return lambda: renderer.draw(job)

    def draw() -> np.ndarray:
        timer.lap(Stage.MISSION)  # the controller's time until it read the frame
        img = renderer.draw(job)
        timer.lap(Stage.RENDER)
        return img

    return draw


def _post(draw: Callable[[], np.ndarray], op: Callable[[np.ndarray], np.ndarray]
          ) -> Callable[[], np.ndarray]:
    """``draw`` followed by a pixel fault's post-process."""
    return lambda: op(draw())


def _record(t: float, world: SimWorld, w_R_b: np.ndarray, odom: Odometry | None,
            laser: np.ndarray, laser_t: float, frame: CameraFrame | None, cmd: Command
            ) -> TickRecord:
    uav, truck, config, gimbal = world.uav, world.truck, world.config, world.gimbal
    wind_now = world.faults.wind(t, world.wind_now)  # with a gust burst when injected
    st = truck.state
    dc = deck_center_w(st, config.truck)
    dv = st.point_velocity_w(dc)
    # roll/pitch/yaw from w_R_b without the validation overhead
    pitch = math.asin(max(-1.0, min(1.0, -float(w_R_b[2, 0]))))
    roll = math.atan2(float(w_R_b[2, 1]), float(w_R_b[2, 2]))
    nan = math.nan
    o = odom
    v = cmd.velocity
    return TickRecord(
        t, uav.p[0], uav.p[1], uav.p[2], uav.v[0], uav.v[1], uav.v[2], roll, pitch, uav.yaw,
        uav.yaw_rate, float(st.position_w_m[0]), float(st.position_w_m[1]), st.heading_rad,
        float(st.velocity_w_mps[0]), float(st.velocity_w_mps[1]), st.speed_mps, st.s_m,
        float(dc[0]), float(dc[1]), float(dc[2]), float(dv[0]), float(dv[1]),
        wind_now[0], wind_now[1], wind_now[2], gimbal.pitch_rad,
        o is not None,
        float(o.position_w_m[0]) if o else nan, float(o.position_w_m[1]) if o else nan,
        float(o.position_w_m[2]) if o else nan, float(o.velocity_w_mps[0]) if o else nan,
        float(o.velocity_w_mps[1]) if o else nan, float(o.velocity_w_mps[2]) if o else nan,
        o.yaw_rad if o else nan,
        float(laser[0]), float(laser[1]), float(laser[2]), laser_t,
        frame is not None, frame.seq if frame else -1, frame.t_s if frame else nan,
        v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps, v.motors_off, cmd.gimbal.pitch_rad,
    )
