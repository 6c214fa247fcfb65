"""Intercept guidance within the vehicle's limits: pure functions of the relative motion.

The UAV closes on a deck moving at (estimated) velocity ``v_t`` and must arrive *with* the
deck's velocity (a rendezvous, not a hit): the time-optimal law for a double integrator with
bounded acceleration ``a`` is bang-bang, whose feedback form commands the closing speed
``sqrt(2 a d)`` at distance ``d`` (brake at ``a`` and arrive at rest relative to the deck). Here
that closing speed is added to the deck's velocity along the line of sight, capped so that the
commanded ground speed stays within ``max_speed_mps`` (:func:`closing_speed_limit_mps`), and
made linear (gain ``k``) close in so the law is smooth at the deck.

Also: the straight constant-speed intercept time (:func:`intercept_time_s`), true proportional
navigation (:func:`pn_acceleration_w`), the deck's motion on a constant-turn path
(:func:`predict_constant_turn`, for a feed-forward that follows curves), the gap at which a
moving start matches speed as the vehicle arrives (:func:`moving_start_gap_m`), and whether a
target can be landed on at all (:func:`intercept_feasibility`: the vehicle faster than the UAV
can fly is not). Frames: 2-D horizontal ENU vectors (``_w``), metres, m/s, m/s^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from deckland._validate import FloatArray, as_float_array, positive_float
from deckland.control.estimator import accel_displacement_factors

__all__ = [
    "SPEED_SIGMA_MARGIN",
    "Feasibility",
    "InterceptLimits",
    "closing_speed_limit_mps",
    "curve_feed_forward_w",
    "intercept_catch_up_velocity_w",
    "intercept_feasibility",
    "intercept_time_s",
    "moving_start_gap_m",
    "pn_acceleration_w",
    "predict_constant_turn",
    "predict_turn_accel",
    "rendezvous_velocity_w",
]

#: Standard gravity, m/s^2.
G_MPS2 = 9.80665

#: A deck's speed is judged against the UAV's limit with this many standard deviations of its
#: estimate as margin: within it, it may still be catchable (chased at the limit); beyond it,
#: it is too fast (the attempt stops).
SPEED_SIGMA_MARGIN = 2.0


@dataclass(frozen=True)
class InterceptLimits:
    """What the intercept may ask of the vehicle (defaults: DJI M100 class).

    Attributes:
        max_speed_mps: Horizontal speed limit, m/s (M100: 17).
        max_tilt_rad: Tilt limit, radians (M100: 35 deg): horizontal acceleration up to
            ``g tan(max_tilt_rad)`` (6.9 m/s^2 at 35 deg).
        accel_fraction: Fraction of that acceleration the plan uses (the rest is margin for
            wind, drag and the velocity loop's lag), in (0, 1].
        speed_margin_mps: A deck faster than ``max_speed_mps - speed_margin_mps`` cannot be
            caught and matched with margin: not attempted.
        close_gain_per_s: Linear closing gain near the deck (the law is
            ``min(sqrt(2 a d), close_gain_per_s * d)``), 1/s.
    """

    max_speed_mps: float = 17.0
    max_tilt_rad: float = math.radians(35.0)
    accel_fraction: float = 0.6
    speed_margin_mps: float = 1.0
    close_gain_per_s: float = 1.2

    def __post_init__(self) -> None:
        positive_float(self.max_speed_mps, "max_speed_mps")
        t = positive_float(self.max_tilt_rad, "max_tilt_rad")
        if not t < math.radians(80.0):
            raise ValueError(f"max_tilt_rad: must be in (0, 80) deg, got {math.degrees(t)}")
        f = positive_float(self.accel_fraction, "accel_fraction")
        if f > 1.0:
            raise ValueError(f"accel_fraction: must be in (0, 1], got {f}")
        if not 0.0 <= self.speed_margin_mps < self.max_speed_mps:
            raise ValueError(
                f"speed_margin_mps: must be in [0, max_speed_mps), got {self.speed_margin_mps}"
            )
        positive_float(self.close_gain_per_s, "close_gain_per_s")

    @property
    def max_accel_mps2(self) -> float:
        """Horizontal acceleration the plan uses, m/s^2: ``fraction * g * tan(tilt)``."""
        return self.accel_fraction * G_MPS2 * math.tan(self.max_tilt_rad)


class Feasibility(Enum):
    """Whether an intercept is attempted."""

    FEASIBLE = "feasible"
    TARGET_TOO_FAST = "target_too_fast"  # the deck is faster than the UAV can fly with margin
    NO_ESTIMATE = "no_estimate"  # the deck's velocity is not finite


def _vec2(v: object, name: str) -> FloatArray:
    return as_float_array(np.asarray(v, dtype=np.float64).ravel(), name, (2,))


def intercept_feasibility(target_velocity_w_mps: object, limits: InterceptLimits) -> Feasibility:
    """Whether the UAV can catch the deck and match its velocity within its limits.

    Args:
        target_velocity_w_mps: (2,) deck velocity, m/s (non-finite: no estimate).
        limits: Vehicle limits.
    """
    v = np.asarray(target_velocity_w_mps, dtype=np.float64).ravel()
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        return Feasibility.NO_ESTIMATE
    if float(np.hypot(*v)) > limits.max_speed_mps - limits.speed_margin_mps:
        return Feasibility.TARGET_TOO_FAST
    return Feasibility.FEASIBLE


def closing_speed_limit_mps(
    target_velocity_w_mps: object, direction_w: object, max_speed_mps: float
) -> float:
    """Largest ``c >= 0`` with ``|v_t + c u| <= max_speed_mps``, m/s (0 if there is none).

    Args:
        target_velocity_w_mps: (2,) deck velocity ``v_t``, m/s.
        direction_w: (2,) direction ``u`` of the closing velocity (normalised here).
        max_speed_mps: Ground speed limit, m/s.
    """
    v = _vec2(target_velocity_w_mps, "target_velocity_w_mps")
    u = _vec2(direction_w, "direction_w")
    n = float(np.hypot(*u))
    if n < 1e-12:
        return 0.0
    u = u / n
    b = float(v @ u)
    disc = b * b - float(v @ v) + max_speed_mps * max_speed_mps
    if disc < 0.0:
        return 0.0
    return max(0.0, -b + math.sqrt(disc))


def rendezvous_velocity_w(
    rel_w_m: object, target_velocity_w_mps: object, limits: InterceptLimits
) -> FloatArray:
    """(2,) velocity to command to reach the deck with its velocity, in minimum time.

    ``v_t + c(d) u`` with ``u`` the line of sight, ``d`` the distance and
    ``c(d) = min(sqrt(2 a d), k d, c_max)``: the closing speed from which braking at ``a``
    stops exactly at the deck (bang-bang feedback), linear close in, and no more than the speed
    limit leaves (:func:`closing_speed_limit_mps`). The result's norm never exceeds
    ``max(|v_t|, max_speed_mps)``; call :func:`intercept_feasibility` first.

    Args:
        rel_w_m: (2,) aim point (deck) minus UAV, ENU metres.
        target_velocity_w_mps: (2,) deck velocity, m/s.
        limits: Vehicle limits.
    """
    rel = _vec2(rel_w_m, "rel_w_m")
    v_t = _vec2(target_velocity_w_mps, "target_velocity_w_mps")
    d = float(np.hypot(*rel))
    if d < 1e-9:
        return v_t.copy()
    u = rel / d
    c = min(math.sqrt(2.0 * limits.max_accel_mps2 * d), limits.close_gain_per_s * d,
            closing_speed_limit_mps(v_t, u, limits.max_speed_mps))
    out: FloatArray = v_t + c * u
    return out


def intercept_time_s(
    rel_w_m: object, target_velocity_w_mps: object, speed_mps: float
) -> float | None:
    """Earliest time a pursuer flying straight at ``speed_mps`` meets the deck, seconds.

    The smallest ``T > 0`` with ``|r + v_t T| = speed_mps * T`` (constant velocities), or None if
    the deck cannot be reached (it is as fast or faster and not coming closer).

    Args:
        rel_w_m: (2,) deck minus pursuer, ENU metres.
        target_velocity_w_mps: (2,) deck velocity, m/s.
        speed_mps: Pursuer's speed, m/s (> 0).
    """
    r = _vec2(rel_w_m, "rel_w_m")
    v = _vec2(target_velocity_w_mps, "target_velocity_w_mps")
    s = positive_float(speed_mps, "speed_mps")
    a = float(v @ v) - s * s
    b = 2.0 * float(r @ v)
    c = float(r @ r)
    if c < 1e-18:
        return 0.0
    if abs(a) < 1e-12:
        return -c / b if b < 0.0 else None
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    roots = [t for t in ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)) if t > 0.0]
    return min(roots) if roots else None


def pn_acceleration_w(
    rel_w_m: object, rel_velocity_w_mps: object, navigation_constant: float = 3.0
) -> FloatArray:
    """(2,) true proportional-navigation acceleration, m/s^2.

    ``a = N * V_c * lambda_dot`` perpendicular to the line of sight, with the line-of-sight rate
    ``lambda_dot = (r x v_r) / |r|^2`` and the closing speed ``V_c = -(r . v_r) / |r|``; zero on
    a collision course (constant bearing).

    Args:
        rel_w_m: (2,) target minus pursuer, metres.
        rel_velocity_w_mps: (2,) target velocity minus pursuer velocity, m/s.
        navigation_constant: ``N`` (3-5 typical).
    """
    r = _vec2(rel_w_m, "rel_w_m")
    vr = _vec2(rel_velocity_w_mps, "rel_velocity_w_mps")
    n = positive_float(navigation_constant, "navigation_constant")
    d2 = float(r @ r)
    if d2 < 1e-12:
        return np.zeros(2)
    d = math.sqrt(d2)
    los_rate = (r[0] * vr[1] - r[1] * vr[0]) / d2
    closing = -float(r @ vr) / d
    perp = np.array([-r[1], r[0]]) / d
    out: FloatArray = n * closing * los_rate * perp
    return out


def predict_constant_turn(
    position_w_m: object, velocity_w_mps: object, yaw_rate_radps: float, dt_s: float
) -> tuple[FloatArray, FloatArray]:
    """The deck ``dt_s`` later on a constant-speed, constant-turn-rate path.

    Args:
        position_w_m: (2,) position now, metres.
        velocity_w_mps: (2,) velocity now, m/s.
        yaw_rate_radps: Turn rate (positive counter-clockwise), rad/s.
        dt_s: Prediction horizon, seconds (may be negative).

    Returns:
        ``(position_w_m, velocity_w_mps)``, each (2,).
    """
    p = _vec2(position_w_m, "position_w_m")
    v = _vec2(velocity_w_mps, "velocity_w_mps")
    w, t = float(yaw_rate_radps), float(dt_s)
    if not (math.isfinite(w) and math.isfinite(t)):
        raise ValueError(f"yaw_rate_radps, dt_s: must be finite, got {yaw_rate_radps}, {dt_s}")
    th = w * t
    c, s = math.cos(th), math.sin(th)
    v_new = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
    if abs(th) < 1e-9:
        return p + v * t, v_new
    # integral of R(w tau) v over [0, t] = (1/w) [[s, c - 1], [1 - c, s]] v
    dp = np.array([s * v[0] - (1.0 - c) * v[1], (1.0 - c) * v[0] + s * v[1]]) / w
    return p + dp, v_new


def predict_turn_accel(
    position_w_m: object, velocity_w_mps: object, accel_w_mps2: object, yaw_rate_radps: float,
    dt_s: float, accel_time_constant_s: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The deck ``dt_s`` later on a constant turn, speeding up by its along-track acceleration.

    :func:`predict_constant_turn`, plus the acceleration's component along the velocity
    (``a_t = a . v / |v|``): ``a_t dt^2 / 2`` along the final direction and ``a_t dt`` on the
    speed (the component across the velocity is the turn's own, not counted twice). A
    standing deck (zero speed) only turns (nothing).

    Args:
        position_w_m: (2,) position now, metres.
        velocity_w_mps: (2,) velocity now, m/s.
        accel_w_mps2: (2,) acceleration now, m/s^2.
        yaw_rate_radps: Turn rate (positive counter-clockwise), rad/s.
        dt_s: Prediction horizon, seconds.
        accel_time_constant_s: The acceleration decays with this time constant (Singer,
            :func:`deckland.control.estimator.accel_displacement_factors`); None: held.

    Returns:
        ``(position_w_m, velocity_w_mps)``, each (2,).
    """
    p, v1 = predict_constant_turn(position_w_m, velocity_w_mps, yaw_rate_radps, dt_s)
    v = _vec2(velocity_w_mps, "velocity_w_mps")
    a = _vec2(accel_w_mps2, "accel_w_mps2")
    speed = float(np.hypot(*v))
    if speed <= 0.0:
        return p, v1
    a_t = float(a @ v) / speed
    t = float(dt_s)
    u1 = v1 / speed
    if accel_time_constant_s is None:
        return p + 0.5 * a_t * t * t * u1, v1 + a_t * t * u1
    k_p, k_v = accel_displacement_factors(t, accel_time_constant_s)
    return p + k_p * a_t * u1, v1 + k_v * a_t * u1


def curve_feed_forward_w(
    velocity_w_mps: object, yaw_rate_radps: float, lead_s: float
) -> FloatArray:
    """(2,) the deck's velocity ``lead_s`` ahead on its turn (feed-forward through curves).

    A vehicle whose velocity loop lags by ``lead_s`` follows a turning deck only if it is
    commanded the velocity the deck will have then: ``R(yaw_rate * lead_s) v``.
    """
    return predict_constant_turn(np.zeros(2), velocity_w_mps, yaw_rate_radps, lead_s)[1]


def moving_start_gap_m(target_speed_mps: float, accel_mps2: float) -> float:
    """Distance behind the UAV at which the deck must be when the UAV starts from rest.

    Accelerating at ``a`` the UAV reaches the deck's speed ``V`` after ``V / a`` seconds and
    ``V^2 / (2a)`` metres, while the deck covers ``V^2 / a``: they meet at equal speed when the
    deck started ``V^2 / (2a)`` behind.
    """
    v = float(target_speed_mps)
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"target_speed_mps: must be finite and >= 0, got {target_speed_mps}")
    a = positive_float(accel_mps2, "accel_mps2")
    return v * v / (2.0 * a)


