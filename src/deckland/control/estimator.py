"""The deck's (vehicle's) velocity in the world for the IBVS feed-forward.

Keipour et al. (Sensors 2022, Section 3.4) feed the vehicle's velocity forward, known on
straight road segments. Here it is estimated from consecutive deck detections and the UAV's own
odometry: each detection's centre is back-projected onto the deck plane (see
:func:`deckland.control.deck_geometry.back_project_to_plane`), giving the deck's horizontal
position in ENU, which a constant-velocity Kalman filter turns into a velocity. The known speed
and direction (the paper's assumption) enter as an optional prior on the velocity state: the
filter starts from it and, with no detections, returns it. GPS drift cancels in the velocity.

In traffic the vehicle accelerates and brakes for seconds at a time (the highway's
+-0.5 m/s^2): a constant-velocity filter then lags by about ``a / omega`` (0.3 m/s) and its
prediction over a blind final drifts by ``a t^2 / 2`` more. With ``jerk_sigma_mps3`` set the filter
also estimates the acceleration (state ``[p, v, a]``, white jerk), and predicts with it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, non_negative_float, positive_float, positive_int

__all__ = [
    "INNOVATION_GATE_D2",
    "DeckVelocityEstimator",
    "EstimatorConfig",
    "accel_displacement_factors",
    "feed_forward_heading",
    "process_model",
    "turn_transition",
]

_LOG = logging.getLogger(__name__)

#: 99.9 % quantile of the chi-square distribution with 2 degrees of freedom (innovation gate).
_CHI2_2DOF_999 = 13.82

#: The innovation gate of :meth:`DeckVelocityEstimator.update` (squared Mahalanobis distance).
INNOVATION_GATE_D2 = _CHI2_2DOF_999


@dataclass(frozen=True)
class EstimatorConfig:
    """Constant-velocity Kalman filter parameters.

    Attributes:
        accel_sigma_mps2: White-acceleration process noise of the deck, m/s^2.
        position_sigma_m: Standard deviation of one back-projected deck position, m.
        prior_speed_mps: Known vehicle speed, m/s, or None for no prior.
        prior_direction_rad: Known direction of travel (ENU yaw, 0 = east), radians.
        prior_sigma_mps: Standard deviation of the velocity prior, m/s.
        no_prior_sigma_mps: Initial velocity standard deviation without a prior, m/s.
        max_rejections: Consecutive gated-out measurements after which the filter restarts.
        max_gap_s: A gap between detections longer than this restarts the position state, s.
        jerk_sigma_mps3: White-jerk process noise of an acceleration state, m/s^3; None: no
            acceleration state (constant velocity).
        accel_prior_sigma_mps2: Initial standard deviation of that acceleration (zero mean),
            m/s^2.
        accel_time_constant_s: The acceleration decays toward zero with this time constant
            between measurements (Singer's manoeuvre model: a road vehicle's acceleration, a
            curve's centripetal one as much as the traffic's, lasts seconds, not for ever),
            s; None: held constant.
    """

    accel_sigma_mps2: float = 1.0
    position_sigma_m: float = 0.15
    prior_speed_mps: float | None = 15.0 / 3.6
    prior_direction_rad: float = 0.0
    prior_sigma_mps: float = 1.0
    no_prior_sigma_mps: float = 10.0
    max_rejections: int = 5
    max_gap_s: float = 2.0
    jerk_sigma_mps3: float | None = None
    accel_prior_sigma_mps2: float = 0.5
    accel_time_constant_s: float | None = None

    def __post_init__(self) -> None:
        positive_float(self.accel_sigma_mps2, "accel_sigma_mps2")
        positive_float(self.position_sigma_m, "position_sigma_m")
        if self.prior_speed_mps is not None:
            non_negative_float(self.prior_speed_mps, "prior_speed_mps")
        if not math.isfinite(self.prior_direction_rad):
            raise ValueError(f"prior_direction_rad: must be finite, got {self.prior_direction_rad}")
        positive_float(self.prior_sigma_mps, "prior_sigma_mps")
        positive_float(self.no_prior_sigma_mps, "no_prior_sigma_mps")
        positive_int(self.max_rejections, "max_rejections")
        positive_float(self.max_gap_s, "max_gap_s")
        if self.jerk_sigma_mps3 is not None:
            positive_float(self.jerk_sigma_mps3, "jerk_sigma_mps3")
        positive_float(self.accel_prior_sigma_mps2, "accel_prior_sigma_mps2")
        if self.accel_time_constant_s is not None:
            positive_float(self.accel_time_constant_s, "accel_time_constant_s")

    @property
    def state_size(self) -> int:
        """4 (``[px, py, vx, vy]``) or, with an acceleration state, 6 (``+ [ax, ay]``)."""
        return 4 if self.jerk_sigma_mps3 is None else 6

    @property
    def prior_velocity_w_mps(self) -> FloatArray:
        """(2,) prior velocity in ENU (zero without a prior), m/s."""
        if self.prior_speed_mps is None:
            return np.zeros(2)
        d = self.prior_direction_rad
        out: FloatArray = self.prior_speed_mps * np.array([math.cos(d), math.sin(d)])
        return out


def feed_forward_heading(velocity_w_mps: FloatArray, yaw_rad: float) -> FloatArray:
    """IBVS feed-forward ``[vx, vy, 0, 0]`` in the heading frame from an ENU velocity.

    Args:
        velocity_w_mps: (2,) or (3,) deck velocity in ENU, m/s (only x, y are used).
        yaw_rad: UAV yaw in ENU, radians.

    Returns:
        (4,) ``[vx, vy, vz, yaw_rate]`` in the heading frame (``vz = yaw_rate = 0``).
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    vx, vy = float(velocity_w_mps[0]), float(velocity_w_mps[1])
    return np.array([c * vx + s * vy, -s * vx + c * vy, 0.0, 0.0])


