"""The mission's belief: observations in, one estimate of the UAV and the deck out.

:class:`MissionBelief` is the mission's only state estimator (as ArduPilot keeps
``AC_PrecLand``'s estimator apart from the land mode). Per tick, :meth:`MissionBelief.observe`

* conditions the sensors: the time stamp (a non-finite or backward stamp does not advance the
  mission clock; a forward jump advances it by at most ``max_dt_s``), the odometry (missing,
  stale, non-finite or absurd messages are dropped), the laser ranges (NaN = no return);
* corrects the odometry (:class:`deckland.mission.odometry.OdometryConditioner`, the UAV's
  own state): the height bias learnt from the down lidar over the road, the compass bias from
  the course flown, compass and velocity-bias steps taken out, and the UAV dead-reckoned in a
  landing frame (the deck is measured relative to the UAV, so keeping its track there removes
  the GPS wander from the deck's velocity, the feed-forward and the blind final's prediction);
* runs the deck detector on an arriving frame (at a reduced rate while searching), pairs the
  detection with its own frame's gimbal angles, measures the deck's position from it
  (back-projection onto the deck plane, or an injected measurement) and feeds the deck's track
  (:class:`deckland.mission.deck_track.DeckTrack`: its velocity filter, path fit, place on the
  road map and feed-forward trim);
* estimates the height above the deck and counts the down lidar's consecutive new readings at
  the landing height / beyond the abort range
  (:class:`deckland.mission.deck_height.DeckHeightEstimator`: the lidar's height over the
  deck, the ring's apparent size's off it; either back-projects the detections);

and returns a frozen :class:`Belief`: the deck's predicted position, velocity and relative
position (also after the vehicle's response lag), the height above the deck, the servo
features propagated to the tick (:class:`deckland.mission.compensation.LatencyCompensator`),
the newest detection's centre row propagated to the tick (the gimbal points by it), and how
long the deck has been lost. The mode logic may ask it to forget the deck track, to seed it
from a laser trigger, or to restart the detection streak; :meth:`MissionBelief.estimate` then
gives the updated estimate.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from deckland._validate import FloatArray
from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import (
    CameraPose,
    back_project_to_plane,
    camera_pose_world,
    circle_center_px,
    down_lidar_spot_deck_m,
    ellipse_leaves_frame,
    rotate_ellipse,
)
from deckland.control.estimator import INNOVATION_GATE_D2, DeckVelocityEstimator
from deckland.control.guidance import (
    DECK_SPEED_MEASURED_UPDATES,
    ServoFeatures,
    blind_contact_time_s,
)
from deckland.control.heading import HeadingBiasEstimator
from deckland.control.response import relative_after_lag
from deckland.frames import body_R_camera
from deckland.messages import DeckDetection, GimbalAngles, Observation, Odometry
from deckland.mission.approach import ApproachEstimate, RoadWatch
from deckland.mission.compensation import LatencyCompensator
from deckland.mission.config import MissionConfig
from deckland.mission.deck_height import DeckHeightEstimator
from deckland.mission.deck_track import DeckTrack
from deckland.mission.landing_pose import features_from_ellipse
from deckland.mission.odometry import (
    OdometryConditioner,
    fusable_detection,
)
from deckland.mission.path import DeckPathEstimator
from deckland.mission.trigger import LaserTriggerEvent

__all__ = [
    "Belief",
    "DeckMeasurement",
    "DeckTrackerLike",
    "MissionBelief",
    "plane_deck_position_w",
    "valid_gimbal",
]

#: Smallest factor of the deck filter's position sigma at close range
#: (``estimator_sigma_height_m``).
_MIN_HEIGHT_SIGMA_SCALE = 0.2

_LOG = logging.getLogger(__name__)


def height_sigma_scale(height_m: float, ref_height_m: float) -> float:
    """Factor of the deck filter's position sigma at ``height_m`` above the deck.

    The back-projection's error grows with the range: close over the deck a detection fixes
    the deck to centimetres (and the filter then follows its velocity through a curve or a
    sway). ``height / ref`` below ``ref_height_m``, at least :data:`_MIN_HEIGHT_SIGMA_SCALE`;
    1 above it, for an unknown height, or with ``ref_height_m`` 0 (off).
    """
    if not (ref_height_m > 0.0 and math.isfinite(height_m)):
        return 1.0
    return min(max(height_m / ref_height_m, _MIN_HEIGHT_SIGMA_SCALE), 1.0)

#: A detector result older than this no longer vouches for the deck being in view, s.
_MAX_RESULT_WAIT_S = 0.5

#: Detections a deck track needs before a contradicting one is rejected as another object.
_MIN_TRACK_UPDATES = 5

#: Uncertainty of the deck's position seeded from the vehicle's far track, metres.
_APPROACH_POSITION_SIGMA_M = 1.5
#: The road watch goes on into the catch-up while the UAV is slower than this, m/s.
_ROAD_WATCH_MAX_SPEED_MPS = 0.2
#: Uncertainty of the velocity seeded from it, m/s (the far track's speed error on 30
#: highway trials at 50 km/h: mean +0.4, standard deviation 1.7, -2.3 to +4.8 m/s).
_APPROACH_VELOCITY_SIGMA_MPS = 2.0
#: (Seeding a discounted speed, so that a deck estimated too fast is not outrun unseen, was
#: tried: 1.5 and 3.0 m/s below the far track's landed fewer of 30 trials at 50 km/h, 3.0 m/s
#: 2 instead of 11: a deck estimated too slow passes under the UAV and is lost from view.)

#: Measures the deck centre in ENU from a detection and the camera's pose (None: not measurable).
DeckMeasurement = Callable[[DeckDetection, CameraPose], "FloatArray | None"]


@runtime_checkable
class DeckTrackerLike(Protocol):
    """What the mission needs from the deck detector/tracker (vision.DeckTracker satisfies it)."""

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        """Detect the deck in one image exposed at ``t_s``."""
        ...

    def reset(self) -> None:
        """Forget the track."""
        ...


def finite_t(t: object) -> float:
    """A time stamp as a float (NaN if it is not a number)."""
    try:
        return float(t)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def valid_gimbal(g: GimbalAngles | None) -> GimbalAngles | None:
    """``g`` if its three angles are finite numbers, else None."""
    if g is None:
        return None
    try:
        vals = (float(g.roll_rad), float(g.pitch_rad), float(g.yaw_rad))
    except (TypeError, ValueError):
        return None
    return g if all(map(math.isfinite, vals)) else None


def image_fingerprint(image: object) -> bytes | None:
    """A digest of a frame's pixels (every 7th row and column) and shape; None if unreadable.

    A real camera's noise changes nearly every pixel between exposures: two frames with the same
    fingerprint under different time stamps are the same picture delivered again (a frozen
    camera or a stuck video pipeline).
    """
    try:
        a = np.asarray(image)
        sample = np.ascontiguousarray(a[::7, ::7]) if a.ndim >= 2 else np.ascontiguousarray(a)
        digest = hashlib.blake2b(sample.tobytes(), digest_size=16).digest()
    except (TypeError, ValueError, IndexError):
        return None
    return digest + repr(a.shape).encode("ascii")


def sanitized_ranges(obs: Observation) -> FloatArray:
    """(3,) laser ranges of ``obs`` (down, left, right), metres; NaN for no or invalid return."""
    try:
        r = np.asarray(obs.laser_ranges_m, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return np.full(3, np.nan)
    if r.shape != (3,):
        return np.full(3, np.nan)
    return np.where(np.isfinite(r) & (r > 0.0), r, np.nan)


def plane_deck_position_w(
    camera: PinholeCamera, det: DeckDetection, pose: CameraPose, deck_plane_z_w_m: float
) -> FloatArray | None:
    """The deck centre in ENU: the ray through the image of the circle's centre meets its plane.

    The image of the centre is the pole of the deck plane's vanishing line with respect to the
    detected ellipse (:func:`deckland.control.deck_geometry.circle_center_px`), not the
    ellipse's centre, which lies nearer the camera (about 7 cm for a 1.2 m circle 3 m ahead
    from 2.5 m up). Should the pole be unusable (not finite, or farther from the ellipse's
    centre than a quarter of its minor axis) the ellipse's centre is used.

    Args:
        camera: The camera's intrinsics.
        det: The detection (camera-model pixels).
        pose: The camera's pose in ENU when its frame was exposed.
        deck_plane_z_w_m: ENU z of the deck's surface (the known deck height), metres.

    Returns:
        (3,) the deck centre, ENU metres, or None if the ray misses the plane.
    """
    pixel = np.asarray(det.center_px, dtype=np.float64)
    try:
        pole = circle_center_px(camera, det.center_px, det.axes_px, det.angle_deg, pose.w_R_c)
    except (ValueError, np.linalg.LinAlgError):
        pole = None
    if pole is not None and float(np.hypot(*(pole - pixel))) <= 0.25 * float(min(det.axes_px)):
        pixel = pole
    return back_project_to_plane(camera, pixel, pose, deck_plane_z_w_m)


@dataclass(frozen=True)
class Belief:
    """The mission's estimate at one tick (frames: ENU unless named; H = heading frame).

    Attributes:
        t_s: Observation time, seconds (NaN if the stamp was not a number).
        clock_s: Mission clock, seconds.
        odometry: Valid odometry, height corrected by the lidar (None if missing or stale).
        yaw_rad: UAV yaw corrected by the compass bias (the last known one), radians.
        ranges_m: (3,) laser ranges (down, left, right), metres, NaN = no return.
        laser_t_s: Time stamp of the ranges, seconds (NaN if none).
        down_m: Vertical distance below the down lidar, metres (NaN without a return).
        lidar_over_deck: Whether the down lidar sees something well above the road.
        height_above_deck_m: Body height above the deck (lidar over the deck, else odometry;
            NaN if unknown), metres.
        detection: This tick's accepted deck detection (camera-model pixels), or None.
        detection_s: (5, 2) its normalized features, or None.
        detection_gimbal: The gimbal angles of its frame, or None.
        frame_arrived: Whether a detector result arrived this tick (found or not).
        detection_streak: Consecutive frames with an accepted detection.
        lost_s: Time the deck has been lost, s (0 while the newest recent result found it).
        since_detection_s: Mission time since the last accepted detection, s (inf if none).
        deck_velocity_w_mps: (2,) estimated deck velocity, m/s (the prior before detections).
        deck_updates: Detections fused into the deck estimate since its last reset.
        deck_relative_w_m: (2,) predicted deck centre minus the UAV, metres (None if unknown).
        deck_relative_lagged_w_m: (2,) the same after the vehicle's extra response lag
            (``velocity_response_tau_s - guidance_response_tau_s``), the last command held.
        deck_relative_velocity_w_mps: (2,) deck velocity minus the UAV's (odometry), m/s
            (None without odometry).
        servo: The newest servo features (None before any detection).
        servo_fresh: Whether they are at most ``feature_hold_s`` old.
        landing_streak: Consecutive new down-lidar readings at the landing height over the deck.
        far_streak: Consecutive new down-lidar readings beyond ``touchdown_abort_range_m``.
        heading_bias_rad: Estimated compass bias (reported minus true yaw), radians.
        deck_yaw_rate_radps: The deck's estimated turn rate (:mod:`deckland.mission.path`; 0
            until its fit is ready or while it diverges), rad/s.
        deck_velocity_ff_w_mps: (2,) with intercept guidance, the deck's velocity after the
            vehicle's response lag on its estimated turn (the feed-forward through curves);
            None otherwise (the feed-forward is then ``deck_velocity_w_mps``).
        detection_row_now: With latency compensation, ``(y_norm, gimbal_pitch_rad)``: the
            newest detection's deck-centre row in its own (real) camera propagated from its
            frame's exposure to the tick, and the gimbal pitch of that frame (what the gimbal
            controller points by, every tick); None without compensation, without a
            detection in the last ``loss_timeout_s``, or if it cannot be propagated.
        deck_track_diverged: Whether the deck's path fit (:mod:`deckland.mission.path`) has
            diverged: its recent measurements jump away from its prediction (a distractor, a
            wrong association, noise); the mission aborts and retries rather than chase it.
        deck_road_velocity_w_mps: (2,) with a road map, the deck's speed along the road in the
            road's direction where the deck will be after the vehicle's response lag (its
            velocity across the road, a driver's wander that does not last, left out): the
            feed-forward of the blind final and touchdown. None without a map or a deck track.
        deck_road_heading_rad: With a road map, the road's direction at the deck's predicted
            position (ENU yaw), radians (what "the vehicle turning off the road" is judged
            against); None without a map or a deck track.
        approach: With ``approach_detection``, the approaching vehicle's front tracked far up
            the road while waiting (:mod:`deckland.mission.approach`); None otherwise.
        deck_velocity_sigma_mps: Standard deviation of the deck's estimated velocity (per
            axis, the filter's covariance), m/s.
        landing_curve_change_per_m: With a road map, how much the road's curvature changes
            where the deck drives during the rest of the landing (from the lower of the
            height above the deck and ``safe_height_m``: the blind descent and touchdown at
            the deck's speed), ``curve_margin_m`` before and after
            (:meth:`deckland.mission.deck_track.DeckTrack.road_curvature_bounds_per_m`), 1/m;
            0 without a map or a track.
        landing_curvature_per_m: The road's largest curvature (absolute) over the same
            stretch, 1/m; 0 without a map or a track.
        height_from_odometry: Whether ``height_above_deck_m`` is the odometry's alone: the
            down lidar's spot beyond the deck's edge for longer than ``lidar_hold_s`` (the UAV
            tilted beside the deck), so it errs by the GPS height's few tenths of a metre.
    """

    t_s: float
    clock_s: float
    odometry: Odometry | None
    yaw_rad: float
    ranges_m: FloatArray
    laser_t_s: float
    down_m: float
    lidar_over_deck: bool
    height_above_deck_m: float
    detection: DeckDetection | None
    detection_s: FloatArray | None
    detection_gimbal: GimbalAngles | None
    frame_arrived: bool
    detection_streak: int
    lost_s: float
    since_detection_s: float
    deck_velocity_w_mps: FloatArray
    deck_updates: int
    deck_relative_w_m: FloatArray | None
    deck_relative_lagged_w_m: FloatArray | None
    deck_relative_velocity_w_mps: FloatArray | None
    servo: ServoFeatures | None
    servo_fresh: bool
    landing_streak: int
    far_streak: int
    heading_bias_rad: float
    deck_yaw_rate_radps: float = 0.0
    deck_velocity_ff_w_mps: FloatArray | None = None
    detection_row_now: tuple[float, float] | None = None
    deck_track_diverged: bool = False
    deck_road_velocity_w_mps: FloatArray | None = None
    deck_road_heading_rad: float | None = None
    approach: ApproachEstimate | None = None
    deck_velocity_sigma_mps: float = 0.0
    landing_curve_change_per_m: float = 0.0
    landing_curvature_per_m: float = 0.0
    height_from_odometry: bool = False

    @property
    def position_w_m(self) -> FloatArray | None:
        """(3,) corrected UAV position, metres (None without odometry)."""
        if self.odometry is None:
            return None
        return np.asarray(self.odometry.position_w_m, dtype=np.float64)

    @property
    def velocity_w_mps(self) -> FloatArray | None:
        """(3,) UAV velocity, m/s (None without odometry)."""
        if self.odometry is None:
            return None
        return np.asarray(self.odometry.velocity_w_mps, dtype=np.float64)

    @property
    def servo_features(self) -> ServoFeatures | None:
        """The servo features if fresh, else None (what IBVS may servo on)."""
        return self.servo if self.servo_fresh else None

    @property
    def deck_offset_m(self) -> float:
        """Predicted horizontal distance from the UAV to the deck centre, metres (0 if unknown).

        Unknown counts as 0 so that missing estimates never block anything by themselves.
        """
        rel = self.deck_relative_w_m
        return 0.0 if rel is None else float(np.hypot(*rel))


class MissionBelief:
    """The mission's state estimator (see the module docstring).

    Args:
        config: Mission parameters.
        camera: The camera's intrinsics.
        b_t_c_m: (3,) camera optical centre in the body frame FLU, metres.
        tracker: The deck detector/tracker (called once per arriving frame).
        measure_deck: The deck centre in ENU from a detection and the camera's pose
            (default: the ray through the ellipse centre meets the deck plane).
    """

    def __init__(
        self,
        config: MissionConfig,
        camera: PinholeCamera,
        b_t_c_m: FloatArray,
        tracker: DeckTrackerLike,
        measure_deck: DeckMeasurement | None = None,
    ) -> None:
        self.config = config
        self.camera = camera
        self.b_t_c_m = b_t_c_m
        self.tracker = tracker
        self.measure_deck: DeckMeasurement = measure_deck or self._plane_deck_position_w
        self.latency = LatencyCompensator(b_t_c_m)
        self.odometry = OdometryConditioner(config)  # the UAV's own state
        self.deck = DeckTrack(config)  # the deck's motion
        self.height = DeckHeightEstimator(config, camera, b_t_c_m)  # the height above it
        self.response_model = config.response_model()
        self._ideal_camera = dataclasses.replace(camera, distortion=(0.0, 0.0, 0.0, 0.0, 0.0))
        self._h_R_virtual = body_R_camera(
            0.0, config.landing_gimbal_pitch_rad + config.gimbal_mount_pitch_offset_rad, 0.0
        )
        self.road_watch: RoadWatch | None = None
        if config.approach_detection:
            self.road_watch = RoadWatch(camera, config.ground_height_w_m, config.hover_point_w_m,
                                        config.road_direction_rad)
        self._lag_horizon_s = max(
            config.velocity_response_tau_s - config.guidance_response_tau_s, 0.0
        )
        self._clear()

    def reset(self) -> None:
        """Forget everything (tracker, deck track, biases, histories)."""
        try:
            self.tracker.reset()
        except Exception:  # a faulty tracker must not stop the mission
            _LOG.exception("tracker.reset() failed")
        self._clear()

    def _clear(self) -> None:
        self.deck.reset()
        self.odometry.reset()
        self.height.reset()
        self.latency.reset()
        self._clock_s = 0.0
        self._idle_frames = 0
        self._last_t_s: float | None = None
        self._last_det_clock_s = -math.inf
        self._result_clock_s = -math.inf
        self._result_detected = False
        self._last_detection: DeckDetection | None = None
        self._servo: tuple[FloatArray, FloatArray] | None = None
        self._det_streak = 0
        self._last_yaw_rad = self.config.road_direction_rad
        self._last_cmd_h: FloatArray = np.zeros(4)
        # this tick's conditioned inputs
        self._t_s = math.nan
        self._odom: Odometry | None = None
        self._ranges: FloatArray = np.full(3, np.nan)
        self._detection: DeckDetection | None = None
        self._detection_s: FloatArray | None = None
        self._detection_gimbal: GimbalAngles | None = None
        # the newest detection's centre feature in its real camera: (s (1, 2), h_R_c, exposure
        # time, gimbal angles of its frame), for the gimbal's propagated pointing
        self._gimbal_ref: tuple[FloatArray, FloatArray, float, GimbalAngles] | None = None
        self._frame_arrived = False
        self._last_frame_t_s = -math.inf
        self._last_fingerprint: bytes | None = None
        self.frozen_frames = 0
        self.inconsistent_detections = 0

    # --- read-outs --------------------------------------------------------------------------

    @property
    def clock_s(self) -> float:
        """Mission clock (monotonic, advanced by the clamped observation time steps), s."""
        return self._clock_s

    @property
    def altitude_bias_m(self) -> float:
        """Learnt odometry height bias (odometry minus lidar height over the road), metres."""
        return self.odometry.altitude_bias_m

    @property
    def estimator(self) -> DeckVelocityEstimator:
        """The deck's velocity filter (of :attr:`deck`)."""
        return self.deck.estimator

    @property
    def path(self) -> DeckPathEstimator:
        """The deck's path fit (of :attr:`deck`)."""
        return self.deck.path

    @property
    def heading_bias(self) -> HeadingBiasEstimator:
        """The compass-bias estimate (of :attr:`odometry`)."""
        return self.odometry.heading_bias

    @property
    def yaw_step_rad(self) -> float:
        """Compass steps absorbed in this attempt, radians (of :attr:`odometry`)."""
        return self.odometry.yaw_step_rad

    # --- the tick ---------------------------------------------------------------------------

    def observe(
        self, obs: Observation, *, over_road: bool, searching: bool, tracking_deck: bool,
        watching_road: bool = False,
    ) -> Belief:
        """Condition one tick's observation and update the estimate.

        Args:
            obs: Sensor data of this tick.
            over_road: The UAV hovers over the road (the down lidar's height learns the
                odometry's height bias).
            searching: Only watching for the vehicle (the detector runs at a reduced rate).
            tracking_deck: Detections feed the deck estimate.
            watching_road: Hovering, waiting: the road is watched for an approaching vehicle
                (with ``approach_detection``).

        Returns:
            The estimate after this observation.
        """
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
        self._t_s = t_s
        ranges = sanitized_ranges(obs)
        odom, step = self.odometry.condition(obs.odometry, t_s, ranges, over_road=over_road,
                                             dt_s=dt_s, last_command_h=self._last_cmd_h)
        if odom is not None:
            self._last_yaw_rad = self.odometry.yaw(odom)
            if np.any(step != 0.0) and self.estimator.n_updates > 0:
                # the deck is tracked in the frame that moves at the odometry's velocity
                _LOG.warning("odometry velocity step of %.2f m/s absorbed", float(np.hypot(*step)))
                self.estimator.shift_velocity(step)
            self.latency.record_odometry(
                float(odom.t_s), self.odometry.local_position(odom), odom.velocity_w_mps,
                self._last_yaw_rad,
            )
        if obs.frame is not None:
            self.latency.record_frame(finite_t(obs.frame.t_s), valid_gimbal(obs.frame.gimbal))
        self._odom = odom
        self._ranges = ranges
        self.height.sense(ranges, odom, finite_t(obs.laser_t_s),
                          self._lidar_spot_off_deck(ranges, odom))
        self._detect(obs, odom, searching, tracking_deck)
        if watching_road and odom is not None and obs.frame is not None:
            self._watch_road(obs, odom)
        self.height.update(odom, self._clock_s)
        return self.estimate()

    def estimate(self) -> Belief:
        """The current estimate (after :meth:`observe` and any request of the mode logic)."""
        clock = self._clock_s
        odom = self._odom
        rel = self._deck_relative_w(odom, 0.0)
        lagged = rel
        if rel is not None and self._lag_horizon_s > 0.0:
            lagged = self._deck_relative_w(odom, self._lag_horizon_s)
        since = clock - self._last_det_clock_s
        fresh = since <= self.config.feature_hold_s
        servo = None
        if self._servo is not None:
            s, h_R_c = self._servo
            s_now = s
            det = self._last_detection
            if fresh and self.config.compensate_latency and det is not None and (
                self._last_t_s is not None
            ):
                s_now = self.latency.propagate(
                    s, h_R_c, float(det.t_s), self._last_t_s, self.estimator.velocity_w_mps,
                    self.height.height_above_deck_m,
                )
            servo = ServoFeatures(s, h_R_c, s_now)
        deck_v_now = self.deck.velocity_now_w(self._last_t_s)
        road_v, road_h = self.deck.road_velocity(self._last_t_s)
        k_min, k_max = self._landing_curvature_bounds()
        return Belief(
            t_s=self._t_s,
            clock_s=clock,
            odometry=odom,
            yaw_rad=self._last_yaw_rad,
            ranges_m=self._ranges,
            laser_t_s=self.height.laser_t_s,
            down_m=self.height.down_m,
            lidar_over_deck=self.height.lidar_over_deck,
            height_above_deck_m=self.height.height_above_deck_m,
            height_from_odometry=self.height.height_from_odometry,
            detection=self._detection,
            detection_s=self._detection_s,
            detection_gimbal=self._detection_gimbal,
            frame_arrived=self._frame_arrived,
            detection_streak=self._det_streak,
            lost_s=self._lost_s(clock),
            since_detection_s=since,
            deck_velocity_w_mps=self.estimator.velocity_w_mps,
            deck_updates=self.estimator.n_updates,
            deck_relative_w_m=rel,
            deck_relative_lagged_w_m=lagged,
            deck_relative_velocity_w_mps=None if odom is None else (
                deck_v_now - np.asarray(odom.velocity_w_mps, dtype=np.float64)[:2]
            ),
            servo=servo,
            servo_fresh=fresh,
            landing_streak=self.height.landing_streak,
            far_streak=self.height.far_streak,
            heading_bias_rad=self.heading_bias.bias_rad,
            deck_yaw_rate_radps=self.path.yaw_rate_radps,
            deck_velocity_ff_w_mps=self.deck.velocity_ff_w(self._last_t_s),
            detection_row_now=self._detection_row_now(since),
            deck_track_diverged=self.path.diverged,
            deck_road_velocity_w_mps=road_v,
            deck_road_heading_rad=road_h,
            approach=None if self.road_watch is None else self.road_watch.estimate,
            deck_velocity_sigma_mps=self.estimator.velocity_sigma_mps,
            landing_curve_change_per_m=k_max - k_min,
            landing_curvature_per_m=max(abs(k_min), abs(k_max)),
        )

    def _landing_curvature_bounds(self) -> tuple[float, float]:
        """The road's smallest and largest curvature where the deck drives while the UAV lands.

        From the lower of the height above the deck and ``safe_height_m`` (the blind descent's
        and touchdown's times at the deck's speed), ``curve_margin_m`` before and after
        (:meth:`deckland.mission.deck_track.DeckTrack.road_curvature_bounds_per_m`), 1/m;
        ``(0, 0)`` without a map or with ``curve_hold_per_m`` 0.
        """
        cfg = self.config
        if cfg.curve_hold_per_m <= 0.0 or self.deck.road is None:
            return 0.0, 0.0
        h = self.height.height_above_deck_m
        h = cfg.safe_height_m if not math.isfinite(h) else min(h, cfg.safe_height_m)
        t_go = blind_contact_time_s(h, cfg.lidar_landing_height_m, cfg.blind_descent_mps,
                                    cfg.touchdown_descent_mps)
        if not math.isfinite(t_go):
            return 0.0, 0.0
        return self.deck.road_curvature_bounds_per_m(self._last_t_s, t_go, cfg.curve_margin_m)

    def _detection_row_now(self, since_detection_s: float) -> tuple[float, float] | None:
        """The newest detection's centre row propagated to the tick, and its frame's pitch.

        The propagation keeps the camera's orientation in H (that of the detection's frame),
        so the gimbal command ``frame pitch + gain * row error`` stays what it is for a fresh
        frame; evaluated every tick, the gimbal follows the deck between (late) detections.
        """
        ref = self._gimbal_ref
        now = self._last_t_s
        if (ref is None or now is None or not self.config.compensate_latency
                or not since_detection_s <= self.config.loss_timeout_s):
            return None
        s, h_R_c, t_cap, gimbal = ref
        s_now = self.latency.propagate(s, h_R_c, t_cap, now, self.estimator.velocity_w_mps,
                                       self.height.height_above_deck_m)
        y = float(s_now[0, 1])
        return (y, float(gimbal.pitch_rad)) if math.isfinite(y) else None

    def record_command(self, command_h: FloatArray) -> None:
        """The (limited) command sent this tick, ``[vx, vy, vz, yaw_rate]`` in H.

        It is the input of the compass-bias estimate, of the lagged relative position and of
        the bound on the vehicle's yaw rate (:func:`yaw_rate_bound_radps`).
        """
        self._last_cmd_h = np.asarray(command_h, dtype=np.float64)
        self.odometry.record_command(float(self._last_cmd_h[3]), self._clock_s)

    def update_velocity_trim(self, active: bool, dt_s: float) -> None:
        """Integrate the speed deficit and the offset from the deck into the feed-forward's trim.

        While ``active`` (servoing on the deck), with odometry and
        ``velocity_trim_gain_per_s > 0``, the deck track's trim takes one step
        (:meth:`deckland.mission.deck_track.DeckTrack.step_trim`; the offset term only while
        the deck is seen: ``since_detection <= feature_hold_s``); otherwise it is cleared. The
        trim is added to the servo's and the blind phases' feed-forward
        (``deck_velocity_ff_w_mps``, ``deck_road_velocity_w_mps``).
        """
        odom = self._odom
        if not active or self.config.velocity_trim_gain_per_s <= 0.0 or odom is None:
            self.deck.clear_trim()
            return
        rel = None
        if self._clock_s - self._last_det_clock_s <= self.config.feature_hold_s:
            rel = self._deck_relative_w(odom, 0.0)
        self.deck.step_trim(np.asarray(odom.velocity_w_mps, dtype=np.float64), rel, dt_s)

    # --- requests of the mode logic ---------------------------------------------------------

    def forget_deck(self) -> None:
        """Restart the deck track (a new wait for the vehicle)."""
        self.deck.forget()

    def restart_detection_streak(self) -> None:
        """Count consecutive detections from zero (a new attempt)."""
        self._det_streak = 0

    def hold_detection_clock(self) -> None:
        """Treat the deck as just seen (entering SERVO: its loss timers start now)."""
        self._last_det_clock_s = max(self._last_det_clock_s, self._clock_s - 1e-9)

    def road_watch_still(self) -> bool:
        """Whether the road watch may go on in the catch-up.

        No deck detection fused yet, and the UAV (with odometry) still nearly at rest and not
        commanded to move (its tilt would move the view): the background stays valid (the
        gimbal is held too, see the controller).
        """
        odom = self._odom
        if self.road_watch is None or odom is None or self.estimator.n_updates != 0:
            return False
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        cmd = self._last_cmd_h
        return (float(np.hypot(v[0], v[1])) < _ROAD_WATCH_MAX_SPEED_MPS
                and float(np.hypot(cmd[0], cmd[1])) < _ROAD_WATCH_MAX_SPEED_MPS)

    def awaiting_first_deck(self) -> bool:
        """Whether the deck's speed is still the far track's (too few detections fused).

        Fewer than :data:`~deckland.control.guidance.DECK_SPEED_MEASURED_UPDATES`: the first
        detection replaces only the far track's position.
        """
        return (self.road_watch is not None
                and self.estimator.n_updates < DECK_SPEED_MEASURED_UPDATES)

    def restart_road_watch(self) -> None:
        """Forget the road's background and the vehicle's far track (a new wait)."""
        if self.road_watch is not None:
            self.road_watch.reset()

    def seed_from_approach(self) -> bool:
        """Deck position and velocity from the vehicle's far track, before any detection.

        The deck is ``front_to_deck_m`` behind the tracked front, at the track's speed along
        the road. Returns whether the estimator was seeded.
        """
        watch = self.road_watch
        est = None if watch is None else watch.estimate
        if watch is None or est is None or self.estimator.n_updates != 0:
            return False
        cfg = self.config
        d = np.array([math.cos(cfg.road_direction_rad), math.sin(cfg.road_direction_rad)])
        deck = est.front_w_m(watch.origin_w_m, cfg.road_direction_rad) - (
            cfg.front_to_deck_m * d
        )
        return self.estimator.seed_state(deck, est.velocity_w_mps(cfg.road_direction_rad),
                                         est.t_s, _APPROACH_POSITION_SIGMA_M,
                                         _APPROACH_VELOCITY_SIGMA_MPS)

    def _watch_road(self, obs: Observation, odom: Odometry) -> None:
        """Feed a new frame to the road watch, with the camera's pose at its exposure."""
        frame = obs.frame
        watch = self.road_watch
        gimbal = None if frame is None else valid_gimbal(frame.gimbal)
        if watch is None or frame is None or gimbal is None:
            return
        t_frame = finite_t(frame.t_s)
        if not math.isfinite(t_frame):
            return
        try:
            pose = camera_pose_world(
                self.odometry.local_position(odom), odom.roll_rad, odom.pitch_rad,
                self.odometry.yaw(odom), self._camera_gimbal(gimbal), self.b_t_c_m,
            )
            watch.update(frame.image, t_frame, pose)
        except (ValueError, TypeError):
            _LOG.exception("road watch failed on frame %s", getattr(frame, "seq", "?"))

    def seed_from_laser(self, event: LaserTriggerEvent) -> None:
        """Rough deck position when a laser fires: its hit point, moved back to the deck.

        Only before any detection and with odometry; the first detection replaces it.
        """
        odom = self._odom
        if odom is None or self.estimator.n_updates != 0:
            return
        cfg = self.config
        p = self.odometry.local_position(odom)
        yaw = self.odometry.yaw(odom)
        h = max(float(p[2]) - cfg.deck_plane_z_w_m, 0.0)
        side = (0.0, 1.0, -1.0)[event.laser_index]
        lateral = side * h * math.tan(cfg.laser_tilt_rad)
        hit = p[:2] + lateral * np.array([-math.sin(yaw), math.cos(yaw)])
        d = np.array([math.cos(cfg.road_direction_rad), math.sin(cfg.road_direction_rad)])
        self.estimator.seed(hit - cfg.front_to_deck_m * d, self._t_s, cfg.trigger_position_sigma_m)

    # --- sensing ----------------------------------------------------------------------------

    def _camera_gimbal(self, gimbal: GimbalAngles) -> GimbalAngles:
        """Angles of the optical axis (reported gimbal angles + the mount pitch offset)."""
        return GimbalAngles(
            gimbal.roll_rad,
            gimbal.pitch_rad + self.config.gimbal_mount_pitch_offset_rad,
            gimbal.yaw_rad,
        )

    def _detect(
        self, obs: Observation, odom: Odometry | None, searching: bool, tracking_deck: bool
    ) -> None:
        """Run the detector on an arriving frame; accept, pair and measure its detection."""
        self._detection = None
        self._detection_s = None
        self._detection_gimbal = None
        self._frame_arrived = False
        frame = obs.frame
        if frame is None:
            return
        if searching:
            # Waiting for the vehicle, the deck is searched at a lower rate (a full-frame search
            # of an empty view is the costliest case of the detector).
            self._idle_frames += 1
            if (self._idle_frames - 1) % self.config.idle_detection_stride:
                return
        else:
            self._idle_frames = 0
        t_frame = finite_t(frame.t_s)
        if not t_frame > self._last_frame_t_s:
            return  # a repeated, older or unreadable stamp: no new picture (not a miss)
        self._last_frame_t_s = t_frame
        if self.config.reject_frozen_frames:
            fp = image_fingerprint(frame.image)
            if fp is not None and fp == self._last_fingerprint:
                # the same pixels again under a new stamp: a frozen camera. Its (stale) deck
                # must not be servoed on: the deck counts as lost until pictures change.
                self.frozen_frames += 1
                if self.frozen_frames == 1 or self.frozen_frames % 30 == 0:
                    _LOG.warning("camera frozen: %d identical frames", self.frozen_frames)
                return
            self._last_fingerprint = fp
        try:
            det = self.tracker.update(frame.image, t_frame)
        except Exception:  # a detector fault is a missed frame, never a crash in flight
            _LOG.exception("deck tracker failed on frame %s", getattr(frame, "seq", "?"))
            det = None
        if det is None and getattr(self.tracker, "pending", False):
            return  # a busy onboard detector: no result yet, not a miss
        clock = self._clock_s
        self._frame_arrived = True
        self._result_clock_s = clock
        self._result_detected = False
        if det is not None and not (det.confidence >= self.config.min_detection_confidence):
            det = None
        gimbal = None
        if det is not None:
            # the angles of the detection's own frame (it may be older than this one)
            gimbal = valid_gimbal(det.gimbal) or self.latency.gimbal_at(finite_t(det.t_s))
            gimbal = gimbal or valid_gimbal(frame.gimbal)
            gimbal = gimbal or valid_gimbal(obs.gimbal)
            if gimbal is None:
                det = None
        if det is None or gimbal is None:
            self._det_streak = 0
            return
        det = det.in_camera_pixels()  # OpenCV pixel centres -> the camera model's convention
        s = self.camera.pixel_to_normalized(det.features_px)
        if not np.all(np.isfinite(s)):
            self._det_streak = 0
            return
        deck_w = None
        if odom is not None and tracking_deck:
            deck_w = self._measure_deck_w(det, gimbal, odom)
            if deck_w is not None and self._inconsistent(deck_w, float(det.t_s)):
                # low over the deck, a detection far from the deck's track is another object
                # (a deck-like marking, a reflection): neither servoed on nor fused
                self.inconsistent_detections += 1
                self._det_streak = 0
                return
        self._det_streak += 1
        self._result_detected = True
        self._last_detection = det
        self._servo = self._servo_features(det, s, gimbal)
        cg = self._camera_gimbal(gimbal)
        self._gimbal_ref = (s[:1].copy(), body_R_camera(cg.roll_rad, cg.pitch_rad, cg.yaw_rad),
                            finite_t(det.t_s), gimbal)
        self._last_det_clock_s = clock
        self._detection = det
        self._detection_s = s
        self._detection_gimbal = gimbal
        if deck_w is not None:
            scale = 1.0
            # (a ring fitted to its arc keeps the last ring's shape: it does not drift)
            if self.config.cut_ring_sigma_scale > 1.0 and not det.arc_fit and (
                ellipse_leaves_frame(det.center_px, det.axes_px, det.angle_deg,
                                     self.camera.width_px, self.camera.height_px)
            ):
                scale = self.config.cut_ring_sigma_scale
            scale *= height_sigma_scale(self.height.height_above_deck_m,
                                        self.config.estimator_sigma_height_m)
            self.deck.fuse(deck_w, float(det.t_s), reanchor=self.odometry.frame_shifted,
                           sigma_scale=scale)
            self.odometry.clear_frame_shift()

    def _inconsistent(self, deck_w: FloatArray, det_t_s: float) -> bool:
        """Whether a measured deck position contradicts an established track while low.

        Below ``safe_height_m`` over the deck, with a track of at least
        :data:`_MIN_TRACK_UPDATES` detections (and no re-anchoring pending), a measurement
        outside the estimator's innovation gate is not the deck being tracked. Higher up it is
        left to the estimator (which restarts its track after repeated outliers).
        """
        h = self.height.height_above_deck_m
        if not (math.isfinite(h) and h < self.config.safe_height_m):
            return False
        if self.odometry.frame_shifted or self.estimator.n_updates < _MIN_TRACK_UPDATES:
            return False
        d2 = self.estimator.innovation_d2(deck_w[:2], det_t_s, self.deck.road_turn_rate_radps())
        return math.isfinite(d2) and d2 > INNOVATION_GATE_D2

    def _servo_features(
        self, det: DeckDetection, s: FloatArray, gimbal: GimbalAngles
    ) -> tuple[FloatArray, FloatArray]:
        """``(s, h_R_c)``: the features to servo on and the orientation of their camera in H.

        With ``servo_virtual_camera`` the detected ellipse is de-rotated into a virtual camera
        with the landing pose's gimbal angles (exact for a pure rotation), so the gimbal's
        tracking does not hide the vehicle's position error from IBVS; otherwise (or if the
        de-rotation fails) the detected features with the real camera's angles are used.
        """
        cg = self._camera_gimbal(gimbal)
        h_R_c = body_R_camera(cg.roll_rad, cg.pitch_rad, cg.yaw_rad)
        if self.config.servo_virtual_camera:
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

    def _measure_deck_w(
        self, det: DeckDetection, gimbal: GimbalAngles, odom: Odometry
    ) -> FloatArray | None:
        """The deck's ENU position measured in this detection (None: not measurable).

        None while the odometry is stale (:func:`fusable_detection`): the UAV's pose at the
        exposure would be extrapolated from an old velocity, and the deck's apparent motion would
        corrupt its velocity.
        """
        if not fusable_detection(float(det.t_s), float(odom.t_s)):
            return None
        dt = min(max(float(det.t_s) - float(odom.t_s), -0.5), 0.5)
        p = self.odometry.local_position(odom)
        p_exp = p + np.asarray(odom.velocity_w_mps, dtype=np.float64) * dt
        yaw = self.odometry.yaw(odom)
        then = self.latency.pose_at(float(det.t_s)) if self.config.compensate_latency else None
        if then is not None:  # the UAV's own pose when the frame was exposed
            p_exp, yaw = then
        cg = self._camera_gimbal(gimbal)
        z = self.height.exposure_body_z_w_m(det, cg, odom, p_exp, yaw, self._clock_s)
        p_exp = np.array([p_exp[0], p_exp[1], z])
        try:
            pose = camera_pose_world(p_exp, odom.roll_rad, odom.pitch_rad, yaw, cg, self.b_t_c_m)
            deck_w = self.measure_deck(det, pose)
        except ValueError:
            return None
        if deck_w is None or not np.all(np.isfinite(deck_w)):
            return None
        return np.asarray(deck_w, dtype=np.float64)

    def _plane_deck_position_w(self, det: DeckDetection, pose: CameraPose) -> FloatArray | None:
        return plane_deck_position_w(self.camera, det, pose, self.config.deck_plane_z_w_m)

    def _lost_s(self, clock: float) -> float:
        """Time the deck has been lost, s (0 while the newest, recent detector result found it)."""
        if self._result_detected and clock - self._result_clock_s <= _MAX_RESULT_WAIT_S:
            return 0.0
        return clock - self._last_det_clock_s

    def _lidar_spot_off_deck(self, ranges: FloatArray, odom: Odometry | None) -> bool:
        """Whether the down lidar's spot lies beyond the deck's edge on the deck's track.

        The body-fixed laser, tilted with the UAV, meets the deck's plane ``range`` along its
        beam; with the deck's estimated position and heading (its velocity's, or the road's)
        that point is placed on the deck. Beyond the square's edge (less
        ``lidar_spot_margin_m``) the range reaches the truck's lower parts or the road: it is
        not the height above the deck. False without a deck track or a range, and from
        ``lidar_spot_max_height_m`` up (the last tick's height above the deck).
        """
        cfg = self.config
        r = float(ranges[0])
        h = self.height.height_above_deck_m
        if (odom is None or not math.isfinite(r) or not h < cfg.lidar_spot_max_height_m
                or self.estimator.n_updates < _MIN_TRACK_UPDATES):
            return False
        rel = self._deck_relative_w(odom, 0.0)
        if rel is None:
            return False
        v = self.deck.velocity_now_w(self._last_t_s)
        psi = (math.atan2(float(v[1]), float(v[0])) if float(np.hypot(v[0], v[1])) > 0.5
               else cfg.road_direction_rad)
        along, across = down_lidar_spot_deck_m(r, float(odom.roll_rad), float(odom.pitch_rad),
                                               self.odometry.yaw(odom), rel, psi)
        return bool(max(abs(along), abs(across)) > 0.5 * cfg.deck_side_m - cfg.lidar_spot_margin_m)

    def _deck_relative_w(self, odom: Odometry | None, horizon_s: float) -> FloatArray | None:
        """(2,) predicted deck position minus the UAV's, ENU metres (None if unknown).

        ``horizon_s > 0``: that much later, the UAV following the last command through its
        velocity response (:func:`deckland.control.response.relative_after_lag`).
        """
        if odom is None or self._last_t_s is None:
            return None
        deck = self.deck.position_now_w(self._last_t_s)
        if deck is None or not np.all(np.isfinite(deck)):
            return None
        rel = np.asarray(deck - self.odometry.uav_position_at_w(odom, self._last_t_s))
        if horizon_s > 0.0:
            rel = relative_after_lag(rel, self.deck.velocity_now_w(self._last_t_s),
                                     odom.velocity_w_mps, self._last_cmd_h,
                                     self.odometry.yaw(odom), self.response_model, horizon_s)
        return rel

