"""The UAV's own state as the mission uses it: odometry conditioned and corrected.

:class:`OdometryConditioner` is the mission's own-state estimator (as PX4 keeps its estimator
apart from the flight tasks). Per odometry message it

* drops what cannot be used (:func:`valid_odometry`: missing, stale, non-finite or absurd);
* removes the height bias learnt from the down lidar over the road
  (:attr:`OdometryConditioner.altitude_bias_m`);
* takes physically impossible yaw jumps (a compass step) out during an attempt
  (:attr:`OdometryConditioner.yaw_step_rad`) and learns the compass bias from the course flown
  (:class:`deckland.control.heading.HeadingBiasEstimator`);
* finds steps of the odometry's velocity bias (:func:`odometry_velocity_step_w`), which the deck
  track must absorb (it is kept in the frame that moves with the odometry's velocity);
* dead-reckons the UAV horizontally in a landing frame (the odometry velocity integrated from
  the position it had when it left the road, :meth:`OdometryConditioner.local_position`): the
  deck is measured relative to the UAV, so keeping its track there removes the GPS wander
  (drift, decimetre noise, glitches) from the deck's velocity, from the feed-forward and from
  the blind final's prediction.

Frames: ENU (x east, y north, z up), metres, seconds, radians.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from deckland._validate import FloatArray
from deckland.control.heading import HeadingBiasConfig, HeadingBiasEstimator
from deckland.frames import wrap_angle
from deckland.messages import Odometry
from deckland.mission.config import MissionConfig

__all__ = [
    "OdometryConditioner",
    "down_height_m",
    "fusable_detection",
    "odometry_velocity_step_w",
    "valid_odometry",
    "yaw_jump_is_step",
    "yaw_rate_bound_radps",
]

_LOG = logging.getLogger(__name__)

#: Height-bias filter of :meth:`OdometryConditioner.condition`: innovation gate (m),
#: smallest gain, and readings needed before the correction is applied.
_ALT_BIAS_GATE_M = 1.0
_ALT_BIAS_ALPHA = 0.02
_ALT_BIAS_MIN_READINGS = 10

#: Yaw change between two odometry stamps beyond the yaw-rate bound that is a step, radians.
_YAW_JUMP_MARGIN_RAD = 0.05

#: Memory of the yaw-rate bound of :func:`yaw_rate_bound_radps` (the vehicle's yaw response is
#: about 0.15 s), s; and the yaw rate allowed beyond it (disturbances, the response's overshoot),
#: rad/s.
_YAW_BOUND_TAU_S = 0.5
_YAW_RATE_SLACK_RADPS = 0.5

#: Longest odometry gap bridged by dead reckoning, s (longer: re-anchored to the odometry).
_MAX_DEAD_RECKONING_GAP_S = 3.0

#: An odometry gap longer than this leaves the landing frame's position uncertain (the UAV's
#: acceleration through the gap is unknown): the deck's track re-anchors its position on the
#: next detection (its velocity is kept), s.
_DECK_REANCHOR_GAP_S = 0.15

#: A detection exposed more than this after the newest odometry stamp is not fused into the
#: deck's track: the UAV's pose at its exposure would be extrapolated from stale odometry, s.
_MAX_FUSE_ODOMETRY_AGE_S = 0.1

#: Odometry velocity change beyond the physical acceleration bound that counts as a bias step
#: (about 5 sigma of the difference of two velocity estimates), m/s.
_VELOCITY_STEP_MARGIN_MPS = 0.3

#: Odometry beyond these magnitudes is treated as corrupted (missing).
_MAX_POSITION_M = 1e6
_MAX_SPEED_MPS = 1e3


def valid_odometry(odom: Odometry | None, t_s: float, timeout_s: float) -> Odometry | None:
    """``odom`` if it is well formed, finite, plausible and not older than ``timeout_s``."""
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


def yaw_rate_bound_radps(
    bound_radps: float, commanded_radps: float, dt_s: float, max_yaw_rate_radps: float
) -> float:
    """Bound on the vehicle's |yaw rate| after one more yaw-rate command, rad/s.

    The yaw rate follows the command through a first-order lag, so it never exceeds the largest
    recent |command|; the bound forgets older commands with the time constant
    :data:`_YAW_BOUND_TAU_S` (longer than the vehicle's yaw response). A non-finite command or
    time step gives the vehicle's limit ``max_yaw_rate_radps`` (nothing is known).
    """
    if not (math.isfinite(commanded_radps) and math.isfinite(dt_s) and math.isfinite(bound_radps)):
        return max_yaw_rate_radps
    decayed = bound_radps * math.exp(-max(dt_s, 0.0) / _YAW_BOUND_TAU_S)
    return min(max(abs(commanded_radps), decayed), max_yaw_rate_radps)


def yaw_jump_is_step(jump_rad: float, dt_s: float, max_yaw_rate_radps: float) -> bool:
    """Whether a yaw change between two odometry stamps is a step, not a turn.

    The vehicle turns at most ``max_yaw_rate_radps`` (its limit): over ``dt_s`` its yaw changes
    by at most that times ``dt_s``, plus :data:`_YAW_JUMP_MARGIN_RAD` for the estimate's noise;
    a larger change is a step of the compass (or of the flight controller's heading).
    """
    if not (math.isfinite(jump_rad) and math.isfinite(dt_s) and dt_s > 0.0):
        return False
    return abs(jump_rad) > max_yaw_rate_radps * dt_s + _YAW_JUMP_MARGIN_RAD


def odometry_velocity_step_w(
    v_prev_w_mps: FloatArray, v_w_mps: FloatArray, dt_s: float, max_accel_mps2: float
) -> FloatArray:
    """(2,) the horizontal odometry velocity change no physical acceleration explains, m/s.

    Between two odometry stamps ``dt_s`` apart the vehicle's velocity changes by at most
    ``max_accel_mps2 * dt_s`` (plus :data:`_VELOCITY_STEP_MARGIN_MPS` for the estimate's
    noise); a larger change is a step of the estimate's velocity bias (a fault, or its end),
    returned whole. Zeros otherwise (and for a non-positive or non-finite ``dt_s``).
    """
    dv = np.asarray(v_w_mps, dtype=np.float64)[:2] - np.asarray(v_prev_w_mps, dtype=np.float64)[:2]
    if not (math.isfinite(dt_s) and dt_s > 0.0) or not np.all(np.isfinite(dv)):
        return np.zeros(2)
    if float(np.hypot(*dv)) > max_accel_mps2 * dt_s + _VELOCITY_STEP_MARGIN_MPS:
        return dv
    return np.zeros(2)


def fusable_detection(det_t_s: float, odom_t_s: float) -> bool:
    """Whether a detection exposed at ``det_t_s`` may be fused with odometry of ``odom_t_s``.

    The UAV's pose at the exposure comes from the odometry; a detection exposed more than
    :data:`_MAX_FUSE_ODOMETRY_AGE_S` after the newest odometry stamp (an odometry dropout)
    would be placed with a pose extrapolated from stale odometry. Non-finite stamps: False.
    """
    age = det_t_s - odom_t_s
    return math.isfinite(age) and age <= _MAX_FUSE_ODOMETRY_AGE_S


def down_height_m(ranges: FloatArray, odom: Odometry | None) -> float:
    """Vertical distance below the down lidar (body -z), metres; NaN without a return."""
    r = float(ranges[0])
    if not math.isfinite(r):
        return math.nan
    if odom is None:
        return r
    return r * math.cos(float(odom.roll_rad)) * math.cos(float(odom.pitch_rad))



class OdometryConditioner:
    """The mission's own-state estimator (see the module docstring).

    Args:
        config: Mission parameters (odometry timeout, tilt and yaw-rate limits, the road's and
            the lasers' geometry, whether to estimate the compass bias).

    Attributes:
        heading_bias: The compass-bias estimate.
        yaw_step_rad: Compass steps absorbed in this attempt, radians.
        frame_shifted: An odometry gap longer than ``_DECK_REANCHOR_GAP_S`` was bridged: the
            landing frame has shifted by an unknown amount (the deck's track re-anchors its
            position on the next detection, then :meth:`clear_frame_shift`).
    """

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        self.heading_bias = HeadingBiasEstimator(
            HeadingBiasConfig(response_tau_s=config.velocity_response_tau_s)
        )
        self._max_accel_mps2 = 9.81 * math.tan(config.max_tilt_rad)
        self.reset()

    def reset(self) -> None:
        """Forget every bias, the landing frame and the histories."""
        self.heading_bias.reset()
        self._alt_bias_m = 0.0
        self._alt_bias_n = 0
        self._yaw_ref: tuple[float, float] | None = None
        self._v_ref: tuple[float, FloatArray] | None = None
        # nothing commanded yet: the vehicle may turn as fast as it can
        self._yaw_rate_bound = self.config.max_yaw_rate_radps
        self._yaw_bound_clock_s = 0.0
        self.yaw_step_rad = 0.0
        self._p_local: FloatArray | None = None
        self._v_local: FloatArray = np.zeros(3)
        self._t_local = -math.inf
        self.frame_shifted = False

    def clear_frame_shift(self) -> None:
        """The deck's track has re-anchored after a frame shift (:attr:`frame_shifted`)."""
        self.frame_shifted = False

    @property
    def altitude_bias_m(self) -> float:
        """Learnt odometry height bias (odometry minus lidar height over the road), metres."""
        return self._alt_bias_m

    def condition(
        self, raw: Odometry | None, t_s: float, ranges: FloatArray, *, over_road: bool,
        dt_s: float, last_command_h: FloatArray,
    ) -> tuple[Odometry | None, FloatArray]:
        """One odometry message conditioned, and the velocity-bias step it carries.

        Args:
            raw: The odometry as received (None: none this tick).
            t_s: The observation's time stamp, s (NaN if unreadable).
            ranges: (3,) sanitized laser ranges (down, left, right), metres, NaN = no return.
            over_road: The UAV is over the road, before an attempt (the height bias is learnt,
                the landing frame anchored to the odometry, a yaw jump taken as it comes).
            dt_s: The mission clock's step this tick, s.
            last_command_h: (4,) the previous tick's command ``[vx, vy, vz, yaw_rate]`` in H
                (the compass-bias estimate's input).

        Returns:
            ``(odometry, step)``: the odometry with its height and yaw corrected (None if it
            cannot be used), and the (2,) ENU velocity step (m/s) the deck's track must absorb
            (zeros without a step).
        """
        odom = valid_odometry(raw, t_s, self.config.odometry_timeout_s)
        if odom is None:
            return None, np.zeros(2)
        odom = self._correct_altitude(odom, ranges, over_road)
        odom = self._absorb_yaw_steps(odom, during_attempt=not over_road)
        if self.config.estimate_heading_bias:
            self.heading_bias.update(
                last_command_h[:2], odom.velocity_w_mps, float(odom.yaw_rad), dt_s
            )
        step = self._velocity_step(odom)
        self._dead_reckon(odom, anchor=over_road)
        return odom, step

    def record_command(self, yaw_rate_radps: float, clock_s: float) -> None:
        """The yaw-rate command sent at mission clock ``clock_s`` (:func:`yaw_rate_bound_radps`)."""
        dt = clock_s - self._yaw_bound_clock_s
        self._yaw_rate_bound = yaw_rate_bound_radps(
            self._yaw_rate_bound, yaw_rate_radps, dt, self.config.max_yaw_rate_radps
        )
        self._yaw_bound_clock_s = clock_s

    def _dead_reckon(self, odom: Odometry, anchor: bool) -> FloatArray:
        """The UAV's position in the landing frame: odometry velocity integrated (trapezoid).

        GPS positions wander (metre-level drift, decimetre noise per message) while the
        odometry's velocity is smooth; the deck is measured relative to the UAV, so its track
        is kept in a frame that moves exactly as the UAV's integrated horizontal velocity,
        anchored to the odometry position while ``anchor`` (over the road, before an attempt).
        The height stays the (lidar-corrected) odometry's: the back-projection's scale and the
        height above the deck need it absolute. A repeated or older odometry stamp leaves the
        position unchanged; a gap (an odometry dropout) is bridged with the mean of the velocities
        on either side, up to ``_MAX_DEAD_RECKONING_GAP_S``, after which the frame is re-anchored.
        """
        t = float(odom.t_s)
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        if anchor or self._p_local is None:
            self._p_local = p.copy()
        elif t - self._t_local > _MAX_DEAD_RECKONING_GAP_S:
            self._p_local = p.copy()
        elif t > self._t_local:
            dt = t - self._t_local
            if dt > _DECK_REANCHOR_GAP_S:
                self.frame_shifted = True
            xy = self._p_local[:2] + 0.5 * (self._v_local[:2] + v[:2]) * dt
            self._p_local = np.array([xy[0], xy[1], p[2]])
        else:
            self._p_local = np.array([self._p_local[0], self._p_local[1], p[2]])
            return self._p_local
        self._v_local, self._t_local = v, t
        return self._p_local

    def _velocity_step(self, odom: Odometry) -> FloatArray:
        """(2,) the step of the odometry's velocity bias at this message (zeros: none).

        The deck is tracked in the landing frame, which moves at the odometry's velocity: a
        bias step of the odometry velocity (:func:`odometry_velocity_step_w`) changes the deck's
        velocity in that frame by the same step, which its track must absorb (else the
        feed-forward and the blind final's prediction carry the old bias).
        """
        t = float(odom.t_s)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        prev = self._v_ref
        step = np.zeros(2)
        if prev is not None and t > prev[0]:
            step = odometry_velocity_step_w(prev[1], v, t - prev[0], self._max_accel_mps2)
        if prev is None or t > prev[0]:
            self._v_ref = (t, v.copy())
        return step

    def _absorb_yaw_steps(self, odom: Odometry, during_attempt: bool) -> Odometry:
        """Odometry with physically impossible yaw jumps (a compass step) taken out.

        Between two odometry stamps the yaw can turn by at most the yaw rate the vehicle can have
        (:func:`yaw_rate_bound_radps` of the recent commands, plus ``_YAW_RATE_SLACK_RADPS``, at
        most its limit) times their interval (plus ``_YAW_JUMP_MARGIN_RAD``,
        :func:`yaw_jump_is_step`); a larger jump is a
        step of the compass (or of the flight controller's heading), not a turn, and is kept in
        :attr:`yaw_step_rad` and subtracted from every later yaw, so the heading the commands
        are rotated by stays continuous (the heading-bias estimate then learns what remains).
        Only during a landing attempt: over the road (hovering, waiting) a heading jump (an
        estimator's yaw reset, the compass settling after take-off) is taken as it comes, and
        any absorbed step is given up there.
        """
        t, y = float(odom.t_s), float(odom.yaw_rad)
        if not during_attempt:
            self.yaw_step_rad = 0.0
        elif self._yaw_ref is not None:
            t0, y0 = self._yaw_ref
            if t > t0:
                jump = wrap_angle(y - y0)
                rate = min(self._yaw_rate_bound + _YAW_RATE_SLACK_RADPS,
                           self.config.max_yaw_rate_radps)
                if yaw_jump_is_step(jump, t - t0, rate):
                    self.yaw_step_rad = wrap_angle(self.yaw_step_rad + jump)
                    _LOG.warning("compass step of %.1f deg absorbed", math.degrees(jump))
        if self._yaw_ref is None or t > self._yaw_ref[0]:
            self._yaw_ref = (t, y)
        if self.yaw_step_rad == 0.0:
            return odom
        return dataclasses.replace(odom, yaw_rad=wrap_angle(y - self.yaw_step_rad))

    def local_position(self, odom: Odometry) -> FloatArray:
        """(3,) the UAV's landing-frame position (the odometry's before any)."""
        if self._p_local is None:
            return np.asarray(odom.position_w_m, dtype=np.float64)
        return self._p_local

    def uav_position_at_w(self, odom: Odometry, t_s: float) -> FloatArray:
        """(2,) the UAV's landing-frame position carried from its odometry stamp to ``t_s``.

        The odometry arrives late (its latency, plus up to one period of its rate): the
        position of its stamp lags the tick by tens of milliseconds, a relative-position error
        of the UAV's speed times that age (0.15 m at 6 m/s) against a deck predicted at the
        tick. The age is bounded by :data:`_MAX_FUSE_ODOMETRY_AGE_S` (older: not extrapolated
        further).
        """
        age = min(max(t_s - float(odom.t_s), 0.0), _MAX_FUSE_ODOMETRY_AGE_S)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)[:2]
        out: FloatArray = self.local_position(odom)[:2] + v * age
        return out

    def yaw(self, odom: Odometry) -> float:
        """Reported yaw corrected by the estimated compass bias, radians."""
        return float(odom.yaw_rad) - self.heading_bias.bias_rad

    def _correct_altitude(self, odom: Odometry, ranges: FloatArray, over_road: bool) -> Odometry:
        """Odometry with its height corrected by the down lidar's view of the road.

        GPS/barometric height drifts by a metre or more; the back-projection of the deck and
        the height above it scale with that error. While the UAV flies over the road the down
        lidar measures the height above the road, so the height bias is tracked there (a
        low-pass filter, returns more than ``_ALT_BIAS_GATE_M`` from the current estimate, e.g.
        the vehicle passing, are ignored) and removed from every odometry message.
        """
        if over_road:
            down = down_height_m(ranges, odom)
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