def turn_transition(dt_s: float, yaw_rate_radps: float) -> FloatArray:
    """(4, 4) transition of ``[px, py, vx, vy]`` over ``dt_s`` at a known turn rate.

    The coordinated turn (constant speed and turn rate ``w``): the velocity turns by
    ``R(w dt)``, the position advances by ``integral_0^dt R(w tau) d tau @ v``. For ``w = 0``
    exactly the constant-velocity transition (``p + v dt``).
    """
    F = np.eye(4)
    w = float(yaw_rate_radps)
    th = w * dt_s
    if th == 0.0 or not math.isfinite(th):
        F[0, 2] = F[1, 3] = dt_s
        return F
    c, s = math.cos(th), math.sin(th)
    F[2:, 2:] = [[c, -s], [s, c]]
    F[:2, 2:] = np.array([[s, c - 1.0], [1.0 - c, s]]) / w
    return F


def accel_displacement_factors(
    dt_s: float, accel_time_constant_s: float | None
) -> tuple[float, float]:
    """``(k_p, k_v)``: over ``dt_s`` an acceleration ``a`` moves by ``k_p a``, speeds by ``k_v a``.

    Held constant: ``(dt^2 / 2, dt)``; decaying with time constant ``tau`` (Singer):
    ``(tau^2 (x - 1 + e^-x), tau (1 - e^-x))`` with ``x = dt / tau``.
    """
    if accel_time_constant_s is None:
        return 0.5 * dt_s * dt_s, dt_s
    tau = accel_time_constant_s
    x = dt_s / tau
    e = math.exp(-x)
    return tau * tau * (x - 1.0 + e), tau * (1.0 - e)