def intercept_catch_up_velocity_w(
    position_w_m: object,
    rel_w_m: object,
    deck_velocity_w_mps: object,
    deck_yaw_rate_radps: float,
    limits: InterceptLimits,
    *,
    hold_height_m: float,
    vertical_gain_per_s: float,
    lead_s: float,
    road_w: object | None = None,
    deck_plane_z_w_m: float | None = None,
    uav_velocity_w_mps: object | None = None,
    approach_above_deck_m: float = 2.0,
    approach_slope: float = 0.4,
    descend_behind: bool = False,
    lateral_hold_behind_m: float = 0.0,
) -> FloatArray:
    """(3,) ENU catch-up velocity: the minimum-time rendezvous with the deck, within limits.

    The deck's velocity ``lead_s`` ahead on its turn (:func:`curve_feed_forward_w`) plus the
    bang-bang closing speed toward it (:func:`rendezvous_velocity_w`); the height is held at
    ``hold_height_m``. A deck the UAV cannot catch (:func:`intercept_feasibility` not
    FEASIBLE) is not chased: the UAV holds its position (zero horizontal velocity).

    Args:
        position_w_m: (3,) UAV position, ENU metres.
        rel_w_m: (2,) predicted deck centre minus UAV, metres.
        deck_velocity_w_mps: (2,) deck velocity estimate, m/s.
        deck_yaw_rate_radps: The deck's turn rate estimate, rad/s (0 if unknown).
        limits: Vehicle limits.
        hold_height_m: Height to hold, ENU z, metres.
        vertical_gain_per_s: Height gain, 1/s.
        lead_s: Feed-forward lead (the vehicle's velocity response lag), seconds.
        road_w: (2,) unit road direction: if given, the command never flies backwards along it
            (a deck still behind is awaited, not flown to).
        deck_plane_z_w_m: The deck's height, ENU z, metres: if given, once the deck is ahead
            (along ``road_w``) the height closes in on ``deck + max(approach_above_deck_m,
            approach_slope * distance)`` (never above ``hold_height_m``), so the descent starts
            during the chase.
        uav_velocity_w_mps: (2,) or (3,) UAV velocity: if given, that approach also waits until
            the UAV flies at least about the deck's speed (no longer falling behind).
        approach_above_deck_m: Lowest height above the deck of that approach, metres.
        approach_slope: Height above the deck per metre of horizontal distance.
        descend_behind: The approach descent also while the deck is still behind (a moving
            start facing the traffic: the deck comes up from behind, in the camera's view).
        lateral_hold_behind_m: If > 0 (with ``road_w``): while the deck is more than this
            behind, the UAV does not steer across the road toward it (a far deck on a curve is
            off the road line it will arrive on; the UAV waits over the road), metres.
    """
    p = as_float_array(np.asarray(position_w_m, dtype=np.float64).ravel(), "position_w_m", (3,))
    out = np.zeros(3)
    height = float(hold_height_m)
    rel = _vec2(rel_w_m, "rel_w_m")
    ahead = road_w is None or float(rel @ _vec2(road_w, "road_w")) > 0.0
    if uav_velocity_w_mps is not None and not descend_behind:  # and not falling behind
        dv = _vec2(np.asarray(uav_velocity_w_mps, dtype=np.float64).ravel()[:2], "uav_velocity")
        ahead = ahead and float(np.hypot(*dv)) >= float(np.hypot(*_vec2(
            deck_velocity_w_mps, "deck_velocity_w_mps"))) - 0.5
    if deck_plane_z_w_m is not None and (ahead or descend_behind):
        d = float(np.hypot(*rel))
        height = min(height, float(deck_plane_z_w_m)
                     + max(approach_above_deck_m, approach_slope * d))
    out[2] = float(vertical_gain_per_s) * (height - float(p[2]))
    if intercept_feasibility(deck_velocity_w_mps, limits) is not Feasibility.FEASIBLE:
        return out
    w = float(deck_yaw_rate_radps) if math.isfinite(float(deck_yaw_rate_radps)) else 0.0
    v_ff = curve_feed_forward_w(deck_velocity_w_mps, w, lead_s)
    aim = rel
    if road_w is not None and lateral_hold_behind_m > 0.0:
        u_road = _vec2(road_w, "road_w")
        along = float(rel @ u_road)
        if along < -lateral_hold_behind_m:
            aim = along * u_road
            v_ff = float(v_ff @ u_road) * u_road
    v = rendezvous_velocity_w(aim, v_ff, limits)
    if road_w is not None:
        u = _vec2(road_w, "road_w")
        back = float(v @ u)
        if back < 0.0:
            v = v - back * u
    out[:2] = v
    return out
