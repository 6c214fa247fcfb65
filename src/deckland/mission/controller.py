"""The landing mission's state machine (Keipour et al., Sensors 2022, Sections 3.1-3.5, Fig. 6).

States (:class:`MissionState`) and transitions:

* ``GOTO_HOVER`` -> ``WAIT_FOR_VEHICLE``: the hover point (``hover_point_w_m`` at
  ``hover_height_m``, yaw along ``road_direction_rad``) is reached and the speed has settled.
* ``WAIT_FOR_VEHICLE`` -> ``CATCH_UP``: the hardened Algorithm 1 fires on any laser, or (if
  ``camera_trigger``) the deck is detected in ``camera_trigger_detections`` consecutive frames.
  This instant is :attr:`MissionController.first_detection_t_s` (of the first attempt).
* ``CATCH_UP`` (fly along the road at the vehicle's speed + margin, at hover height) -> ``SERVO``
  after ``catch_up_time_s`` (``switch_mode = time``) or when the deck is detected in
  ``vision_switch_detections`` consecutive frames and estimated within
  ``0.3 m + vision_switch_slope * height above the deck`` horizontally (``vision``);
  ``vision`` aborts after ``catch_up_timeout_s`` without the switch.
* ``SERVO`` (IBVS with constant ``L(s*, Z*)`` + the estimated vehicle velocity as feed-forward;
  the gimbal keeps the deck centre at ``s*``'s row): -> ``TOUCHDOWN`` when the down lidar reads
  at most ``lidar_landing_height_m`` over the deck in ``lidar_confirm_readings`` consecutive
  readings; deck lost below ``safe_height_m`` (height
  above the deck) for ``low_loss_timeout_s`` -> ``BLIND_FINAL``; lost above it for
  ``loss_timeout_s``, longer than ``servo_timeout_s`` in SERVO, or the vehicle turning by more
  than ``turn_abort_rad`` while high -> ``ABORT``. While the deck is briefly lost the UAV keeps
  the vehicle's velocity at constant height.
* ``BLIND_FINAL`` (keep the vehicle's velocity, descend at ``blind_descent_mps``) -> ``TOUCHDOWN``
  at the lidar's landing height; -> ``SERVO`` if the deck is detected again; -> ``ABORT`` after
  ``blind_final_duration_s``.
* ``TOUCHDOWN`` (keep the vehicle's velocity, descend at ``touchdown_descent_mps``) -> ``LANDED``
  on contact: the down range at most ``contact_range_m``, or the descent stalled (odometry
  ``|vz| < contact_vz_mps`` after ``contact_min_s``); -> ``ABORT`` after ``touchdown_timeout_s`` or
  when the range exceeds ``touchdown_abort_range_m`` (the deck went away).
* ``LANDED``: terminal, ``motors_off = True`` on every later command.
* ``ABORT``: climb at ``abort_climb_mps`` to the hover height, then ``GOTO_HOVER`` for a retry;
  after ``max_retries`` aborts it goes to ``FAILED`` instead.
* ``FAILED``: terminal; the UAV returns to the hover point and holds there (never retries).

Robustness: every command passes :class:`deckland.control.limits.CommandLimiter` (finite, within
the limits). A non-finite or backward time stamp does not advance the mission clock (a forward
jump advances it by at most ``max_dt_s``); missing or stale odometry gives hover (zero velocity)
in the position-controlled states and keeps the last feed-forward in the final ones; NaN laser
ranges are dropouts; a tracker exception counts as no detection.

Heading: with ``estimate_heading_bias`` the reported yaw is corrected by the compass bias
estimated in flight (:mod:`deckland.control.heading`) wherever a world vector is expressed in the
heading frame (feed-forward, tracker, back-projection of the deck).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np

from deckland._validate import FloatArray, as_float_array
from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import (
    CameraPose,
    back_project_to_plane,
    camera_pose_world,
    rotate_ellipse,
)
from deckland.control.estimator import DeckVelocityEstimator, feed_forward_heading
from deckland.control.gimbal import GimbalPitchController
from deckland.control.heading import HeadingBiasConfig, HeadingBiasEstimator
from deckland.control.ibvs import IbvsController
from deckland.control.limits import CommandLimiter
from deckland.control.mux import CommandCandidates, CommandMux, CommandSource
from deckland.control.response import precompensate_command, relative_after_lag
from deckland.control.tracker import (
    goto_velocity_w,
    heading_from_world,
    line_velocity_w,
    track_command,
)
from deckland.frames import body_R_camera, camera_from_body, wrap_angle
from deckland.messages import (
    Command,
    DeckDetection,
    GimbalAngles,
    GimbalCommand,
    Observation,
    Odometry,
    VelocityCommand,
)
from deckland.mission.compensation import LatencyCompensator
from deckland.mission.config import MissionConfig, SwitchMode
from deckland.mission.landing_pose import LandingPose, features_from_ellipse, landing_pose
from deckland.mission.trigger import CameraTrigger, LaserDropTrigger, LaserTriggerEvent

__all__ = [
    "STATE_SOURCES",
    "DeckTrackerLike",
    "MissionController",
    "MissionPilot",
    "MissionState",
    "MissionTelemetry",
]

_LOG = logging.getLogger(__name__)


class MissionState(Enum):
    """Mission states (see the module docstring for the transitions)."""

    GOTO_HOVER = "goto_hover"
    WAIT_FOR_VEHICLE = "wait_for_vehicle"
    CATCH_UP = "catch_up"
    SERVO = "servo"
    BLIND_FINAL = "blind_final"
    TOUCHDOWN = "touchdown"
    LANDED = "landed"
    ABORT = "abort"
    FAILED = "failed"

    @property
    def terminal(self) -> bool:
        """Whether the mission is over (LANDED or FAILED)."""
        return self in (MissionState.LANDED, MissionState.FAILED)


#: States in which the camera is only watched for the vehicle (reduced detection rate).
_IDLE_STATES = frozenset({MissionState.GOTO_HOVER, MissionState.WAIT_FOR_VEHICLE})

#: States in which detections feed the deck-velocity estimator.
_ESTIMATING_STATES = frozenset(
    {
        MissionState.WAIT_FOR_VEHICLE,
        MissionState.CATCH_UP,
        MissionState.SERVO,
        MissionState.BLIND_FINAL,
        MissionState.TOUCHDOWN,
    }
)

#: States in which the gimbal tracks the deck.
_GIMBAL_TRACKING_STATES = frozenset(
    {MissionState.CATCH_UP, MissionState.SERVO, MissionState.BLIND_FINAL, MissionState.TOUCHDOWN}
)

#: Which control law drives the vehicle in each state.
STATE_SOURCES: dict[MissionState, CommandSource] = {
    MissionState.GOTO_HOVER: CommandSource.TRACKER,
    MissionState.WAIT_FOR_VEHICLE: CommandSource.TRACKER,
    MissionState.CATCH_UP: CommandSource.TRACKER,
    MissionState.SERVO: CommandSource.IBVS,
    MissionState.BLIND_FINAL: CommandSource.BLIND,
    MissionState.TOUCHDOWN: CommandSource.TOUCHDOWN,
    MissionState.LANDED: CommandSource.MOTORS_OFF,
    MissionState.ABORT: CommandSource.TRACKER,
    MissionState.FAILED: CommandSource.TRACKER,
}


@runtime_checkable
class DeckTrackerLike(Protocol):
    """What the mission needs from the deck detector/tracker (vision.DeckTracker satisfies it)."""

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Detect the deck in one image exposed at ``t_s``."""
        ...

    def reset(self) -> None:
        """Forget the track."""
        ...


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


