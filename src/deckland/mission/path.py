"""The deck's path from its track: speed, course, turn rate and along-track acceleration.

The deck-velocity Kalman filter (:mod:`deckland.control.estimator`) assumes a constant
velocity; through a curve or while the vehicle brakes it lags. This estimator fits a quadratic
in time to each coordinate of the deck's recent measured positions (a sliding window) and reads
off the velocity ``v``, the acceleration ``a``, the turn rate ``omega = (v x a) / |v|^2`` and the
along-track acceleration ``(v . a) / |v|`` at the newest time: what a feed-forward needs to
follow the deck through curves (:func:`deckland.control.intercept.curve_feed_forward_w`) and what
tells the mission the vehicle's speed when it was told nothing (no prior).

It also watches its own consistency: a measurement farther than ``gate_m`` from the fit's
prediction (a distractor, a jump) is not used and counts toward ``diverged``; so does a fit
whose residual RMS exceeds ``max_rms_m``. A diverged track is for the mission to abort and
retry, not to chase. Frames: ENU, metres, seconds.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from deckland._validate import FloatArray, as_float_array, below, finite_float, positive_float
from deckland.control.intercept import SPEED_SIGMA_MARGIN, Feasibility, intercept_feasibility

if TYPE_CHECKING:
    from deckland.mission.belief import Belief
    from deckland.mission.config import MissionConfig

__all__ = [
    "DeckPath",
    "DeckPathConfig",
    "DeckPathEstimator",
    "intercept_attempt_ok",
    "intercept_handover_ok",
]

_LOG = logging.getLogger(__name__)

#: Detections fused before the deck's speed is judged (too fast to land on or not).
FEASIBILITY_MIN_UPDATES = 3
#: Margin on that judgement for the estimate's noise: the larger of this and 20 % of the
#: estimated speed, m/s (a few early detections scatter the speed by up to ~35 %).
FEASIBILITY_NOISE_MPS = 1.0


@dataclass(frozen=True)
class DeckPathConfig:
    """Parameters of the path fit.

    Attributes:
        window_s: Length of the sliding window of measurements, seconds.
        min_samples: Measurements needed before an estimate (>= 4).
        min_span_s: Time span needed before the turn rate is estimated, seconds.
        max_lateral_accel_mps2: Bound on ``|omega * speed|`` (a road vehicle's), m/s^2.
        max_along_accel_mps2: Bound on the along-track acceleration, m/s^2.
        gate_m: A measurement this far from the prediction is rejected, metres.
        max_rms_m: A fit residual RMS above this counts as a divergence, metres.
        diverge_count: Consecutive rejected measurements (or bad fits) meaning divergence.
    """

    window_s: float = 1.5
    min_samples: int = 6
    min_span_s: float = 0.5
    max_lateral_accel_mps2: float = 4.0
    max_along_accel_mps2: float = 3.0
    gate_m: float = 2.0
    max_rms_m: float = 0.6
    diverge_count: int = 4

    def __post_init__(self) -> None:
        for n in ("window_s", "min_span_s", "max_lateral_accel_mps2", "max_along_accel_mps2",
                  "gate_m", "max_rms_m"):
            positive_float(getattr(self, n), n)
        if isinstance(self.min_samples, bool) or self.min_samples < 4:
            raise ValueError(f"min_samples: must be an integer >= 4, got {self.min_samples}")
        if isinstance(self.diverge_count, bool) or self.diverge_count < 1:
            raise ValueError(f"diverge_count: must be an integer >= 1, got {self.diverge_count}")
        below(self, "min_span_s", "window_s")


@dataclass(frozen=True)
class DeckPath:
    """The deck's path at time ``t_s`` (ENU).

    Attributes:
        t_s: Time of the estimate (the newest measurement), seconds.
        position_w_m: (2,) fitted position, metres.
        velocity_w_mps: (2,) velocity, m/s.
        speed_mps: Ground speed, m/s.
        course_rad: Direction of travel (ENU yaw), radians.
        yaw_rate_radps: Turn rate of the course (positive left), rad/s.
        along_accel_mps2: Acceleration along the course (negative: braking), m/s^2.
        rms_m: Residual RMS of the fit, metres.
        samples: Measurements in the fit.
    """

    t_s: float
    position_w_m: FloatArray
    velocity_w_mps: FloatArray
    speed_mps: float
    course_rad: float
    yaw_rate_radps: float
    along_accel_mps2: float
    rms_m: float
    samples: int

    @property
    def curvature_per_m(self) -> float:
        """Signed curvature of the path, 1/m (0 when standing)."""
        return self.yaw_rate_radps / self.speed_mps if self.speed_mps > 0.5 else 0.0


class DeckPathEstimator:
    """Sliding-window quadratic fit of the deck's measured positions.

    Args:
        config: Fit parameters.
    """

    def __init__(self, config: DeckPathConfig | None = None) -> None:
        self.config = config if config is not None else DeckPathConfig()
        self._buf: deque[tuple[float, float, float]] = deque()
        self._path: DeckPath | None = None
        self._misses = 0

    def reset(self) -> None:
        """Forget the track."""
        self._buf.clear()
        self._path = None
        self._misses = 0

    @property
    def path(self) -> DeckPath | None:
        """The newest estimate, or None before ``min_samples`` consistent measurements."""
        return self._path

    @property
    def yaw_rate_radps(self) -> float:
        """The turn rate of a consistent fit, rad/s (0 before one or while diverged)."""
        p = self._path
        return 0.0 if p is None or self.diverged else p.yaw_rate_radps

    @property
    def diverged(self) -> bool:
        """Whether ``diverge_count`` consecutive measurements (or fits) were inconsistent."""
        return self._misses >= self.config.diverge_count

    def predict_w_m(self, t_s: float) -> FloatArray | None:
        """(2,) position the fit predicts at ``t_s`` (constant turn and acceleration), or None."""
        p = self._path
        if p is None:
            return None
        dt = finite_float(t_s, "t_s") - p.t_s
        u = p.velocity_w_mps / p.speed_mps if p.speed_mps > 1e-6 else np.zeros(2)
        n = np.array([-u[1], u[0]])
        lat = p.yaw_rate_radps * p.speed_mps
        out: FloatArray = (p.position_w_m + p.velocity_w_mps * dt
                           + 0.5 * dt * dt * (p.along_accel_mps2 * u + lat * n))
        return out

    def update(self, position_w_m: object, t_s: float) -> bool:
        """Add one measured deck position; returns whether it was used.

        A time not after the newest measurement, a non-finite position, or one beyond
        ``gate_m`` of the prediction is not used (the latter counts toward divergence). After
        a gap longer than ``window_s`` the fit starts over from this measurement.
        """
        t = float(t_s)
        p = np.asarray(position_w_m, dtype=np.float64).ravel()[:2]
        if not math.isfinite(t) or p.shape != (2,) or not np.all(np.isfinite(p)):
            return False
        p = as_float_array(p, "position_w_m", (2,))
        if self._buf and t <= self._buf[-1][0]:
            return False
        if self._buf and t - self._buf[-1][0] > self.config.window_s:
            # unseen for longer than the fit's window: its extrapolation is no prediction to
            # judge a divergence by (a deck re-acquired after it passed under the UAV)
            self.reset()
        pred = self.predict_w_m(t)
        if pred is not None and float(np.hypot(*(p - pred))) > self.config.gate_m:
            self._misses += 1
            return False
        self._buf.append((t, float(p[0]), float(p[1])))
        while self._buf and self._buf[0][0] < t - self.config.window_s:
            self._buf.popleft()
        fit = self._fit()
        if fit is None:
            return True
        if fit.rms_m > self.config.max_rms_m:
            self._misses += 1
        else:
            self._misses = 0
        self._path = fit
        return True

    def _fit(self) -> DeckPath | None:
        cfg = self.config
        if len(self._buf) < cfg.min_samples:
            return None
        arr = np.array(self._buf)
        t_now = float(arr[-1, 0])
        tau = arr[:, 0] - t_now
        span = float(-tau[0])
        quad = span >= cfg.min_span_s
        cols = [np.ones_like(tau), tau] + ([0.5 * tau * tau] if quad else [])
        A = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(A, arr[:, 1:], rcond=None)
        resid = arr[:, 1:] - A @ coef
        rms = float(np.sqrt(np.mean(np.sum(resid * resid, axis=1))))
        pos, vel = coef[0], coef[1]
        acc = coef[2] if quad else np.zeros(2)
        speed = float(np.hypot(*vel))
        course = math.atan2(float(vel[1]), float(vel[0])) if speed > 1e-6 else 0.0
        if speed > 0.5:
            u = vel / speed
            along = float(acc @ u)
            lat = float(u[0] * acc[1] - u[1] * acc[0])
        else:
            along = lat = 0.0
        along = float(np.clip(along, -cfg.max_along_accel_mps2, cfg.max_along_accel_mps2))
        lat = float(np.clip(lat, -cfg.max_lateral_accel_mps2, cfg.max_lateral_accel_mps2))
        yaw_rate = lat / speed if speed > 0.5 else 0.0
        return DeckPath(t_now, np.asarray(pos, dtype=np.float64),
                        np.asarray(vel, dtype=np.float64), speed, course, yaw_rate, along, rms,
                        len(self._buf))


def intercept_attempt_ok(belief: Belief, config: MissionConfig) -> bool:
    """Whether the intercept may go on: False once the deck is measured faster than the UAV.

    After :data:`FEASIBILITY_MIN_UPDATES` detections, a deck whose estimated speed exceeds the
    vehicle's limit (:func:`deckland.control.intercept.intercept_feasibility`) by more than the
    estimate's noise (the larger of :data:`FEASIBILITY_NOISE_MPS`, 20 % of the speed and
    :data:`~deckland.control.intercept.SPEED_SIGMA_MARGIN` times the filter's velocity standard
    deviation) cannot be caught and matched: the attempt stops
    (the mission aborts to a safe hover) and the reason is logged. (Between the limit and that
    margin the intercept guidance itself holds position instead of chasing.)
    """
    if belief.deck_updates < FEASIBILITY_MIN_UPDATES:
        return True
    limits = config.intercept_limits()
    speed = float(np.hypot(*belief.deck_velocity_w_mps))
    sigma = belief.deck_velocity_sigma_mps
    margin = 0.0
    if math.isfinite(speed):
        margin = max(FEASIBILITY_NOISE_MPS, 0.2 * speed,
                     SPEED_SIGMA_MARGIN * sigma if math.isfinite(sigma) else 0.0)
    judged = dataclasses.replace(limits, max_speed_mps=limits.max_speed_mps + margin)
    feas = intercept_feasibility(belief.deck_velocity_w_mps, judged)
    if feas is Feasibility.TARGET_TOO_FAST:
        _LOG.warning(
            "not landing: the vehicle is measured at %.1f m/s, faster than the UAV can fly "
            "(max_horizontal_speed_mps %.1f m/s); holding safely",
            float(np.hypot(*belief.deck_velocity_w_mps)), limits.max_speed_mps,
        )
        return False
    return True


#: Handover cone of the intercept: the deck within ``0.3 m + slope * height above it``.
HANDOVER_CONE_SLOPE = 0.4


def intercept_handover_ok(belief: Belief, config: MissionConfig) -> bool:
    """Whether the UAV moves with the deck and is over it, ready for the servo.

    The horizontal speed relative to the deck is below ``intercept_handover_speed_mps`` and the
    deck within ``0.3 m + HANDOVER_CONE_SLOPE * height above it``.
    """
    v = belief.velocity_w_mps
    rel_w = belief.deck_relative_w_m
    h = belief.height_above_deck_m
    if v is None or rel_w is None or not math.isfinite(h):
        return False
    dv = np.asarray(v, dtype=np.float64)[:2] - belief.deck_velocity_w_mps
    near = float(np.hypot(*rel_w)) <= 0.3 + HANDOVER_CONE_SLOPE * max(h, 0.0)
    return bool(near and float(np.hypot(*dv)) < config.intercept_handover_speed_mps)
