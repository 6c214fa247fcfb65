"""The deck's estimated motion: its filter, its path, the road map and the feed-forward's trim.

:class:`DeckTrack` keeps what the mission knows of the deck's motion (as ArduPilot's
``AC_PrecLand`` keeps its target estimator): the deck-velocity Kalman filter
(:class:`deckland.control.estimator.DeckVelocityEstimator`, in the landing frame of
:mod:`deckland.mission.odometry`), the path fit that gives its turn rate and tells a diverged
track (:class:`deckland.mission.path.DeckPathEstimator`), the deck's place on the road map when
one is configured, and the feed-forward's integral trim. It answers where the deck is and how
it moves at a given time (on the road with a map, along its own turn without one), and what the
velocity feed-forward should be after the vehicle's response lag.

Frames: ENU (x east, y north), metres, seconds.
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray
from deckland.control.estimator import DeckVelocityEstimator
from deckland.control.intercept import predict_turn_accel
from deckland.control.road_map import (
    RoadMap,
    curvature_bounds_per_m,
    nearest_arc_length_m,
    predict_on_road,
    road_fits_track,
    road_turn_rate_radps,
)
from deckland.frames import wrap_angle
from deckland.mission.config import MissionConfig
from deckland.mission.path import DeckPathEstimator

__all__ = ["DeckTrack", "trim_step_w"]

#: Largest feed-forward trim (:meth:`DeckTrack.step_trim`), m/s.
_MAX_TRIM_MPS = 1.0
#: The trim integrates only velocity errors below this (near the speed match), m/s.
_TRIM_MAX_ERROR_MPS = 0.6


def trim_step_w(
    trim_w_mps: FloatArray, velocity_error_w_mps: FloatArray, rel_w_m: FloatArray | None,
    dt_s: float, velocity_gain_per_s: float, offset_gain_per_s2: float,
) -> FloatArray:
    """(2,) one step of the feed-forward's trim (:meth:`DeckTrack.step_trim`).

    ``trim + dt * (velocity_gain * e + offset_gain * rel)``, bounded in norm by
    :data:`_MAX_TRIM_MPS`; unchanged while ``|e| > _TRIM_MAX_ERROR_MPS`` (a transient, not a
    steady deficit) or for non-finite inputs.

    Args:
        trim_w_mps: (2,) current trim, ENU m/s.
        velocity_error_w_mps: (2,) deck velocity minus the UAV's, ENU m/s.
        rel_w_m: (2,) deck centre minus the UAV, ENU metres; None: no offset term.
        dt_s: Time step, s (negative counts as 0).
        velocity_gain_per_s: Gain of the velocity-error term, 1/s.
        offset_gain_per_s2: Gain of the offset term (the integral gain of a PI servo), 1/s^2.
    """
    e = np.asarray(velocity_error_w_mps, dtype=np.float64).reshape(-1)[:2]
    trim = np.asarray(trim_w_mps, dtype=np.float64)
    if not np.all(np.isfinite(e)) or float(np.hypot(*e)) > _TRIM_MAX_ERROR_MPS:
        return trim.copy()
    step = velocity_gain_per_s * e
    if rel_w_m is not None and offset_gain_per_s2 > 0.0:
        r = np.asarray(rel_w_m, dtype=np.float64).reshape(-1)[:2]
        if np.all(np.isfinite(r)):
            step = step + offset_gain_per_s2 * r
    out: FloatArray = trim + max(float(dt_s), 0.0) * step
    n = float(np.hypot(*out))
    if not math.isfinite(n):
        return trim.copy()
    return out if n <= _MAX_TRIM_MPS else out * (_MAX_TRIM_MPS / n)




class DeckTrack:
    """The deck's estimated motion (see the module docstring).

    Args:
        config: Mission parameters (the filter's, the road map, the response lag, the trim's
            gains, whether guidance is intercept guidance).
    """

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        self.estimator = DeckVelocityEstimator(config.estimator_config())
        self.path = DeckPathEstimator()  # the deck's turn rate (issue 11's feed-forward)
        self.road: RoadMap | None = config.road_map()
        self.reset()

    def reset(self) -> None:
        """Forget the track and the trim."""
        self.forget()
        self._road_cache: dict[tuple[float | None, ...], tuple[FloatArray, FloatArray]] = {}
        self._trim_w: FloatArray = np.zeros(2)

    def forget(self) -> None:
        """Restart the track (a new wait for the vehicle); the trim is kept."""
        self.estimator.reset()
        self.path.reset()
        self._road_s_m: float | None = None  # the deck's arc length on the road map
        self._road_fits = True  # whether the deck's track fits the map (road_fits_track)

    def fuse(self, deck_w: FloatArray, det_t_s: float, reanchor: bool,
             sigma_scale: float = 1.0) -> None:
        """Feed a measured deck position to the velocity estimator (and the path fit).

        With ``reanchor`` (after a long odometry gap the landing frame has shifted by an
        unknown amount, :attr:`deckland.mission.odometry.OdometryConditioner.frame_shifted`)
        an established track's position is re-seeded at the measurement (its velocity is
        kept). ``sigma_scale``: the measurement's standard deviation in units of the filter's
        (:meth:`deckland.control.estimator.DeckVelocityEstimator.update`).
        """
        if reanchor and self.estimator.n_updates > 0:
            self.estimator.seed(deck_w[:2], det_t_s, self.estimator.config.position_sigma_m)
            self.path.reset()
        else:
            self.estimator.update(deck_w[:2], det_t_s, self.road_turn_rate_radps(), sigma_scale)
        self._update_road_s()
        self.path.update(deck_w[:2], det_t_s)

    # --- the feed-forward and its trim ------------------------------------------------------

    def velocity_ff_w(self, t_now_s: float | None) -> FloatArray | None:
        """(2,) the deck's velocity after the vehicle's response lag, trimmed (ENU m/s).

        The lag is ``velocity_response_tau_s``, plus ``feed_forward_lead_s`` on the road map
        (its curves are known; the deck's own estimated turn is not led further: its noise
        would be).

        On the road map with one, else along the deck's own turn with intercept guidance;
        None otherwise (the feed-forward is then the filter's velocity).
        """
        tau = self.config.velocity_response_tau_s
        ahead = self.on_road(t_now_s, tau + self.config.feed_forward_lead_s)
        if ahead is None:
            ahead = self.on_turn(t_now_s, tau)
        return None if ahead is None else ahead[1] + self._trim_w

    @property
    def trim_w_mps(self) -> FloatArray:
        """(2,) the feed-forward's trim (:meth:`step_trim`), ENU m/s."""
        return self._trim_w.copy()

    def clear_trim(self) -> None:
        """Zero the trim (not servoing on the deck)."""
        self._trim_w = np.zeros(2)

    def step_trim(self, uav_velocity_w_mps: FloatArray, rel_w_m: FloatArray | None,
                  dt_s: float) -> None:
        """Integrate the speed deficit and the offset from the deck into the trim.

        Only near the speed match (``|v_deck - v_uav| <= _TRIM_MAX_ERROR_MPS``, not the
        catch-up's transient) the trim (:func:`trim_step_w`) grows by
        ``dt * (velocity_trim_gain * (v_deck - v_uav) + offset_trim_gain * rel)``, bounded by
        :data:`_MAX_TRIM_MPS`. The offset term is the integral action of a PI servo: a steady
        disturbance of the velocity loop (the residual compass bias rotating a highway-speed
        feed-forward, ``v * bias``: 0.35 m/s at 36 km/h and 2 deg) leaves no steady offset.

        Args:
            uav_velocity_w_mps: (3,) or (2,) the UAV's (odometry) velocity, ENU m/s.
            rel_w_m: (2,) the predicted deck centre minus the UAV, ENU metres; None while the
                deck is not seen (no offset term).
            dt_s: Time step, s.
        """
        e = self.estimator.velocity_w_mps - np.asarray(uav_velocity_w_mps,
                                                       dtype=np.float64)[:2]
        self._trim_w = trim_step_w(self._trim_w, e, rel_w_m, dt_s,
                                   self.config.velocity_trim_gain_per_s,
                                   self.config.offset_trim_gain_per_s2)

    # --- the deck on the road map (issue 11: through the curves) ----------------------------

    def on_road(self, t_now_s: float | None, lead_s: float) -> tuple[FloatArray, FloatArray] | None:
        """The deck's (position, velocity) ``lead_s`` after the tick, carried along the road.

        From the filter's newest state (its measurement time) by :func:`predict_on_road`; None
        without a map, a deck track or a tick time, or when the deck's track does not fit the
        map (:func:`road_fits_track`).
        """
        road, t_now, t_x = self._fitting_road(), t_now_s, self.estimator.state_t_s
        if road is None or t_now is None or t_x is None or self.estimator.n_updates == 0:
            return None
        x = self.estimator.position_w_m(t_x)
        v = self.estimator.velocity_w_mps
        if x is None or not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            return None
        # the same prediction is asked several times a tick: keep the tick's answers
        key = (t_now, t_x, lead_s, self._road_s_m, *x.tolist(), *v.tolist())
        hit = self._road_cache.get(key)
        if hit is None:
            if len(self._road_cache) > 8:
                self._road_cache.clear()
            # the deck's lane: the centreline (its offset from the map is the map's
            # misalignment, about the UAV's GPS error, a translation)
            a = self.estimator.acceleration_w_mps2 if self.config.estimator_jerk_sigma_mps3 \
                is not None else None
            hit = predict_on_road(road, x, v, t_now - t_x + max(lead_s, 0.0), self._road_s_m,
                                  lane_offset_m=0.0, accel_w_mps2=a)
            self._road_cache[key] = hit
        return hit

    def on_turn(self, t_now_s: float | None, lead_s: float) -> tuple[FloatArray, FloatArray] | None:
        """The deck's (position, velocity) ``lead_s`` after the tick on its own estimated path.

        Without a map (the endless road), with intercept guidance: from the filter's newest
        state along a constant turn at the track's turn rate (:class:`DeckPathEstimator`),
        the filter's acceleration along the velocity added (its part across the velocity is
        the turn's own): through a blind final the deck keeps turning with the road and
        speeding up or braking with the traffic, as it did while seen. None otherwise.
        """
        t_now, t_x = t_now_s, self.estimator.state_t_s
        if (not self.config.intercept_guidance or t_now is None or t_x is None
                or self.estimator.n_updates == 0):
            return None
        x = self.estimator.position_w_m(t_x)
        v = self.estimator.velocity_w_mps
        if x is None or not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            return None
        a = self.estimator.acceleration_w_mps2
        if not np.all(np.isfinite(a)):
            a = np.zeros(2)
        return predict_turn_accel(x, v, a, self.path.yaw_rate_radps,
                                  t_now - t_x + max(lead_s, 0.0),
                                  self.estimator.config.accel_time_constant_s)

    def predicted(
        self, t_now_s: float | None, lead_s: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """The deck's (position, velocity) ``lead_s`` after the tick on its predicted path.

        On the road map (:meth:`on_road`: with a map and a track that fits it), else along its
        own turn (:meth:`on_turn`: with intercept guidance and a track); None otherwise.
        """
        on_road = self.on_road(t_now_s, lead_s)
        return on_road if on_road is not None else self.on_turn(t_now_s, lead_s)

    def position_now_w(self, t_now_s: float | None) -> FloatArray | None:
        """(2,) the deck's predicted position at the tick (on the road with a map)."""
        if t_now_s is None:
            return None
        now = self.predicted(t_now_s, 0.0)
        return now[0] if now is not None else self.estimator.position_w_m(t_now_s)

    def velocity_now_w(self, t_now_s: float | None) -> FloatArray:
        """(2,) the deck's predicted velocity at the tick (turned with the road with a map)."""
        now = self.predicted(t_now_s, 0.0)
        return now[1] if now is not None else self.estimator.velocity_w_mps

    def road_velocity(self, t_now_s: float | None) -> tuple[FloatArray | None, float | None]:
        """``(deck_road_velocity_w_mps, deck_road_heading_rad)`` of :class:`Belief`."""
        road = self._fitting_road()
        if road is None:
            return None, None
        ahead = self.on_road(t_now_s, self.config.velocity_response_tau_s)
        now = self.on_road(t_now_s, 0.0)
        if ahead is None or now is None:
            return None, None
        s_now, _ = nearest_arc_length_m(road, now[0], self._road_s_m)
        heading = road.heading_at_rad(s_now)
        s_ahead, _ = nearest_arc_length_m(road, ahead[0], s_now)
        h = road.heading_at_rad(s_ahead)
        u = np.array([math.cos(h), math.sin(h)])
        speed = max(float(ahead[1] @ u), 0.0)
        return speed * u + self._trim_w, wrap_angle(heading)

    def road_curvature_bounds_per_m(
        self, t_now_s: float | None, ahead_s: float, margin_m: float
    ) -> tuple[float, float]:
        """``(smallest, largest)`` curvature of the road where the deck drives next, 1/m.

        Over the road from ``margin_m`` behind the deck's estimated arc length at ``t_now_s`` to
        ``margin_m`` beyond where it will be ``ahead_s`` later at its estimated speed
        (:func:`deckland.control.road_map.curvature_bounds_per_m`). The margin is the map's
        misalignment along the road: the deck's position is measured in the odometry frame,
        off the map by the GPS error, so where a curve begins is known only to about that.
        ``(0, 0)`` without a map that fits the track, or before a track.
        """
        road, t_x, s_x = self._fitting_road(), self.estimator.state_t_s, self._road_s_m
        if road is None or t_x is None or s_x is None or t_now_s is None:
            return 0.0, 0.0
        speed = float(np.hypot(*self.estimator.velocity_w_mps))
        if not math.isfinite(speed):
            return 0.0, 0.0
        s_now = s_x + speed * max(t_now_s - t_x, 0.0)
        margin = max(margin_m, 0.0)
        return curvature_bounds_per_m(road, s_now - margin,
                                      s_now + speed * max(ahead_s, 0.0) + margin)

    def road_turn_rate_radps(self) -> float:
        """The turn rate the road imposes on the deck's current estimate, rad/s (0: no map)."""
        road, t_x = self._fitting_road(), self.estimator.state_t_s
        if road is None or t_x is None or self.estimator.n_updates == 0:
            return 0.0
        x = self.estimator.position_w_m(t_x)
        if x is None:
            return 0.0
        return road_turn_rate_radps(road, x, self.estimator.velocity_w_mps, self._road_s_m)

    def _fitting_road(self) -> RoadMap | None:
        """The road map while the deck's track fits it (its last fusion), else None."""
        return self.road if self._road_fits else None

    def _update_road_s(self) -> None:
        """The arc length of the deck's filtered position, searched near the previous one.

        Kept from fusion to fusion so that where the road crosses itself (the figure 8's
        crossing) the deck stays on the branch it drives on; None without a map or a track.
        """
        road, t_x = self.road, self.estimator.state_t_s
        if road is None or t_x is None or self.estimator.n_updates == 0:
            self._road_s_m = None
            return
        x = self.estimator.position_w_m(t_x)
        if x is None or not np.all(np.isfinite(x)):
            return
        self._road_s_m, lateral_m = nearest_arc_length_m(road, x, self._road_s_m)
        self._road_fits = road_fits_track(road, self._road_s_m, lateral_m,
                                          self.estimator.velocity_w_mps)