def process_model(
    dt_s: float, yaw_rate_radps: float, accel_sigma_mps2: float,
    jerk_sigma_mps3: float | None, accel_time_constant_s: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``(F, Q)`` of the deck's filter over ``dt_s``: transition and process noise.

    Constant velocity (or the coordinated turn, :func:`turn_transition`) with white
    acceleration ``accel_sigma_mps2`` on ``[px, py, vx, vy]``; with ``jerk_sigma_mps3`` the
    state is ``[px, py, vx, vy, ax, ay]``: the acceleration (in ENU) adds ``a dt^2 / 2`` to
    the position and ``a dt`` to the velocity, white jerk drives it, and with
    ``accel_time_constant_s`` it decays by ``exp(-dt / tau)`` (held over the step for the
    position and velocity: the steps are a control period, much shorter than ``tau``).

    Returns:
        ``F`` (n, n) and ``Q`` (n, n) with n = 4 or 6.
    """
    F4 = turn_transition(dt_s, yaw_rate_radps)
    q = accel_sigma_mps2**2
    G = np.array([[0.5 * dt_s * dt_s, 0.0], [0.0, 0.5 * dt_s * dt_s], [dt_s, 0.0], [0.0, dt_s]])
    if jerk_sigma_mps3 is None:
        return F4, q * (G @ G.T)
    F = np.eye(6)
    F[:4, :4] = F4
    F[0, 4] = F[1, 5] = 0.5 * dt_s * dt_s
    F[2, 4] = F[3, 5] = dt_s
    if accel_time_constant_s is not None:
        F[4, 4] = F[5, 5] = math.exp(-dt_s / accel_time_constant_s)
    Q = np.zeros((6, 6))
    Q[:4, :4] = q * (G @ G.T)
    d3, d2 = dt_s**3 / 6.0, 0.5 * dt_s * dt_s
    Gj = np.array([[d3, 0.0], [0.0, d3], [d2, 0.0], [0.0, d2], [dt_s, 0.0], [0.0, dt_s]])
    Q += jerk_sigma_mps3**2 * (Gj @ Gj.T)
    return F, Q


class DeckVelocityEstimator:
    """Kalman filter on the deck's horizontal ENU position (constant velocity or known turn).

    Between measurements the deck moves at constant velocity, or on a coordinated turn at a
    known rate (:func:`turn_transition`). State ``[px, py, vx, vy]`` (m, m/s), with
    ``jerk_sigma_mps3`` also ``[ax, ay]`` (m/s^2, :func:`process_model`). Feed it
    back-projected deck positions with :meth:`update` (with the turn rate the road imposes,
    if known:
    :func:`deckland.control.road_map.road_turn_rate_radps`); read :attr:`velocity_w_mps`.
    """

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the track; the velocity returns to the prior."""
        n = self.config.state_size
        self._x: FloatArray = np.zeros(n)
        self._x[2:4] = self.config.prior_velocity_w_mps
        self._P: FloatArray = np.diag([1e6, 1e6, 1.0, 1.0] + [
            self.config.accel_prior_sigma_mps2**2] * (n - 4))
        sigma = (
            self.config.prior_sigma_mps
            if self.config.prior_speed_mps is not None
            else self.config.no_prior_sigma_mps
        )
        self._P[2, 2] = self._P[3, 3] = sigma * sigma
        self._t_s: float | None = None
        self._rejections = 0
        self.n_updates = 0

    @property
    def velocity_w_mps(self) -> FloatArray:
        """(2,) current velocity estimate in ENU, m/s (the prior before any detection)."""
        return self._x[2:4].copy()

    @property
    def acceleration_w_mps2(self) -> FloatArray:
        """(2,) current acceleration estimate in ENU, m/s^2 (zero without its state)."""
        if self._x.shape[0] < 6:
            return np.zeros(2)
        return self._x[4:6].copy()

    def velocity_at_w_mps(self, t_s: float) -> FloatArray:
        """(2,) velocity predicted at ``t_s`` (the state's plus its acceleration), m/s."""
        v = self.velocity_w_mps
        if self._t_s is None or self._x.shape[0] < 6:
            return v
        k = accel_displacement_factors(t_s - self._t_s, self.config.accel_time_constant_s)[1]
        out: FloatArray = v + self._x[4:6] * k
        return out

    @property
    def velocity_sigma_mps(self) -> float:
        """Root of the mean velocity variance, m/s."""
        return float(math.sqrt(0.5 * (self._P[2, 2] + self._P[3, 3])))

    @property
    def state_t_s(self) -> float | None:
        """Time of the state (the newest fused or seeded measurement), s; None before any."""
        return self._t_s

    def position_w_m(self, t_s: float) -> FloatArray | None:
        """(2,) deck position predicted at ``t_s``, or None before the first detection."""
        if self._t_s is None:
            return None
        dt = t_s - self._t_s
        p: FloatArray = self._x[:2] + self._x[2:4] * dt
        if self._x.shape[0] == 6:
            tau = self.config.accel_time_constant_s
            if tau is None:
                p = p + 0.5 * self._x[4:6] * dt * dt
            else:
                p = p + accel_displacement_factors(dt, tau)[0] * self._x[4:6]
        return p

    def seed(self, deck_position_w_m: object, t_s: float, sigma_m: float) -> bool:
        """Set a rough deck position (e.g. from the laser trigger) before any detection.

        The velocity keeps its prior; the first detection then replaces the seeded position
        (it is not gated against it) and later ones refine both through the filter.

        Args:
            deck_position_w_m: (2,) or (3,) deck centre in ENU, metres (x, y used).
            t_s: Time of that position, seconds.
            sigma_m: Its standard deviation, metres (> 0).

        Returns:
            False (and nothing changes) if an input is not finite.
        """
        z = np.asarray(deck_position_w_m, dtype=np.float64).reshape(-1)[:2]
        if z.shape != (2,) or not np.all(np.isfinite(z)) or not math.isfinite(t_s):
            return False
        self._restart_position(z, t_s)
        sigma = positive_float(sigma_m, "sigma_m")
        self._P[0, 0] = self._P[1, 1] = sigma * sigma
        return True

    def seed_state(
        self, deck_position_w_m: object, velocity_w_mps: object, t_s: float, sigma_m: float,
        velocity_sigma_mps: float,
    ) -> bool:
        """Set a rough deck position *and* velocity before any detection (a far track).

        Like :meth:`seed`, the first detection replaces the position (not gated against it);
        the velocity is kept with ``velocity_sigma_mps`` and refined by later detections.

        Args:
            deck_position_w_m: (2,) deck centre in ENU, metres.
            velocity_w_mps: (2,) deck velocity in ENU, m/s.
            t_s: Time of that state, seconds.
            sigma_m: Position standard deviation, metres (> 0).
            velocity_sigma_mps: Velocity standard deviation, m/s (> 0).

        Returns:
            False (and nothing changes) if an input is not finite.
        """
        v = np.asarray(velocity_w_mps, dtype=np.float64).reshape(-1)[:2]
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            return False
        sv = positive_float(velocity_sigma_mps, "velocity_sigma_mps")
        if not self.seed(deck_position_w_m, t_s, sigma_m):
            return False
        self._x[2:4] = v
        self._P[2, 2] = self._P[3, 3] = sv * sv
        return True

    def _restart_position(self, z: FloatArray, t_s: float) -> None:
        self._x[:2] = z
        r2 = self.config.position_sigma_m**2
        self._P[:2, :] = 0.0
        self._P[:, :2] = 0.0
        self._P[0, 0] = self._P[1, 1] = r2
        self._t_s = t_s

    def shift_velocity(self, delta_w_mps: object) -> bool:
        """Add ``delta_w_mps`` to the velocity state (the frame it is measured in changed speed).

        A step of the odometry's velocity bias changes the speed of the frame the deck is
        tracked in by the same step; the deck's velocity in that frame changes with it.

        Args:
            delta_w_mps: (2,) or (3,) velocity change, ENU m/s (x, y used).

        Returns:
            False (and nothing changes) if it is not finite.
        """
        d = np.asarray(delta_w_mps, dtype=np.float64).reshape(-1)[:2]
        if d.shape != (2,) or not np.all(np.isfinite(d)):
            return False
        self._x[2:4] += d
        return True

    def innovation_d2(
        self, deck_position_w_m: object, t_s: float, yaw_rate_radps: float = 0.0
    ) -> float:
        """Squared Mahalanobis distance of a measurement from the track's prediction.

        The same statistic :meth:`update` gates with (chi-square, 2 degrees of freedom; the
        gate is :data:`INNOVATION_GATE_D2`), without changing the filter. NaN when there is no
        track to compare with (before the first detection, after only a seed, for an out-of-order
        or non-finite measurement).

        Args:
            deck_position_w_m: (2,) or (3,) deck centre in ENU, metres (x, y used).
            t_s: Exposure time of the image, seconds.
            yaw_rate_radps: The deck's turn rate over the prediction (0: constant velocity),
                rad/s.
        """
        z = np.asarray(deck_position_w_m, dtype=np.float64).reshape(-1)[:2]
        if (z.shape != (2,) or not np.all(np.isfinite(z)) or not math.isfinite(t_s)
                or self._t_s is None or self.n_updates == 0):
            return math.nan
        dt = t_s - self._t_s
        if not 0.0 < dt <= self.config.max_gap_s:
            return math.nan
        F, Q = process_model(dt, yaw_rate_radps, self.config.accel_sigma_mps2,
                             self.config.jerk_sigma_mps3, self.config.accel_time_constant_s)
        P_pred = F @ self._P @ F.T + Q
        S = P_pred[:2, :2] + np.eye(2) * self.config.position_sigma_m**2
        innov = z - (F @ self._x)[:2]
        return float(innov @ np.linalg.solve(S, innov))

    def update(
        self, deck_position_w_m: object, t_s: float, yaw_rate_radps: float = 0.0,
        sigma_scale: float = 1.0,
    ) -> bool:
        """Fuse one back-projected deck position.

        Args:
            deck_position_w_m: (2,) or (3,) deck centre in ENU, metres (x, y used).
            t_s: Exposure time of the image, seconds.
            yaw_rate_radps: The deck's turn rate since the previous measurement (0: constant
                velocity; from the road map: a coordinated turn), rad/s.
            sigma_scale: This measurement's standard deviation in units of
                ``position_sigma_m`` (above 1 for a less reliable one, below 1 for a more
                precise one, e.g. close range; non-finite or not positive counts as 1).

        Returns:
            True if the measurement was used; False if rejected (non-finite, out of order,
            outside the innovation gate).
        """
        z = np.asarray(deck_position_w_m, dtype=np.float64).reshape(-1)[:2]
        if z.shape != (2,) or not np.all(np.isfinite(z)) or not math.isfinite(t_s):
            return False
        if self._t_s is None or self.n_updates == 0:  # nothing yet, or only a rough seed
            self._restart_position(z, t_s)
            self.n_updates += 1
            return True
        dt = t_s - self._t_s
        if dt <= 0.0:
            if dt < -self.config.max_gap_s:
                _LOG.warning("detection time went back by %.3f s: estimator restarted", -dt)
                self.reset()
                self._restart_position(z, t_s)
                self.n_updates += 1
                return True
            return False
        if dt > self.config.max_gap_s:
            self._restart_position(z, t_s)
            self.n_updates += 1
            return True
        F, Q = process_model(dt, yaw_rate_radps, self.config.accel_sigma_mps2,
                             self.config.jerk_sigma_mps3, self.config.accel_time_constant_s)
        x_pred = F @ self._x
        P_pred = F @ self._P @ F.T + Q
        k = sigma_scale if math.isfinite(sigma_scale) and sigma_scale > 0.0 else 1.0
        S = P_pred[:2, :2] + np.eye(2) * (k * self.config.position_sigma_m)**2
        innov = z - x_pred[:2]
        d2 = float(innov @ np.linalg.solve(S, innov))
        if d2 > _CHI2_2DOF_999:
            self._rejections += 1
            if self._rejections >= self.config.max_rejections:
                _LOG.info("estimator: %d consecutive outliers, restarting", self._rejections)
                self._restart_position(z, t_s)
                self._rejections = 0
                return True
            return False
        self._rejections = 0
        K = P_pred[:, :2] @ np.linalg.inv(S)
        x_new = x_pred + K @ innov
        n = self._x.shape[0]
        P_new = (np.eye(n) - K @ np.eye(2, n)) @ P_pred
        if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(P_new))):
            return False
        self._x = x_new
        self._P = 0.5 * (P_new + P_new.T)
        self._t_s = t_s
        self.n_updates += 1
        return True
