"""The landing mission: a thin composition of belief, mode logic and guidance.

One tick (:meth:`MissionController.update`) flows once through three parts, as flight stacks
keep them apart (PX4: estimators, flight tasks, mode logic; ArduPilot: ``AC_PrecLand``'s
estimator apart from the land mode):

1. the belief (:class:`deckland.mission.belief.MissionBelief`): the observation in; the deck's
   position and velocity, the corrected odometry, the servo features and the loss timers out;
2. the mode logic (:class:`deckland.mission.modes.ModeLogic`): the state transition the belief
   calls for (the states and their transitions are documented there); what it asks of the
   belief on entering a state (forget the deck, seed it from a laser, restart a streak) is
   applied, and the belief re-estimated;
3. guidance (:mod:`deckland.control.guidance`): the state's law turns the belief into a command
   candidate; the mux selects it, the response precompensation shapes it, and
   :class:`deckland.control.limits.CommandLimiter` makes it finite and within the limits.

Robustness: every command passes the limiter (finite, within the limits). A non-finite or
backward time stamp does not advance the mission clock (a forward jump advances it by at most
``max_dt_s``); missing or stale odometry gives hover (zero velocity) in the position-controlled
states and keeps the last feed-forward in the final ones; NaN laser ranges are dropouts; a
tracker exception counts as no detection.

Heading: with ``estimate_heading_bias`` the reported yaw is corrected by the compass bias
estimated in flight (:mod:`deckland.control.heading`) wherever a world vector is expressed in the
heading frame (feed-forward, tracker, back-projection of the deck).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, as_float_array
from deckland.camera import PinholeCamera
from deckland.control import guidance
from deckland.control.deck_geometry import CameraPose
from deckland.control.estimator import DeckVelocityEstimator
from deckland.control.gimbal import GimbalPitchController
from deckland.control.heading import HeadingBiasEstimator
from deckland.control.ibvs import IbvsController
from deckland.control.limits import CommandLimiter
from deckland.control.mux import CommandCandidates, CommandMux, CommandSource
from deckland.control.response import precompensate_command
from deckland.messages import (
    Command,
    DeckDetection,
    GimbalCommand,
    Observation,
    VelocityCommand,
)
from deckland.mission.belief import (
    Belief,
    DeckTrackerLike,
    MissionBelief,
    plane_deck_position_w,
)
from deckland.mission.config import MissionConfig
from deckland.mission.landing_pose import LandingPose, landing_pose
from deckland.mission.modes import (
    ESTIMATING_STATES,
    GIMBAL_TRACKING_STATES,
    IDLE_STATES,
    OVER_ROAD_STATES,
    STATE_SOURCES,
    AbortReason,
    MissionState,
    ModeLogic,
)
from deckland.mission.trigger import LaserTriggerEvent

__all__ = [
    "STATE_SOURCES",
    "DeckTrackerLike",
    "MissionController",
    "MissionPilot",
    "MissionState",
    "MissionTelemetry",
]

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class MissionTelemetry:
    """What the mission did at the last tick (for logs and reports; not a control input).

    Attributes:
        t_s: Observation time, seconds.
        clock_s: Mission clock, seconds.
        state: State after the tick.
        source: Control law that produced the command.
        detected: Whether this tick's frame gave a deck detection.
        feature_error_norm: ``||s - s*||`` of the newest servo features (NaN if none).
        deck_velocity_w_mps: (2,) estimated vehicle velocity in ENU, m/s.
        height_above_deck_m: Estimated height of the body above the deck (NaN if unknown).
        tries: Attempts started (entries into CATCH_UP).
        aborts: Aborts so far.
        fallbacks: Non-finite commands replaced so far.
        heading_bias_rad: Estimated compass bias (reported minus true yaw), radians.
    """

    t_s: float
    clock_s: float
    state: MissionState
    source: CommandSource
    detected: bool
    feature_error_norm: float
    deck_velocity_w_mps: FloatArray
    height_above_deck_m: float
    tries: int
    aborts: int
    fallbacks: int
    heading_bias_rad: float

    def as_record(self) -> dict[str, float | int | bool | str]:
        """Flat ``mission_*`` columns for a per-tick log (one row of a DataFrame)."""
        return {
            "mission_t_s": self.t_s,
            "mission_clock_s": self.clock_s,
            "mission_state": self.state.value,
            "mission_source": self.source.value,
            "mission_detected": self.detected,
            "mission_feature_error_norm": self.feature_error_norm,
            "mission_deck_vx_mps": float(self.deck_velocity_w_mps[0]),
            "mission_deck_vy_mps": float(self.deck_velocity_w_mps[1]),
            "mission_height_above_deck_m": self.height_above_deck_m,
            "mission_tries": self.tries,
            "mission_aborts": self.aborts,
            "mission_fallbacks": self.fallbacks,
            "mission_heading_bias_rad": self.heading_bias_rad,
        }


class MissionController:
    """The landing mission: observations in, limited commands out.

    Static knowledge is explicit in the arguments: the map, vehicle and gains in ``config``, the
    camera's intrinsics and its mount position, and the deck tracker. Nothing else is read.

    Subclasses may replace the deck measurement (:meth:`_deck_position_w`) and the SERVO law
    (:meth:`_servo_command`); everything else is shared.

    Args:
        config: Mission parameters.
        camera: The camera's intrinsics (features are normalized with it).
        b_t_c_m: (3,) camera optical centre in the body frame FLU, metres.
        tracker: The deck detector/tracker (called once per arriving frame).

    Raises:
        ValueError: If the landing pose is impossible for this camera (see
            :func:`deckland.mission.landing_pose.landing_pose`) or an argument is invalid.
    """

    def __init__(
        self,
        config: MissionConfig,
        camera: PinholeCamera,
        b_t_c_m: object,
        tracker: DeckTrackerLike,
    ) -> None:
        if not isinstance(config, MissionConfig):
            raise TypeError(f"config: expected MissionConfig, got {type(config).__name__}")
        if not isinstance(camera, PinholeCamera):
            raise TypeError(f"camera: expected PinholeCamera, got {type(camera).__name__}")
        if not isinstance(tracker, DeckTrackerLike):
            raise TypeError("tracker: needs update(image, t_s) and reset() (DeckTrackerLike)")
        self.config = config
        self.camera = camera
        self.b_t_c_m: FloatArray = as_float_array(b_t_c_m, "b_t_c_m", (3,))
        self.tracker = tracker
        self.landing: LandingPose = landing_pose(
            camera,
            self.b_t_c_m,
            config.deck_circle_diameter_m,
            config.landing_height_m,
            config.landing_gimbal_pitch_rad,
            config.gimbal_mount_pitch_offset_rad,
        )
        self.ibvs = IbvsController(self.landing.s_star, self.landing.z_star_m, config.ibvs_gain)
        half_h = 0.45 * camera.height_px / camera.fy_px
        desired_y = float(np.clip(self.landing.s_star[0, 1], -half_h, half_h))
        self.gimbal_controller: GimbalPitchController = config.gimbal_controller(desired_y)
        self.limits = config.vehicle_limits()
        self.response_model = config.response_model()
        self.guidance_params = config.guidance_params()
        self.mux: CommandMux[MissionState] = CommandMux(STATE_SOURCES)
        self.belief = MissionBelief(config, camera, self.b_t_c_m, tracker, self._deck_position_w)
        self.modes = ModeLogic(config)
        self.reset()

    # --- public state -----------------------------------------------------------------------

    def reset(self) -> None:
        """Start over from GOTO_HOVER (tracker, estimator and triggers reset too)."""
        self.modes.reset()
        self.belief.reset()
        self.limiter = CommandLimiter(self.limits, self.config.hold_last_s)
        self._gimbal_setpoint_rad = self.config.wait_gimbal_pitch_rad
        self._gimbal_track_rad = self.config.wait_gimbal_pitch_rad
        self._telemetry: MissionTelemetry | None = None
        self._trim_clock_s = 0.0

    @property
    def state(self) -> MissionState:
        """The mission state."""
        return self.modes.state

    @property
    def tries(self) -> int:
        """Attempts started (entries into CATCH_UP)."""
        return self.modes.tries

    @property
    def aborts(self) -> int:
        """Aborts so far."""
        return self.modes.aborts

    @property
    def abort_reasons(self) -> tuple[AbortReason, ...]:
        """Why each abort so far happened, in order."""
        return tuple(self.modes.abort_reasons)

    @property
    def first_detection_t_s(self) -> float | None:
        """Observation time of the first trigger (of the first attempt), s; None before."""
        return self.modes.first_detection_t_s

    @property
    def last_trigger(self) -> LaserTriggerEvent | None:
        """The last laser trigger event (None if the lasers never fired)."""
        return self.modes.last_trigger

    @property
    def estimator(self) -> DeckVelocityEstimator:
        """The deck's constant-velocity Kalman filter (inside the belief)."""
        return self.belief.estimator

    @property
    def heading_bias(self) -> HeadingBiasEstimator:
        """The compass-bias estimator (inside the belief)."""
        return self.belief.heading_bias

    @property
    def telemetry(self) -> MissionTelemetry | None:
        """What happened at the last tick (None before the first)."""
        return self._telemetry

    @property
    def clock_s(self) -> float:
        """Mission clock (monotonic, advanced by the clamped observation time steps), s."""
        return self.belief.clock_s

    # --- the tick ---------------------------------------------------------------------------

    def step(self, observation: Observation) -> Command:
        """:meth:`update` returning a :class:`deckland.messages.Command` (the sim's protocol)."""
        _, velocity, gimbal = self.update(observation)
        return Command(velocity, gimbal)

    def update(
        self, observation: Observation
    ) -> tuple[MissionState, VelocityCommand, GimbalCommand]:
        """One control tick: belief -> mode -> guidance.

        Args:
            observation: Sensor data of this tick.

        Returns:
            ``(state after the tick, velocity command in H, gimbal command)``; both commands are
            finite and within the vehicle's limits.
        """
        st = self.state
        watching = st is MissionState.WAIT_FOR_VEHICLE or (
            st is MissionState.CATCH_UP and self.belief.road_watch_still()
        )
        b = self.belief.observe(
            observation,
            over_road=st in OVER_ROAD_STATES,
            searching=st in IDLE_STATES,
            tracking_deck=st in ESTIMATING_STATES or self.modes.following,
            watching_road=watching,
        )
        if watching and st is MissionState.CATCH_UP and self.belief.seed_from_approach():
            b = self.belief.estimate()  # the moving start waits on a still better far track
        if self.config.velocity_trim_gain_per_s > 0.0:
            self.belief.update_velocity_trim(
                st in (MissionState.SERVO, MissionState.BLIND_FINAL, MissionState.TOUCHDOWN),
                b.clock_s - self._trim_clock_s,
            )
            self._trim_clock_s = b.clock_s
            b = self.belief.estimate()
        if b.detection_row_now is not None:  # compensated: the newest centre, propagated
            self._gimbal_track_rad = self.gimbal_controller.command(*b.detection_row_now)
        elif b.detection_s is not None and b.detection_gimbal is not None:
            self._gimbal_track_rad = self.gimbal_controller.command(
                float(b.detection_s[0, 1]), b.detection_gimbal.pitch_rad
            )
        step = self.modes.step(b)
        if step.laser_event is not None:
            self.belief.seed_from_laser(step.laser_event)
        if step.entered is not None:
            self._on_enter(step.entered)
            b = self.belief.estimate()

        self._gimbal_setpoint_rad = self._gimbal_pitch(b)
        candidates = self._candidates(b)
        source, raw = self.mux.select(self.state, candidates)
        motors_off = source is CommandSource.MOTORS_OFF
        odom = b.odometry
        if self.config.precompensate_response and odom is not None and not motors_off:
            raw = precompensate_command(raw, odom.velocity_w_mps, b.yaw_rad,
                                        self.response_model, self.config.guidance_response_tau_s)
        clock = b.clock_s
        velocity = self.limiter.velocity(raw, clock, motors_off=motors_off)
        self.belief.record_command(velocity.as_array())
        gimbal = self.limiter.gimbal(self._gimbal_setpoint_rad)
        servo = b.servo
        err = float(np.linalg.norm(servo.s - self.landing.s_star)) if servo else math.nan
        self._telemetry = MissionTelemetry(
            t_s=b.t_s,
            clock_s=clock,
            state=self.state,
            source=source,
            detected=b.detection is not None,
            feature_error_norm=err,
            deck_velocity_w_mps=b.deck_velocity_w_mps,
            height_above_deck_m=b.height_above_deck_m,
            tries=self.tries,
            aborts=self.aborts,
            fallbacks=self.limiter.fallback_count,
            heading_bias_rad=b.heading_bias_rad,
        )
        return self.state, velocity, gimbal

    # --- composition ------------------------------------------------------------------------

    def _enter(self, state: MissionState, clock_s: float) -> None:
        """Enter ``state`` now (tests start the machine anywhere with it)."""
        self.modes.enter(state, clock_s)
        self._on_enter(state)

    def _on_enter(self, state: MissionState | None) -> None:
        """What entering ``state`` asks of the belief."""
        if state is MissionState.WAIT_FOR_VEHICLE:
            self.belief.forget_deck()
            self.belief.restart_road_watch()
        elif state is MissionState.CATCH_UP:
            self.belief.restart_detection_streak()
            self.belief.seed_from_approach()
        elif state is MissionState.SERVO:
            self.belief.hold_detection_clock()

    def _deck_position_w(self, det: DeckDetection, pose: CameraPose) -> FloatArray | None:
        """The deck centre in ENU from one detection (None if not measurable).

        The ray through the ellipse centre meets the deck plane, at the known deck height, seen
        from the (lidar-corrected) odometry height. Subclasses measure it differently.
        """
        return plane_deck_position_w(self.camera, det, pose, self.config.deck_plane_z_w_m)

    def _servo_command(self, b: Belief) -> FloatArray:
        """The SERVO law: IBVS + feed-forward within the descent cone (subclasses replace it)."""
        return guidance.ibvs_servo_command(b, self.guidance_params, self.ibvs, self.b_t_c_m)

    def _candidates(self, b: Belief) -> CommandCandidates:
        """The command candidate of the current state's guidance law."""
        st = self.state
        g = self.guidance_params
        if st is MissionState.SERVO:
            return CommandCandidates(ibvs=self._servo_command(b))
        if st is MissionState.BLIND_FINAL:
            return CommandCandidates(blind=guidance.blind_final_command(b, g))
        if st is MissionState.TOUCHDOWN:
            return CommandCandidates(touchdown=guidance.touchdown_command(b, g))
        if st is MissionState.LANDED:
            return CommandCandidates()
        if st is MissionState.CATCH_UP:
            return CommandCandidates(tracker=guidance.catch_up_command(b, g))
        if st is MissionState.ABORT:
            if self.modes.following:
                return CommandCandidates(tracker=guidance.abort_follow_command(b, g))
            return CommandCandidates(tracker=guidance.abort_command(b, g))
        # GOTO_HOVER, WAIT_FOR_VEHICLE, FAILED
        return CommandCandidates(tracker=guidance.goto_hover_command(b, g))

    def _gimbal_pitch(self, b: Belief) -> float:
        """Gimbal pitch set-point for the current state."""
        cfg = self.config
        st = self.state
        if st is MissionState.LANDED:
            return self._gimbal_setpoint_rad
        following = st is MissionState.ABORT and self.modes.following
        if st not in GIMBAL_TRACKING_STATES and not following:
            return cfg.wait_gimbal_pitch_rad
        if st is MissionState.CATCH_UP and self.belief.awaiting_first_deck():
            # the road watch's background needs a still view; and until the deck itself is
            # seen, it is looked for up the road where it comes from (the far track's
            # prediction of it is only as good as its speed, until detections measure it)
            return cfg.wait_gimbal_pitch_rad
        if st is not MissionState.CATCH_UP and st is not MissionState.SERVO and not following:
            return self._gimbal_track_rad
        if b.since_detection_s <= cfg.gimbal_reacquire_s:
            return self._gimbal_track_rad
        pitch = guidance.gimbal_pitch_at_deck_rad(b, self.b_t_c_m, cfg.deck_plane_z_w_m)
        if pitch is None:
            return cfg.catch_up_gimbal_pitch_rad if st is MissionState.CATCH_UP else (
                self._gimbal_track_rad
            )
        return self.gimbal_controller.clamp(pitch - cfg.gimbal_mount_pitch_offset_rad)


class MissionPilot:
    """:class:`MissionController` behind the simulator's ``Controller`` protocol.

    ``update(observation) -> Command``; the mission's state and telemetry stay reachable through
    :attr:`mission`.
    """

    def __init__(self, mission: MissionController) -> None:
        self.mission = mission

    def update(self, observation: Observation) -> Command:
        """One control tick as a :class:`deckland.messages.Command`."""
        return self.mission.step(observation)

    def reset(self) -> None:
        """Restart the mission."""
        self.mission.reset()
