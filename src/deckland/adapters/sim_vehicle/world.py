"""The simulated vehicle's world: :class:`~deckland.sim.plant.SimWorld` stepped to a clock.

:class:`VehicleWorld` advances the scenario's truth at the simulator's physics rate up to any
requested time (the server passes the wall clock times ``--speedup``; tests pass fake time),
samples odometry and lasers at their rates for the telemetry, calls the autopilot core at the
odometry rate, renders camera frames at the camera rate (handed to a sink: the MJPEG server),
keeps the UAV on the ground before take-off, starts the truck when the vehicle is first flown
from outside (OFFBOARD/GUIDED, airborne), and records the truth at the control rate for the
truth log and the ``--json`` summary. NED appears here only at the autopilot's interface.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
import pandas as pd

from deckland.adapters.sim_vehicle.autopilot import (
    Autopilot,
    EstimatedState,
    Mount,
    VelocityDemand,
)
from deckland.eval.trial import Outcome, TrialSetup
from deckland.frames import rpy_from_rotation, yaw_ned_from_enu
from deckland.messages import Command, GimbalCommand, Odometry, VelocityCommand
from deckland.sim.contact import ContactOutcome
from deckland.sim.plant import SimWorld, TruthSample
from deckland.sim.render import camera_pose_w
from deckland.sim.truck import deck_center_w

log = logging.getLogger(__name__)

#: After touchdown or a crash, the flight ends once disarmed or after this long, seconds.
END_SETTLE_S = 3.0
#: The UAV counts as airborne (contact rules on) once its feet are this high, metres.
LIFTOFF_HEIGHT_M = 0.3


class StartMode(Enum):
    """Where the simulated vehicle starts."""

    GROUND = "ground"  # landed and disarmed below the trial start position
    HOVERING = "hovering"  # armed, in position hold at the trial start position


class EndReason(Enum):
    """Why the flight ended (None while it goes on)."""

    LANDED = "landed"
    CRASHED = "crashed"
    DURATION = "duration"


FrameSink = Callable[[np.ndarray, float], None]


@dataclass(frozen=True)
class TruthTick:
    """One truth record (control rate): ENU, SI; mode and arming of the autopilot."""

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
    truck_x_m: float
    truck_y_m: float
    truck_heading_rad: float
    truck_speed_mps: float
    deck_x_m: float
    deck_y_m: float
    deck_z_m: float
    gimbal_pitch_rad: float
    cmd_vx_mps: float
    cmd_vy_mps: float
    cmd_vz_mps: float
    cmd_yaw_rate_radps: float
    mode: str
    armed: bool


def demand_to_command(demand: VelocityDemand, yaw_enu_rad: float, gimbal_pitch_rad: float
                      ) -> Command:
    """An autopilot's NED velocity demand as the simulator's heading-frame command.

    Args:
        demand: Velocity (north, east, down) m/s and NED yaw rate (clockwise) rad/s.
        yaw_enu_rad: The vehicle's ENU yaw (the heading frame's rotation), radians.
        gimbal_pitch_rad: Gimbal pitch (deckland: positive down), radians.
    """
    vn, ve, vd = demand.velocity_ned_mps
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    # ENU (x east, y north) -> heading frame (rotate by -yaw)
    vx_h = c * ve + s * vn
    vy_h = -s * ve + c * vn
    vel = VelocityCommand(vx_h, vy_h, -vd, -demand.yaw_rate_ned_radps, demand.motors_off)
    return Command(vel, GimbalCommand(gimbal_pitch_rad))


class VehicleWorld:
    """The scenario's world stepped to a clock, with the autopilot core in the loop.

    Args:
        setup: The composed scenario (``eval.trial.build_setup``).
        seed: Trial seed (same seed, same world).
        autopilot: The autopilot core; None when an external autopilot flies the UAV (then its
            pose is written with :meth:`set_external_pose`).
        start: Where the vehicle starts.
        frame_sink: Receives every rendered frame ``(image, t_s)``; None: no rendering.
        frame_wanted: Asked before each frame; False skips rendering it (nobody watches).
        truck_present: False: a world without the truck (a stand-in autopilot's).
    """

    def __init__(self, setup: TrialSetup, seed: int, autopilot: Autopilot | None, *,
                 start: StartMode = StartMode.GROUND, frame_sink: FrameSink | None = None,
                 frame_wanted: Callable[[], bool] | None = None,
                 truck_present: bool = True) -> None:
        cfg = setup.sim
        self.setup = setup
        self.config = cfg
        self.seed = int(seed)
        self.sim = SimWorld(cfg, int(seed), truck_present=truck_present)
        self.autopilot = autopilot
        self.frame_sink = frame_sink
        self.frame_wanted = frame_wanted
        self.rest_z_m = cfg.multirotor.leg_depth_m
        if start is StartMode.GROUND:
            self.sim.uav.p[2] = self.rest_z_m
        self.dt_s = cfg.physics_dt_s
        self.k = 0
        self._k_ap = cfg.steps_per(cfg.odometry.rate_hz)
        self._k_las = cfg.steps_per(cfg.lasers.rate_hz)
        self._k_cam = cfg.steps_per(cfg.camera.rate_hz)
        self._k_ctrl = cfg.steps_per(cfg.control_hz)
        self._k_blur = max(1, round(cfg.imaging.exposure_time_s * cfg.physics_hz))
        self._lat_cmd = round(cfg.multirotor.command_latency_s * cfg.physics_hz)
        self._commands: deque[tuple[int, Command]] = deque()
        self._active = Command(VelocityCommand(motors_off=start is StartMode.GROUND))
        self._exposure: TruthSample | None = None
        self.resting = start is StartMode.GROUND
        self.been_airborne = start is StartMode.HOVERING
        self.truck_started = False
        self.truck_start_t_s = math.nan
        self.odometry: Odometry | None = None
        self.lasers_m = np.full(3, np.nan)
        self.lasers_t_s = math.nan
        self.frames_rendered = 0
        self.first_deck_in_view_t_s = math.nan
        self.ticks: list[TruthTick] = []
        self.end: EndReason | None = None
        self.end_t_s = math.nan
        self.external = autopilot is None
        self.mount = autopilot.mount if autopilot is not None else Mount()
        truth = self.sim.truth()
        self.odometry = self.sim.measure_odometry(0.0, truth)

    @property
    def t_s(self) -> float:
        """World time, seconds."""
        return self.k * self.dt_s

    # ------------------------------------------------------------------ what the autopilot knows
    def estimated_state(self) -> EstimatedState:
        """The autopilot's estimate (from the latest odometry) in local NED."""
        o = self.odometry
        assert o is not None
        p, v = o.position_w_m, o.velocity_w_mps
        usable = not (self.sim.frozen and self.sim.event is not None
                      and self.sim.event.outcome is ContactOutcome.CRASHED)
        on_ground = self.resting or self.sim.attached is not None or self.sim.frozen
        return EstimatedState((float(p[1]), float(p[0]), float(-p[2])),
                              (float(v[1]), float(v[0]), float(-v[2])),
                              yaw_ned_from_enu(o.yaw_rad), on_ground, usable)

    def gimbal_pitch_up_rad(self) -> float:
        """True gimbal pitch in MAVLink's convention (positive up), radians."""
        return -self.sim.gimbal.pitch_rad

    # ------------------------------------------------------------------ external autopilot
    def set_external_pose(self, position_ned_m: tuple[float, float, float],
                          velocity_ned_mps: tuple[float, float, float],
                          roll_rad: float, pitch_rad: float, yaw_ned_rad: float) -> None:
        """Write the pose an external autopilot reported (LOCAL_POSITION_NED + ATTITUDE).

        Args:
            position_ned_m: Local NED position, metres.
            velocity_ned_mps: Local NED velocity, m/s.
            roll_rad: FRD roll, radians.
            pitch_rad: FRD pitch (positive nose up), radians.
            yaw_ned_rad: NED heading, radians.
        """
        from deckland.frames import ned_frd_to_enu_flu, rotation_from_rpy

        vals = (*position_ned_m, *velocity_ned_mps, roll_rad, pitch_rad, yaw_ned_rad)
        if not all(math.isfinite(x) for x in vals):
            return
        uav = self.sim.uav
        if self.sim.attached is not None or self.sim.frozen:
            return
        n, e, d = position_ned_m
        uav.p = [float(e), float(n), float(-d)]
        vn, ve, vd = velocity_ned_mps
        uav.v = [float(ve), float(vn), float(-vd)]
        w_R_b = ned_frd_to_enu_flu(rotation_from_rpy(roll_rad, pitch_rad, yaw_ned_rad))
        uav.yaw = math.atan2(float(w_R_b[1, 0]), float(w_R_b[0, 0]))
        uav.n = [float(w_R_b[0, 2]), float(w_R_b[1, 2]), float(w_R_b[2, 2])]
        if uav.p[2] > self.rest_z_m + LIFTOFF_HEIGHT_M:
            self.been_airborne = True

    def start_truck(self) -> None:
        """Start the truck (the first time the vehicle is flown from outside, airborne)."""
        if not self.truck_started:
            self.truck_started = True
            self.truck_start_t_s = self.t_s
            log.info("t=%.2f s: the truck starts", self.t_s)

    # ------------------------------------------------------------------ stepping
    def advance_to(self, t_s: float) -> int:
        """Step the world until its time reaches ``t_s`` (no-op if already there).

        Args:
            t_s: Target world time, seconds (earlier times are ignored: time never runs back).

        Returns:
            Number of physics steps taken.
        """
        if not math.isfinite(t_s):
            raise ValueError(f"t_s: must be finite, got {t_s!r}")
        k_target = math.floor(t_s / self.dt_s + 1e-9)
        n = 0
        while self.k < k_target and self.end is None:
            self._step(render=k_target - self.k <= self._k_cam)
            n += 1
        return n

    def _step(self, render: bool) -> None:
        sim, k, t = self.sim, self.k, self.t_s
        need = (k % self._k_ap == 0 or k % self._k_las == 0 or k % self._k_cam == 0
                or k % self._k_ctrl == 0 or (k + self._k_blur) % self._k_cam == 0)
        truth = sim.truth() if need else None
        if truth is not None:
            if (k + self._k_blur) % self._k_cam == 0:
                self._exposure = truth
            if k % self._k_ap == 0:
                self.odometry = sim.measure_odometry(t, truth)
                self._autopilot_tick(t)
            if k % self._k_las == 0:
                self.lasers_m = sim.measure_lasers(truth)
                self.lasers_t_s = t
            if k % self._k_cam == 0 and self.frame_sink is not None:
                if render and (self.frame_wanted is None or self.frame_wanted()):
                    img = sim.render(truth, self._exposure)
                    self.frames_rendered += 1
                    self.frame_sink(img, t)
                self._deck_in_view(truth, t)
            if k % self._k_ctrl == 0:
                self._record(t, truth)
        while self._commands and self._commands[0][0] <= k:
            self._active = self._commands.popleft()[1]
        contact_on = self.been_airborne
        if self.external and sim.attached is None and not sim.frozen:
            # between two reported poses (50 Hz) the UAV flies on at its reported velocity
            # rather than standing still: the camera and the contact check see it move smoothly
            uav = sim.uav
            for i in range(3):
                uav.p[i] += uav.v[i] * self.dt_s
        ev = sim.advance(self.dt_s, self._active, (k + 1) * self.dt_s,
                         truck_moving=self.truck_started, check_contact=contact_on,
                         step_uav=not self.external)
        if ev is not None:
            log.info("t=%.2f s: contact: %s (%s), offset %.2f m, %.2f m/s", sim.event_t_s,
                     ev.outcome.value, ev.cause.value, ev.offset_m, ev.rel_speed_mps)
        self._ground(sim)
        self.k += 1
        self._check_end()

    def _autopilot_tick(self, t: float) -> None:
        ap = self.autopilot
        if ap is None:  # external autopilot: only the gimbal is ours to command
            cmd = Command(VelocityCommand(), GimbalCommand(-self.mount.pitch_up_rad))
            self._commands.append((self.k, cmd))
            return
        demand = ap.update(t, self.estimated_state())
        if ap.controlled_externally():
            self.start_truck()
        cmd = demand_to_command(demand, self.sim.uav.yaw, -self.mount.pitch_up_rad)
        self._commands.append((self.k + self._lat_cmd, cmd))

    def _ground(self, sim: SimWorld) -> None:
        uav = sim.uav
        if sim.attached is not None or sim.frozen or self.external:
            return
        if uav.p[2] <= self.rest_z_m:
            uav.p[2] = self.rest_z_m
            uav.v = [0.0, 0.0, 0.0]
            uav.a_cmd = [0.0, 0.0, 0.0]
            uav.dist = [0.0, 0.0, 0.0]
            uav.n = [0.0, 0.0, 1.0]
            uav.yaw_rate = 0.0
            self.resting = True
        elif uav.p[2] > self.rest_z_m + 0.02:
            self.resting = False
            if uav.p[2] > self.rest_z_m + LIFTOFF_HEIGHT_M:
                self.been_airborne = True

    def _deck_in_view(self, truth: TruthSample, t: float) -> None:
        if math.isfinite(self.first_deck_in_view_t_s) or not self.truck_started:
            return
        w_R_c, w_t_c = camera_pose_w(truth.position_w_m, truth.w_R_b, truth.yaw_rad,
                                     truth.gimbal, self.sim.b_t_c_m)
        dc = deck_center_w(self.sim.truck.state, self.config.truck)
        p_c = w_R_c.T @ (dc - w_t_c)
        cam = self.config.camera.camera
        px, front = cam.project(p_c[None, :])
        if bool(front[0]) and 0.0 <= px[0, 0] < cam.width_px and 0.0 <= px[0, 1] < cam.height_px:
            self.first_deck_in_view_t_s = t

    def _record(self, t: float, truth: TruthSample) -> None:
        sim = self.sim
        st = sim.truck.state
        dc = deck_center_w(st, self.config.truck)
        r, p, _ = rpy_from_rotation(truth.w_R_b)
        v = self._active.velocity
        ap = self.autopilot
        self.ticks.append(TruthTick(
            t, sim.uav.p[0], sim.uav.p[1], sim.uav.p[2], sim.uav.v[0], sim.uav.v[1],
            sim.uav.v[2], r, p, sim.uav.yaw, float(st.position_w_m[0]), float(st.position_w_m[1]),
            st.heading_rad, st.speed_mps, float(dc[0]), float(dc[1]), float(dc[2]),
            sim.gimbal.pitch_rad, v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps,
            ap.mode.value if ap is not None else "external",
            bool(ap.armed) if ap is not None else True))

    def _check_end(self) -> None:
        ev = self.sim.event
        if ev is None or self.end is not None:
            return
        ap = self.autopilot
        settled = self.t_s - self.sim.event_t_s >= END_SETTLE_S
        if settled or (ap is not None and not ap.armed):
            self.end = EndReason.LANDED if ev.outcome is ContactOutcome.LANDED else (
                EndReason.CRASHED)
            self.end_t_s = self.t_s

    def stop(self, reason: EndReason = EndReason.DURATION) -> None:
        """End the flight now (``--duration-s`` elapsed, or the process is told to stop)."""
        if self.end is None:
            self.end = reason
            self.end_t_s = self.t_s

    # ------------------------------------------------------------------ results
    def outcome(self) -> Outcome:
        """The trial outcome from the truth (as ``eval.trial`` defines it)."""
        ev = self.sim.event
        if ev is None:
            return Outcome.TIMEOUT
        if ev.outcome is ContactOutcome.LANDED:
            return Outcome.LANDED
        return Outcome.CRASHED

    def summary(self, wall_time_s: float) -> dict[str, Any]:
        """The ``deckland fly --json`` keys, computed from the truth.

        ``first_detection_t_s`` is the first time the deck centre was inside the camera's
        view (truth: the vehicle cannot know the companion's detections), ``time_to_land_s``
        runs from then to touchdown, ``tries`` counts the entries into OFFBOARD/GUIDED, and times
        are world seconds since the process started.
        """
        ev = self.sim.event
        landed = ev is not None and ev.outcome is ContactOutcome.LANDED
        first = self.first_deck_in_view_t_s
        ttl = (self.sim.event_t_s - first) if landed and math.isfinite(first) else None
        ap = self.autopilot
        return {
            "outcome": self.outcome().value,
            "time_to_land_s": ttl,
            "touchdown_offset_m": float(ev.offset_m) if landed and ev is not None else None,
            "touchdown_rel_speed_mps": float(ev.rel_speed_mps) if landed and ev is not None
            else None,
            "first_detection_t_s": first if math.isfinite(first) else None,
            "tries": int(ap.offboard_entries) if ap is not None else 0,
            "sim_time_s": float(self.t_s),
            "wall_time_s": float(wall_time_s),
            "seed": self.seed,
            "truck_speed_mps": float(self.config.truck.speed_mps),
        }

    def to_dataframe(self) -> pd.DataFrame:
        """The truth log: one row per control tick."""
        return pd.DataFrame([t.__dict__ for t in self.ticks])