#: Height-bias filter of :meth:`MissionController._correct_altitude`: innovation gate (m),
#: smallest gain, and readings needed before the correction is applied.
_ALT_BIAS_GATE_M = 1.0
_ALT_BIAS_ALPHA = 0.02
_ALT_BIAS_MIN_READINGS = 10

#: Time the blind final's correction gets before a predicted off-deck offset aborts it, s.
_BLIND_OFFSET_GRACE_S = 0.4

#: A detector result older than this no longer vouches for the deck being in view, s.
_MAX_RESULT_WAIT_S = 0.5

#: Odometry beyond these magnitudes is treated as corrupted (missing).
_MAX_POSITION_M = 1e6
_MAX_SPEED_MPS = 1e3


def _valid_odometry(odom: Odometry | None, t_s: float, timeout_s: float) -> Odometry | None:
    if odom is None:
        return None
    try:
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        angles = (float(odom.roll_rad), float(odom.pitch_rad), float(odom.yaw_rad))
        ot = float(odom.t_s)
    except (TypeError, ValueError):
        return None
    if p.shape != (3,) or v.shape != (3,):
        return None
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and all(map(math.isfinite, angles))):
        return None
    if np.max(np.abs(p)) > _MAX_POSITION_M or np.max(np.abs(v)) > _MAX_SPEED_MPS:
        return None  # physically absurd: a corrupted message
    if not math.isfinite(ot) or (math.isfinite(t_s) and t_s - ot > timeout_s):
        return None
    return odom


def _finite_t(t: object) -> float:
    """A time stamp as a float (NaN if it is not a number)."""
    try:
        return float(t)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def _valid_gimbal(g: GimbalAngles | None) -> GimbalAngles | None:
    if g is None:
        return None
    try:
        vals = (float(g.roll_rad), float(g.pitch_rad), float(g.yaw_rad))
    except (TypeError, ValueError):
        return None
    return g if all(map(math.isfinite, vals)) else None


