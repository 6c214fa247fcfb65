"""The simulated world as one steppable object: truck, wind, multirotor, gimbal, contact, sensors.

:class:`SimWorld` builds every truth component of a scenario from ``(config, seed)`` (each with
its own generator spawned from ``SeedSequence(seed)``, in a fixed order) and advances them by one
physics step at a time. It has no clock and no schedule of its own: the closed-loop runner
(:func:`deckland.sim.runner.run_simulation`) drives it at fixed simulated rates, and the MAVLink
simulated vehicle (``deckland sim-vehicle``) drives it from the wall clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray
from deckland.messages import Command, GimbalAngles, Odometry
from deckland.sim.config import SimConfig
from deckland.sim.contact import ContactChecker, ContactEvent, ContactOutcome
from deckland.sim.dynamics import Gimbal, Multirotor, Wind
from deckland.sim.faults import FaultInjector, FaultSpec
from deckland.sim.render import FrameJob, Renderer, camera_pose_w
from deckland.sim.sensors import Lasers, OdometrySensor
from deckland.sim.truck import Truck, TruckState, truck_boxes
from deckland.sim.world import Track

#: Salt of the fault generator's seed (apart from the six component streams).
_FAULT_SALT = 0xFA017


@dataclass(frozen=True)
class TruthSample:
    """The UAV's truth at one instant, as the sensors and the renderer need it.

    Attributes:
        position_w_m: (3,) body origin, ENU metres.
        w_R_b: (3, 3) attitude (FLU in ENU).
        yaw_rad: Body yaw, radians (ENU).
        gimbal: True camera angles relative to the heading frame.
    """

    position_w_m: FloatArray
    w_R_b: FloatArray
    yaw_rad: float
    gimbal: GimbalAngles


class SimWorld:
    """Every truth component of one scenario, advanced one physics step at a time.

    Args:
        config: Scenario.
        seed: Trial seed (>= 0); the six component generators are spawned from it.
        truck_present: False: the truck still drives but nothing sees or touches it (an empty
            world, e.g. for a stand-in autopilot).
        fault: A fault to inject in the sensors and actuators (:mod:`deckland.sim.faults`);
            its generator is derived from ``seed`` apart from the six component streams, so
            the fault-free parts of the trial draw the same numbers as without it.
    """

    def __init__(self, config: SimConfig, seed: int, *, truck_present: bool = True,
                 fault: FaultSpec | None = None) -> None:
        self.config = config
        ss = np.random.SeedSequence(int(seed))
        (g_truck, g_wind, g_gimbal, g_lasers, g_odom, g_render) = (
            np.random.default_rng(s) for s in ss.spawn(6))
        self.track = Track.from_config(config.world)
        self.truck = Truck(config.truck, self.track, g_truck)
        self.boxes = truck_boxes(config.truck)
        self.uav = Multirotor(config.multirotor)
        self.gimbal = Gimbal(config.gimbal, g_gimbal)
        self.wind = Wind(config.wind, g_wind)
        self.lasers = Lasers(config.lasers, self.boxes, g_lasers)
        self.odometry = OdometrySensor(config.odometry, g_odom)
        self.renderer = Renderer(config, g_render)
        self.contact = ContactChecker(config.contact, config.multirotor, config.truck,
                                      self.boxes)
        self.b_t_c_m = np.array(config.camera.b_t_c_m)
        self.truck_present = truck_present
        self.wind_now = self.wind.current()
        #: First contact event (None while flying freely).
        self.event: ContactEvent | None = None
        #: Simulated time of the first contact event, seconds (NaN if none).
        self.event_t_s = math.nan
        #: After a landing on the deck: (position in the truck frame, yaw offset); magnets hold.
        self.attached: tuple[FloatArray, float] | None = None
        #: After a crash or a landing off the deck the UAV stays where it stopped.
        self.frozen = False
        self.low_z_m = (config.truck.deck.height_m + 0.05 + config.multirotor.leg_depth_m
                        + config.multirotor.leg_half_span_m)
        #: The injected fault (identity methods without one).
        self.faults = FaultInjector(fault, np.random.default_rng(
            np.random.SeedSequence([int(seed), _FAULT_SALT])))

    def truck_state(self) -> TruckState | None:
        """The truck's truth state, or None when the truck is not part of the world."""
        return self.truck.state if self.truck_present else None

    def truth(self) -> TruthSample:
        """The UAV's pose and the true gimbal angles now."""
        uav = self.uav
        w_R_b = uav.w_R_b()
        return TruthSample(np.array(uav.p), w_R_b, uav.yaw, self.gimbal.angles(w_R_b, uav.yaw))

    def measure_odometry(self, t_s: float, truth: TruthSample) -> Odometry:
        """One flight-controller estimate at simulated time ``t_s`` (with the active fault)."""
        odom = self.odometry.measure(t_s, truth.position_w_m, np.array(self.uav.v), truth.w_R_b)
        return self.faults.odometry(t_s, odom)

    def measure_lasers(self, truth: TruthSample, t_s: float = math.nan) -> FloatArray:
        """One noisy laser reading (3,), metres (NaN: no return).

        A laser fault acts when ``t_s`` (simulated time, s) lies in its window.
        """
        ranges = self.lasers.measure(truth.position_w_m, truth.w_R_b, self.truck_state())
        return self.faults.lasers(t_s, ranges, self.config.lasers.min_range_m)

    def prepare_frame(self, truth: TruthSample, exposure_start: TruthSample | None
                      ) -> FrameJob:
        """The camera frame exposed now, prepared (its random draws made) but not drawn.

        Motion blur comes from ``exposure_start`` when enabled; draw it with
        ``self.renderer.draw(job)`` (same pixels whenever it is drawn).
        """
        w_R_c, w_t_c = camera_pose_w(truth.position_w_m, truth.w_R_b, truth.yaw_rad,
                                     truth.gimbal, self.b_t_c_m)
        blur = (0.0, 0.0)
        if exposure_start is not None and self.config.imaging.motion_blur:
            s = exposure_start
            w_R_c0, w_t_c0 = camera_pose_w(s.position_w_m, s.w_R_b, s.yaw_rad, s.gimbal,
                                           self.b_t_c_m)
            blur = self.renderer.motion_blur_px(w_R_c0, w_t_c0, w_R_c, w_t_c)
        return self.renderer.prepare(w_R_c, w_t_c, self.truck_state(),
                                     uav_position_w_m=truth.position_w_m,
                                     uav_yaw_rad=truth.yaw_rad, blur_px=blur)

    def render(self, truth: TruthSample, exposure_start: TruthSample | None) -> np.ndarray:
        """The camera image exposed now (prepared and drawn at once)."""
        return self.renderer.draw(self.prepare_frame(truth, exposure_start))

    def advance(self, dt_s: float, command: Command, t_end_s: float, *,
                truck_moving: bool = True, check_contact: bool = True, step_uav: bool = True
                ) -> ContactEvent | None:
        """Advance truck, wind, multirotor and gimbal by one physics step, then check contact.

        Args:
            dt_s: Physics step, seconds.
            command: The (already delayed) command in force during the step.
            t_end_s: Simulated time at the end of the step (stamped on a contact event), s.
            truck_moving: Step the truck (False keeps it parked at its start).
            check_contact: Evaluate the contact rules (False while resting before take-off).
            step_uav: Step the multirotor and the wind (False: an external autopilot's
                physics moves the UAV and its pose is written into :attr:`uav`).

        Returns:
            The contact event if the first one happened in this step, else None.
        """
        uav = self.uav
        if truck_moving:
            self.truck.step(dt_s)
        v = command.velocity
        if self.attached is not None:
            st = self.truck.state
            p_att = st.to_world(self.attached[0])
            uav.p = [float(x) for x in p_att]
            vw = st.point_velocity_w(p_att)
            uav.v = [float(x) for x in vw]
            uav.yaw = math.remainder(st.heading_rad + self.attached[1], 2 * math.pi)
        elif not self.frozen and step_uav:
            airspeed = math.hypot(uav.v[0] - self.wind_now[0], uav.v[1] - self.wind_now[1])
            self.wind_now = self.wind.step(dt_s, airspeed)
            uav.step(dt_s, (v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps), v.motors_off,
                     self.faults.wind(t_end_s - dt_s, self.wind_now))
        if not self.faults.gimbal_stuck(t_end_s - dt_s):
            self.gimbal.step(dt_s, command.gimbal.pitch_rad)
        if not check_contact or self.event is not None or uav.p[2] >= self.low_z_m:
            return None
        ev = self.contact.check(np.array(uav.p), np.array(uav.v), uav.w_R_b(),
                                self.truck_state())
        if ev is None:
            return None
        self.event = ev
        self.event_t_s = t_end_s
        cfg = self.config
        if ev.outcome is ContactOutcome.LANDED:
            st = self.truck.state
            p_t = st.to_truck(np.array(uav.p))
            p_t[2] = cfg.truck.deck.height_m + cfg.multirotor.leg_depth_m
            self.attached = (p_t, uav.yaw - st.heading_rad)
        else:
            self.frozen = True
            uav.v = [0.0, 0.0, 0.0]
            uav.p[2] = max(uav.p[2], cfg.multirotor.leg_depth_m)
        return ev