class MissionController:
    """The landing mission: observations in, limited commands out.

    Static knowledge is explicit in the arguments: the map, vehicle and gains in ``config``, the
    camera's intrinsics and its mount position, and the deck tracker. Nothing else is read.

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
        self.latency = LatencyCompensator(self.b_t_c_m)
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
        self._ideal_camera = dataclasses.replace(camera, distortion=(0.0, 0.0, 0.0, 0.0, 0.0))
        self._h_R_virtual = body_R_camera(
            0.0, config.landing_gimbal_pitch_rad + config.gimbal_mount_pitch_offset_rad, 0.0
        )
        half_h = 0.45 * camera.height_px / camera.fy_px
        desired_y = float(np.clip(self.landing.s_star[0, 1], -half_h, half_h))
        self.gimbal_controller: GimbalPitchController = config.gimbal_controller(desired_y)
        self.limits = config.vehicle_limits()
        self.response_model = config.response_model()
        self.gains = config.tracker_gains()
        self.mux: CommandMux[MissionState] = CommandMux(STATE_SOURCES)
        self.laser_trigger = LaserDropTrigger(config.laser_trigger_config())
        self.camera_trigger = CameraTrigger(
            config.camera_trigger_detections, config.min_detection_confidence
        )
        self.estimator = DeckVelocityEstimator(config.estimator_config())
        self.heading_bias = HeadingBiasEstimator(
            HeadingBiasConfig(response_tau_s=config.velocity_response_tau_s)
        )
        self.reset()

    # --- public state -----------------------------------------------------------------------

    def reset(self) -> None:
        """Start over from GOTO_HOVER (tracker, estimator and triggers reset too)."""
        self.state = MissionState.GOTO_HOVER
        self.tries = 0
        self.aborts = 0
        self.first_detection_t_s: float | None = None
        self.last_trigger: LaserTriggerEvent | None = None
        self.limiter = CommandLimiter(self.limits, self.config.hold_last_s)
        self.estimator.reset()
        self.laser_trigger.reset()
        self.camera_trigger.reset()
        try:
            self.tracker.reset()
        except Exception:  # a faulty tracker must not stop the mission
            _LOG.exception("tracker.reset() failed")
        self._clock_s = 0.0
        self._alt_bias_m = 0.0
        self._alt_bias_n = 0
        self._idle_frames = 0
        self._last_t_s: float | None = None
        self._state_entry_s = 0.0
        self._last_det_clock_s = -math.inf
        self._result_clock_s = -math.inf
        self._result_detected = False
        self._last_features: FloatArray | None = None
        self._last_detection: DeckDetection | None = None
        self._servo: tuple[FloatArray, FloatArray] | None = None
        self._last_det_gimbal: GimbalAngles | None = None
        self._det_streak = 0
        self._gimbal_setpoint_rad = self.config.wait_gimbal_pitch_rad
        self._gimbal_track_rad = self.config.wait_gimbal_pitch_rad
        self._last_yaw_rad = self.config.road_direction_rad
        self._lidar_t_s: float | None = None
        self._last_cmd_h: FloatArray = np.zeros(4)
        self.heading_bias.reset()
        self.latency.reset()
        self._landing_streak = 0
        self._far_streak = 0
        self._telemetry: MissionTelemetry | None = None

    @property
    def telemetry(self) -> MissionTelemetry | None:
        """What happened at the last tick (None before the first)."""
        return self._telemetry

    @property
    def clock_s(self) -> float:
        """Mission clock (monotonic, advanced by the clamped observation time steps), s."""
        return self._clock_s

    # --- the tick ---------------------------------------------------------------------------

    def step(self, observation: Observation) -> Command:
        """:meth:`update` returning a :class:`deckland.messages.Command` (the sim's protocol)."""
        _, velocity, gimbal = self.update(observation)
        return Command(velocity, gimbal)

    def update(
        self, observation: Observation
    ) -> tuple[MissionState, VelocityCommand, GimbalCommand]:
        """One control tick.

        Args:
            observation: Sensor data of this tick.

        Returns:
            ``(state after the tick, velocity command in H, gimbal command)``; both commands are
            finite and within the vehicle's limits.
        """
        obs = observation
        try:
            t_s = float(obs.t_s)
        except (TypeError, ValueError):
            t_s = math.nan
        dt_s = 0.0
        if math.isfinite(t_s):
            if self._last_t_s is not None:
                dt_s = min(max(t_s - self._last_t_s, 0.0), self.config.max_dt_s)
                self._clock_s += dt_s
            self._last_t_s = t_s
        clock = self._clock_s
        odom = _valid_odometry(obs.odometry, t_s, self.config.odometry_timeout_s)
        ranges = self._ranges(obs)
        if odom is not None:
            odom = self._correct_altitude(odom, ranges)
            if self.config.estimate_heading_bias:
                self.heading_bias.update(
                    self._last_cmd_h[:2], odom.velocity_w_mps, float(odom.yaw_rad), dt_s
                )
            self._last_yaw_rad = self._yaw(odom)
            self.latency.record_odometry(
                float(odom.t_s), odom.position_w_m, odom.velocity_w_mps, self._last_yaw_rad
            )
        if obs.frame is not None:
            self.latency.record_frame(_finite_t(obs.frame.t_s), _valid_gimbal(obs.frame.gimbal))
        down_m = self._down_height_m(ranges, odom)
        detection, frame_arrived = self._detect(obs, odom, clock)
        h_deck = self._height_above_deck_m(odom, down_m)

        self._transition(obs, odom, ranges, down_m, h_deck, detection, frame_arrived, clock)

        self._gimbal_setpoint_rad = self._gimbal_pitch(odom, clock)
        candidates = self._candidates(odom, h_deck, clock)
        source, raw = self.mux.select(self.state, candidates)
        motors_off = source is CommandSource.MOTORS_OFF
        if self.config.precompensate_response and odom is not None and not motors_off:
            raw = precompensate_command(raw, odom.velocity_w_mps, self._yaw(odom),
                                        self.response_model, self.config.guidance_response_tau_s)
        velocity = self.limiter.velocity(raw, clock, motors_off=motors_off)
        self._last_cmd_h = velocity.as_array()
        gimbal = self.limiter.gimbal(self._gimbal_setpoint_rad)
        servo = self._servo
        err = float(np.linalg.norm(servo[0] - self.landing.s_star)) if servo else math.nan
        self._telemetry = MissionTelemetry(
            t_s=t_s,
            clock_s=clock,
            state=self.state,
            source=source,
            detected=detection is not None,
            feature_error_norm=err,
            deck_velocity_w_mps=self.estimator.velocity_w_mps,
            height_above_deck_m=h_deck,
            tries=self.tries,
            aborts=self.aborts,
            fallbacks=self.limiter.fallback_count,
            heading_bias_rad=self.heading_bias.bias_rad,
        )
        return self.state, velocity, gimbal

    # --- sensing ----------------------------------------------------------------------------

    @staticmethod
    def _ranges(obs: Observation) -> FloatArray:
        try:
            r = np.asarray(obs.laser_ranges_m, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            return np.full(3, np.nan)
        if r.shape != (3,):
            return np.full(3, np.nan)
        return np.where(np.isfinite(r) & (r > 0.0), r, np.nan)

    @staticmethod
    def _down_height_m(ranges: FloatArray, odom: Odometry | None) -> float:
        """Vertical distance below the down lidar (body -z), metres; NaN without a return."""
        r = float(ranges[0])
        if not math.isfinite(r):
            return math.nan
        if odom is None:
            return r
        return r * math.cos(float(odom.roll_rad)) * math.cos(float(odom.pitch_rad))

    def _lidar_over_deck(self, odom: Odometry | None, down_m: float) -> bool:
        """Whether the down lidar sees something well above the road (the deck)."""
        if not math.isfinite(down_m):
            return False
        if odom is None:
            return down_m < self.config.hover_height_m - self.config.ground_height_w_m - (
                self.config.trigger_drop_m
            )
        above_ground = float(odom.position_w_m[2]) - self.config.ground_height_w_m
        return down_m < above_ground - 0.5 * self.config.deck_height_m

    def _height_above_deck_m(self, odom: Odometry | None, down_m: float) -> float:
        if self._lidar_over_deck(odom, down_m):
            return down_m
        if odom is None:
            return math.nan
        return float(odom.position_w_m[2]) - self.config.deck_plane_z_w_m

    def _detect(
        self, obs: Observation, odom: Odometry | None, clock: float
    ) -> tuple[DeckDetection | None, bool]:
        frame = obs.frame
        if frame is None:
            return None, False
        if self.state in _IDLE_STATES:
            # Waiting for the vehicle, the deck is searched at a lower rate (a full-frame search
            # of an empty view is the costliest case of the detector).
            self._idle_frames += 1
            if (self._idle_frames - 1) % self.config.idle_detection_stride:
                return None, False
        else:
            self._idle_frames = 0
        try:
            det = self.tracker.update(frame.image, float(frame.t_s))
        except Exception:  # a detector fault is a missed frame, never a crash in flight
            _LOG.exception("deck tracker failed on frame %s", getattr(frame, "seq", "?"))
            det = None
        if det is None and getattr(self.tracker, "pending", False):
            return None, False  # a busy onboard detector: no result yet, not a miss
        self._result_clock_s = clock
        self._result_detected = False
        if det is not None and not (det.confidence >= self.config.min_detection_confidence):
            det = None
        gimbal = None
        if det is not None:
            # the angles of the detection's own frame (it may be older than this one)
            gimbal = _valid_gimbal(det.gimbal) or self.latency.gimbal_at(_finite_t(det.t_s))
            gimbal = gimbal or _valid_gimbal(frame.gimbal)
            gimbal = gimbal or _valid_gimbal(obs.gimbal)
            if gimbal is None:
                det = None
        if det is None or gimbal is None:
            self._det_streak = 0
            return None, True
        det = det.in_camera_pixels()  # OpenCV pixel centres -> the camera model's convention
        s = self.camera.pixel_to_normalized(det.features_px)
        if not np.all(np.isfinite(s)):
            self._det_streak = 0
            return None, True
        self._det_streak += 1
        self._result_detected = True
        self._last_features = s
        self._last_detection = det
        self._last_det_gimbal = gimbal
        self._servo = self._servo_features()
        self._last_det_clock_s = clock
        self._gimbal_track_rad = self.gimbal_controller.command(float(s[0, 1]), gimbal.pitch_rad)
        if odom is not None and self.state in _ESTIMATING_STATES:
            self._update_estimator(det, gimbal, odom)
        return det, True

    def _yaw(self, odom: Odometry) -> float:
        """Reported yaw corrected by the estimated compass bias, radians."""
        return float(odom.yaw_rad) - self.heading_bias.bias_rad

    def _camera_gimbal(self, gimbal: GimbalAngles) -> GimbalAngles:
        """Angles of the optical axis (reported gimbal angles + the mount pitch offset)."""
        return GimbalAngles(
            gimbal.roll_rad,
            gimbal.pitch_rad + self.config.gimbal_mount_pitch_offset_rad,
            gimbal.yaw_rad,
        )

    def _update_estimator(self, det: DeckDetection, gimbal: GimbalAngles, odom: Odometry) -> None:
        """Feed the deck's position measured in this detection to the velocity estimator."""
        dt = min(max(float(det.t_s) - float(odom.t_s), -0.5), 0.5)
        if not math.isfinite(dt):
            return
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        p_exp = p + np.asarray(odom.velocity_w_mps, dtype=np.float64) * dt
        yaw = self._yaw(odom)
        then = self.latency.pose_at(float(det.t_s)) if self.config.compensate_latency else None
        if then is not None:  # the UAV's own pose when the frame was exposed
            p_exp, yaw = then
        try:
            pose = camera_pose_world(
                p_exp, odom.roll_rad, odom.pitch_rad, yaw,
                self._camera_gimbal(gimbal), self.b_t_c_m,
            )
            deck_w = self._deck_position_w(det, pose)
        except ValueError:
            return
        if deck_w is not None and np.all(np.isfinite(deck_w)):
            self.estimator.update(deck_w[:2], float(det.t_s))

    def _deck_position_w(self, det: DeckDetection, pose: CameraPose) -> FloatArray | None:
        """The deck centre in ENU from one detection (None if not measurable).

        The ray through the ellipse centre meets the deck plane, at the known deck height, seen
        from the (lidar-corrected) odometry height. Subclasses measure it differently.
        """
        return back_project_to_plane(
            self.camera, det.center_px, pose, self.config.deck_plane_z_w_m
        )

    # --- the state machine ------------------------------------------------------------------

    def _enter(self, state: MissionState, clock: float) -> None:
        if state is not self.state:
            _LOG.info("mission: %s -> %s at clock %.3f s", self.state.name, state.name, clock)
        self.state = state
        self._state_entry_s = clock
        if state is MissionState.WAIT_FOR_VEHICLE:
            self.laser_trigger.reset()
            self.camera_trigger.reset()
            self.estimator.reset()
        elif state is MissionState.CATCH_UP:
            self.tries += 1
            self._det_streak = 0
        elif state is MissionState.SERVO:
            self._last_det_clock_s = max(self._last_det_clock_s, clock - 1e-9)
        elif state is MissionState.ABORT:
            self.aborts += 1

    def _transition(
        self,
        obs: Observation,
        odom: Odometry | None,
        ranges: FloatArray,
        down_m: float,
        h_deck: float,
        detection: DeckDetection | None,
        frame_arrived: bool,
        clock: float,
    ) -> None:
        cfg = self.config
        st = self.state
        in_state_s = clock - self._state_entry_s
        self._update_lidar_streaks(obs, odom, down_m)
        landing_height = self._landing_streak >= cfg.lidar_confirm_readings
        if st is MissionState.GOTO_HOVER:
            if odom is not None and self._at_hover(odom):
                self._enter(MissionState.WAIT_FOR_VEHICLE, clock)
        elif st is MissionState.WAIT_FOR_VEHICLE:
            fired = False
            event = self.laser_trigger.update(ranges, obs.laser_t_s)
            if event is not None:
                self.last_trigger = event
                fired = True
                _LOG.info("laser trigger: %s dropped %.2f -> %.2f m",
                          event.laser_name, event.baseline_m, event.range_m)
            if frame_arrived and cfg.camera_trigger and self.camera_trigger.update(detection):
                fired = True
            if fired:
                if self.first_detection_t_s is None and math.isfinite(float(obs.t_s)):
                    self.first_detection_t_s = float(obs.t_s)
                if event is not None and odom is not None and self.estimator.n_updates == 0:
                    self._seed_from_laser(event, odom, float(obs.t_s))
                self._enter(MissionState.CATCH_UP, clock)
        elif st is MissionState.CATCH_UP:
            if cfg.switch_mode is SwitchMode.TIME:
                if in_state_s >= cfg.catch_up_time_s:
                    self._enter(MissionState.SERVO, clock)
            elif (
                self._det_streak >= cfg.vision_switch_detections
                and detection is not None
                and self._deck_within(odom, h_deck, cfg.vision_switch_slope)
            ):
                self._enter(MissionState.SERVO, clock)
            elif in_state_s >= cfg.catch_up_timeout_s:
                self._enter(MissionState.ABORT, clock)
        elif st is MissionState.SERVO:
            lost_s = self._lost_s(clock)
            low = math.isfinite(h_deck) and h_deck < cfg.safe_height_m
            if landing_height:
                self._enter(MissionState.TOUCHDOWN, clock)
            elif low and lost_s > cfg.low_loss_timeout_s:
                self._enter(MissionState.BLIND_FINAL, clock)
            elif not low and lost_s > cfg.loss_timeout_s:
                self._enter(MissionState.ABORT, clock)
            elif in_state_s > cfg.servo_timeout_s:
                self._enter(MissionState.ABORT, clock)
            elif not low and self._vehicle_turning():
                self._enter(MissionState.ABORT, clock)
        elif st is MissionState.BLIND_FINAL:
            if landing_height:
                self._enter(MissionState.TOUCHDOWN, clock)
            elif detection is not None:
                self._enter(MissionState.SERVO, clock)
            elif in_state_s > cfg.blind_final_duration_s:
                self._enter(MissionState.ABORT, clock)
            elif (
                in_state_s > _BLIND_OFFSET_GRACE_S
                and self._predicted_offset_m(odom) > cfg.blind_final_max_offset_m
            ):
                self._enter(MissionState.ABORT, clock)  # still off the deck: do not land blind
        elif st is MissionState.TOUCHDOWN:
            if self._contact(odom, ranges, in_state_s):
                self._enter(MissionState.LANDED, clock)
            elif in_state_s > cfg.touchdown_timeout_s:
                self._enter(MissionState.ABORT, clock)
            elif self._far_streak >= cfg.lidar_confirm_readings:
                self._enter(MissionState.ABORT, clock)
        elif st is MissionState.ABORT:
            if odom is not None and float(odom.position_w_m[2]) >= (
                cfg.hover_height_m - cfg.hover_tolerance_m
            ):
                if self.aborts > cfg.max_retries:
                    self._enter(MissionState.FAILED, clock)
                else:
                    self._enter(MissionState.GOTO_HOVER, clock)

    def _lost_s(self, clock: float) -> float:
        """Time the deck has been lost, s (0 while the newest, recent detector result found it)."""
        if self._result_detected and clock - self._result_clock_s <= _MAX_RESULT_WAIT_S:
            return 0.0
        return clock - self._last_det_clock_s

    def _update_lidar_streaks(self, obs: Observation, odom: Odometry | None, down_m: float) -> None:
        """Count consecutive *new* down-lidar readings at landing height / beyond abort range.

        One spurious short return must not start TOUCHDOWN, so both need
        ``lidar_confirm_readings`` consecutive readings; dropouts (NaN) are neutral.
        """
        try:
            t_l = float(obs.laser_t_s)
        except (TypeError, ValueError):
            return
        if not math.isfinite(t_l) or (self._lidar_t_s is not None and t_l == self._lidar_t_s):
            return
        self._lidar_t_s = t_l
        if not math.isfinite(down_m):
            return
        cfg = self.config
        if self._lidar_over_deck(odom, down_m) and down_m <= cfg.lidar_landing_height_m:
            self._landing_streak += 1
        else:
            self._landing_streak = 0
        self._far_streak = self._far_streak + 1 if down_m > cfg.touchdown_abort_range_m else 0

    def _seed_from_laser(self, event: LaserTriggerEvent, odom: Odometry, t_s: float) -> None:
        """Rough deck position when a laser fires: its hit point, moved back to the deck."""
        cfg = self.config
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        yaw = self._yaw(odom)
        h = max(float(p[2]) - cfg.deck_plane_z_w_m, 0.0)
        side = (0.0, 1.0, -1.0)[event.laser_index]
        lateral = side * h * math.tan(cfg.laser_tilt_rad)
        hit = p[:2] + lateral * np.array([-math.sin(yaw), math.cos(yaw)])
        d = np.array([math.cos(cfg.road_direction_rad), math.sin(cfg.road_direction_rad)])
        self.estimator.seed(hit - cfg.front_to_deck_m * d, t_s, cfg.trigger_position_sigma_m)

    def _at_hover(self, odom: Odometry) -> bool:
        cfg = self.config
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        dxy = math.hypot(p[0] - cfg.hover_point_w_m[0], p[1] - cfg.hover_point_w_m[1])
        return (
            dxy <= cfg.hover_tolerance_m
            and abs(p[2] - cfg.hover_height_m) <= cfg.hover_tolerance_m
            and float(np.linalg.norm(v)) <= cfg.hover_speed_tolerance_mps
            and abs(wrap_angle(self._yaw(odom) - cfg.road_direction_rad)) < math.radians(10)
        )

    def _vehicle_turning(self) -> bool:
        v = self.estimator.velocity_w_mps
        if self.estimator.n_updates < 5 or math.hypot(v[0], v[1]) < 1.0:
            return False
        course = math.atan2(v[1], v[0])
        return abs(wrap_angle(course - self.config.road_direction_rad)) > self.config.turn_abort_rad

    def _contact(self, odom: Odometry | None, ranges: FloatArray, in_state_s: float) -> bool:
        """Touching (down range at most ``contact_range_m``) or the descent has stalled."""
        cfg = self.config
        r = float(ranges[0])
        touching = math.isfinite(r) and r <= cfg.contact_range_m
        stalled = (
            odom is not None
            and in_state_s >= cfg.contact_min_s
            and abs(float(odom.velocity_w_mps[2])) < cfg.contact_vz_mps
        )
        return touching or stalled

    # --- the control laws -------------------------------------------------------------------

    def _feed_forward(self) -> FloatArray:
        return feed_forward_heading(self.estimator.velocity_w_mps, self._last_yaw_rad)

    def _servo_features(self) -> tuple[FloatArray, FloatArray] | None:
        """``(s, h_R_c)``: the features to servo on and the orientation of their camera in H.

        With ``servo_virtual_camera`` the detected ellipse is de-rotated into a virtual camera
        with the landing pose's gimbal angles (exact for a pure rotation), so the gimbal's
        tracking does not hide the vehicle's position error from IBVS; otherwise (or if the
        de-rotation fails) the detected features with the real camera's angles are used.
        """
        s = self._last_features
        g = self._last_det_gimbal
        if s is None or g is None:
            return None
        cg = self._camera_gimbal(g)
        h_R_c = body_R_camera(cg.roll_rad, cg.pitch_rad, cg.yaw_rad)
        det = self._last_detection
        if self.config.servo_virtual_camera and det is not None:
            try:
                v_R_c = self._h_R_virtual.T @ h_R_c
                ell = rotate_ellipse(
                    self.camera, det.center_px, det.axes_px, det.angle_deg, v_R_c
                )
                if ell is not None:
                    s_v = features_from_ellipse(ell, self._ideal_camera)
                    if np.all(np.isfinite(s_v)):
                        return s_v, self._h_R_virtual
            except (ValueError, np.linalg.LinAlgError):
                pass
        return s, h_R_c

    def _ibvs(self, clock: float, h_deck: float) -> FloatArray:
        """IBVS + feed-forward on fresh features; the vehicle's velocity at constant height else.

        With ``compensate_latency`` the features are first propagated from their frame's
        exposure to this tick (:class:`deckland.mission.compensation.LatencyCompensator`).
        """
        ff = self._feed_forward()
        if clock - self._last_det_clock_s > self.config.feature_hold_s:
            return ff
        servo = self._servo
        if servo is None:
            return ff
        s, h_R_c = servo
        det = self._last_detection
        if self.config.compensate_latency and det is not None and self._last_t_s is not None:
            s = self.latency.propagate(
                s, h_R_c, float(det.t_s), self._last_t_s, self.estimator.velocity_w_mps, h_deck
            )
        c_R_b, c_t_b_m = camera_from_body(h_R_c, self.b_t_c_m)
        try:
            return self.ibvs.command(s, c_R_b, c_t_b_m, ff)
        except ValueError:
            return ff

    def _deck_relative_w(self, odom: Odometry | None, horizon_s: float = 0.0) -> FloatArray | None:
        """(2,) predicted deck position minus the UAV's, ENU metres (None if unknown).

        ``horizon_s > 0``: that much later, the UAV following the last command through its
        velocity response (:func:`deckland.control.response.relative_after_lag`).
        """
        if odom is None or self._last_t_s is None:
            return None
        deck = self.estimator.position_w_m(self._last_t_s)
        if deck is None or not np.all(np.isfinite(deck)):
            return None
        rel = np.asarray(deck - np.asarray(odom.position_w_m, dtype=np.float64)[:2])
        if horizon_s > 0.0:
            rel = relative_after_lag(rel, self.estimator.velocity_w_mps, odom.velocity_w_mps,
                                     self._last_cmd_h, self._yaw(odom), self.response_model,
                                     horizon_s)
        return rel

    def _correct_altitude(self, odom: Odometry, ranges: FloatArray) -> Odometry:
        """Odometry with its height corrected by the down lidar's view of the road.

        GPS/barometric height drifts by a metre or more; the back-projection of the deck and
        the height above it scale with that error. While the UAV flies over the road
        (GOTO_HOVER, WAIT_FOR_VEHICLE) the down lidar measures the height above the road, so
        the height bias is tracked there (a low-pass filter, returns more than
        ``_ALT_BIAS_GATE_M`` from the current estimate, e.g. the vehicle passing, are ignored)
        and removed from every odometry message.
        """
        if self.state in (MissionState.GOTO_HOVER, MissionState.WAIT_FOR_VEHICLE):
            down = self._down_height_m(ranges, odom)
            if math.isfinite(down):
                lidar_z = self.config.ground_height_w_m + down - self.config.laser_mount_z_m
                bias = float(odom.position_w_m[2]) - lidar_z
                if self._alt_bias_n == 0:
                    self._alt_bias_m, self._alt_bias_n = bias, 1
                elif abs(bias - self._alt_bias_m) < _ALT_BIAS_GATE_M:
                    self._alt_bias_n += 1
                    k = max(1.0 / self._alt_bias_n, _ALT_BIAS_ALPHA)
                    self._alt_bias_m += k * (bias - self._alt_bias_m)
        if self._alt_bias_n < _ALT_BIAS_MIN_READINGS:
            return odom
        p = np.asarray(odom.position_w_m, dtype=np.float64).copy()
        p[2] -= self._alt_bias_m
        return dataclasses.replace(odom, position_w_m=p)

    def _blind_correction(self, odom: Odometry | None) -> FloatArray:
        """Horizontal correction toward the predicted deck centre in the blind final (H frame).

        The deck-velocity estimator keeps predicting the deck's position from its last
        detections (constant velocity); steering toward that prediction keeps the blind final
        over the deck instead of only matching the vehicle's velocity.
        """
        out = np.zeros(4)
        rel = self._deck_relative_w(odom)
        if odom is None or rel is None:
            return out
        corr_w = np.array([*(self.config.blind_position_gain_per_s * rel), 0.0])
        out[:3] = heading_from_world(corr_w, self._yaw(odom))
        return out

    def _predicted_offset_m(self, odom: Odometry | None) -> float:
        """Predicted horizontal distance from the UAV to the deck centre, metres (0 if unknown).

        Unknown counts as 0 so that missing estimates never block the blind final by
        themselves; the blind final's own timeout still bounds it.
        """
        rel = self._deck_relative_w(odom)
        return 0.0 if rel is None else float(np.hypot(*rel))

    def _gimbal_pitch(self, odom: Odometry | None, clock: float) -> float:
        """Gimbal pitch set-point for the current state."""
        cfg = self.config
        st = self.state
        if st is MissionState.LANDED:
            return self._gimbal_setpoint_rad
        if st not in _GIMBAL_TRACKING_STATES:
            return cfg.wait_gimbal_pitch_rad
        if clock - self._last_det_clock_s <= cfg.loss_timeout_s:
            return self._gimbal_track_rad
        if st is not MissionState.CATCH_UP and st is not MissionState.SERVO:
            return self._gimbal_track_rad
        rel = self._deck_relative_w(odom)
        if rel is None or odom is None:
            return cfg.catch_up_gimbal_pitch_rad if st is MissionState.CATCH_UP else (
                self._gimbal_track_rad
            )
        # point the optical axis at the predicted deck (in the heading frame's x-z plane)
        yaw = self._yaw(odom)
        ahead = math.cos(yaw) * rel[0] + math.sin(yaw) * rel[1]
        cam_z = float(odom.position_w_m[2]) + float(self.b_t_c_m[2]) - cfg.deck_plane_z_w_m
        pitch = math.atan2(max(cam_z, 0.1), ahead - float(self.b_t_c_m[0]))
        return self.gimbal_controller.clamp(pitch - cfg.gimbal_mount_pitch_offset_rad)

    def _catch_up_velocity_w(self, odom: Odometry) -> FloatArray:
        """Fly toward a point ``catch_up_standoff_m`` behind the predicted deck, along the road.

        The velocity is the deck's plus a proportional correction; the along-road speed is capped
        at the deck's speed + ``catch_up_speed_margin_mps`` (and never backwards), the height
        held at the hover height. Without any deck position: straight along the road at the
        capped speed (Hoffmann line through the hover point).
        """
        cfg = self.config
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        v_deck = self.estimator.velocity_w_mps
        speed_cap = float(np.hypot(*v_deck)) + cfg.catch_up_speed_margin_mps
        hover_w = np.array([cfg.hover_point_w_m[0], cfg.hover_point_w_m[1], cfg.hover_height_m])
        rel = self._deck_relative_w(odom)
        if rel is None:
            return line_velocity_w(
                p, hover_w, cfg.road_direction_rad, speed_cap, cfg.hover_height_m, self.gains
            )
        d = np.array([math.cos(cfg.road_direction_rad), math.sin(cfg.road_direction_rad)])
        n = np.array([-d[1], d[0]])
        aim = rel - cfg.catch_up_standoff_m * d
        v = v_deck + cfg.catch_up_gain_per_s * aim
        along = min(max(float(v @ d), 0.0), speed_cap)
        across = float(np.clip(v @ n, -speed_cap, speed_cap))
        out = np.zeros(3)
        out[:2] = along * d + across * n
        out[2] = self.gains.vertical_gain_per_s * (cfg.hover_height_m - float(p[2]))
        return out

    def _deck_within(
        self, odom: Odometry | None, h_deck: float, slope: float, horizon_s: float = 0.0
    ) -> bool:
        """Whether the deck is estimated within ``0.3 m + slope * h_deck`` horizontally.

        True when the distance or the height is unknown (the check only ever delays).
        ``horizon_s``: judge the relative position predicted that much later.
        """
        rel = self._deck_relative_w(odom, horizon_s)
        if rel is None or not math.isfinite(h_deck):
            return True
        return float(np.hypot(*rel)) <= 0.3 + slope * max(h_deck, 0.0)

    def _descent_guard(self, v: FloatArray, odom: Odometry | None, h_deck: float) -> FloatArray:
        """No descent in SERVO while the deck is estimated far to the side (outside the cone).

        The cone was tuned on the nominal vehicle; a slower one is judged where it will be after
        its extra response lag (``velocity_response_tau_s - guidance_response_tau_s``).
        """
        cfg = self.config
        horizon = max(cfg.velocity_response_tau_s - cfg.guidance_response_tau_s, 0.0)
        if v[2] >= 0.0 or self._deck_within(odom, h_deck, cfg.descent_cone_slope, horizon):
            return v
        out = v.copy()
        out[2] = 0.0
        return out

    def _candidates(self, odom: Odometry | None, h_deck: float, clock: float) -> CommandCandidates:
        cfg = self.config
        st = self.state
        ff = self._feed_forward()
        if st is MissionState.SERVO:
            return CommandCandidates(
                ibvs=self._descent_guard(self._ibvs(clock, h_deck), odom, h_deck)
            )
        if st is MissionState.BLIND_FINAL:
            blind = ff + self._blind_correction(odom)
            blind[2] -= cfg.blind_descent_mps
            return CommandCandidates(blind=blind)
        if st is MissionState.TOUCHDOWN:
            return CommandCandidates(
                touchdown=ff + np.array([0.0, 0.0, -cfg.touchdown_descent_mps, 0.0])
            )
        if st is MissionState.LANDED:
            return CommandCandidates()
        if odom is None:  # position-controlled states need odometry: hover in place
            return CommandCandidates()
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        yaw = self._yaw(odom)
        hover_w = np.array([cfg.hover_point_w_m[0], cfg.hover_point_w_m[1], cfg.hover_height_m])
        if st is MissionState.CATCH_UP:
            v_w = self._catch_up_velocity_w(odom)
        elif st is MissionState.ABORT:
            v_w = np.array([0.0, 0.0, cfg.abort_climb_mps])
        else:  # GOTO_HOVER, WAIT_FOR_VEHICLE, FAILED
            v_w = goto_velocity_w(p, hover_w, self.gains)
        return CommandCandidates(
            tracker=track_command(v_w, yaw, cfg.road_direction_rad, self.gains)
        )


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
