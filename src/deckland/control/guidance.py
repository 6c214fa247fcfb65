"""Guidance per mission state: the belief in, a raw command candidate out (pure functions).

Each law reads what the mission believes (:class:`GuidanceBelief`: the UAV's corrected
odometry, the deck's predicted position and velocity, the servo features propagated to the
tick) and returns a raw ``[vx, vy, vz, yaw_rate]`` command in the heading frame H (m/s, rad/s),
not yet shaped or saturated (the mission passes it through the response precompensation and
:class:`deckland.control.limits.CommandLimiter`). ``control`` does not know the mission's
states: the mission picks the law of its state.

Laws (Keipour et al., Sensors 2022, Sections 3.2-3.5):

* :func:`goto_hover_command`: fly to the hover point, yaw along the road (also holding there
  while waiting, and after FAILED).
* :func:`catch_up_command`: along the road toward a point behind the predicted deck.
* :func:`abort_command`: climb, flying with the deck while low over it, then in place.
* :func:`ibvs_servo_command` with :func:`descent_guard`: IBVS + the deck's velocity fed forward.
* :func:`blind_final_command`: the deck's velocity, steering toward its predicted centre,
  descending.
* :func:`touchdown_command`: the deck's velocity, descending fast.
* :func:`gimbal_pitch_at_deck_rad`: the gimbal pitch that looks at the predicted deck.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from deckland._validate import FloatArray
from deckland.control.estimator import feed_forward_heading
from deckland.control.ibvs import IbvsController
from deckland.control.intercept import (
    SPEED_SIGMA_MARGIN,
    InterceptLimits,
    intercept_catch_up_velocity_w,
)
from deckland.control.tracker import (
    TrackerGains,
    goto_velocity_w,
    heading_from_world,
    line_velocity_w,
    track_command,
)
from deckland.frames import camera_from_body, wrap_angle

__all__ = [
    "DECK_SPEED_MEASURED_UPDATES",
    "GuidanceBelief",
    "GuidanceParams",
    "ServoFeatures",
    "abort_command",
    "blind_committed",
    "blind_contact_time_s",
    "blind_feed_forward",
    "blind_final_command",
    "catch_up_command",
    "curve_hold",
    "deck_within",
    "depth_aware_features",
    "depth_scheduled_ibvs",
    "descent_guard",
    "feed_forward",
    "gimbal_pitch_at_deck_rad",
    "goto_hover_command",
    "ibvs_servo_command",
    "lead_relative_position_w",
    "predicted_touchdown_offset_m",
    "touchdown_command",
    "unseen_speed_cap_mps",
]


@dataclass(frozen=True)
class ServoFeatures:
    """The newest detection's servo features, in the camera they are expressed in.

    Attributes:
        s: (5, 2) normalized features of the detection's frame (ellipse centre + 4 corners).
        h_R_c: (3, 3) orientation of their camera in the heading frame H.
        s_now: (5, 2) ``s`` propagated from the frame's exposure to the tick's time, or ``s``
            itself without latency compensation.
    """

    s: FloatArray
    h_R_c: FloatArray
    s_now: FloatArray


class GuidanceBelief(Protocol):
    """What the guidance laws read of the mission's belief (all in ENU unless named H)."""

    @property
    def position_w_m(self) -> FloatArray | None:
        """(3,) UAV position (height corrected by the lidar), metres; None without odometry."""
        ...

    @property
    def yaw_rad(self) -> float:
        """UAV yaw corrected by the compass bias (the last known one), radians."""
        ...

    @property
    def deck_velocity_w_mps(self) -> FloatArray:
        """(2,) estimated deck velocity, m/s (the prior before any detection)."""
        ...

    @property
    def deck_relative_w_m(self) -> FloatArray | None:
        """(2,) predicted deck centre minus the UAV's position, metres; None if unknown."""
        ...

    @property
    def deck_relative_lagged_w_m(self) -> FloatArray | None:
        """(2,) the same predicted after the vehicle's extra response lag; None if unknown."""
        ...

    @property
    def deck_relative_velocity_w_mps(self) -> FloatArray | None:
        """(2,) deck velocity minus the UAV's, m/s; None without odometry."""
        ...

    @property
    def height_above_deck_m(self) -> float:
        """Body height above the deck, metres (NaN if unknown)."""
        ...

    @property
    def height_from_odometry(self) -> bool:
        """Whether that height is the odometry's alone (the down lidar's spot off the deck)."""
        ...

    @property
    def servo_features(self) -> ServoFeatures | None:
        """Fresh servo features (None if none, or older than the hold time)."""
        ...

    @property
    def lost_s(self) -> float:
        """Time the deck has been lost, s (0 while it is seen; inf if never seen)."""
        ...

    @property
    def landing_curvature_per_m(self) -> float:
        """The road's largest absolute curvature where the deck drives while landing, 1/m.

        0 without a road map.
        """
        ...

    @property
    def landing_curve_change_per_m(self) -> float:
        """Change of the road's curvature where the deck drives while the UAV lands, 1/m.

        0 without a road map (see
        :meth:`deckland.mission.deck_track.DeckTrack.road_curvature_bounds_per_m`).
        """
        ...


@dataclass(frozen=True)
class GuidanceParams:
    """Static parameters of the guidance laws (built by ``MissionConfig.guidance_params``).

    Attributes:
        hover_point_w_m: (2,) ENU point of the road to hover over, metres.
        hover_height_m: Hover height, ENU z, metres.
        road_direction_rad: The vehicle's direction of travel (ENU yaw), radians.
        gains: Path-tracker gains.
        catch_up_speed_margin_mps: Catch-up speed above the deck's, m/s.
        catch_up_gain_per_s: Catch-up gain on the position error, 1/s.
        catch_up_standoff_m: Catch-up aim point behind the deck, metres.
        abort_climb_mps: Climb speed of an abort, m/s.
        blind_position_gain_per_s: Blind final's gain toward the predicted deck, 1/s.
        blind_descent_mps: Blind final's descent speed, m/s.
        touchdown_descent_mps: Touchdown's descent speed, m/s.
        descent_cone_slope: Descent cone: the deck within ``0.3 m + slope * height``.
        servo_horizontal_gain_per_s: Metric horizontal gain the IBVS correction is raised to
            by depth (:func:`depth_scheduled_ibvs`), 1/s; 0 = unscheduled.
        servo_vertical_gain_per_s: The same for the descent, 1/s; 0 = unscheduled.
        servo_descent_max_mps: Fastest SERVO descent, m/s.
        fast_descent_cone_slope: The descent is scheduled up only while the deck is within
            ``0.3 m + slope * height`` (a tighter cone than ``descent_cone_slope``'s).
        commit_offset_m: The blind final descends only while the predicted touchdown offset
            (:func:`predicted_touchdown_offset_m`) is within this, m.
        blind_drift_mps: Drift rate of the blind prediction (:func:`blind_committed`), m/s;
            0 = none.
        contact_max_offset_m: Largest predicted touchdown offset, drift included, that still
            lands on the deck (:func:`blind_committed`), m.
        lidar_landing_height_m: Height above the deck where TOUCHDOWN's fast descent starts
            (:func:`blind_contact_time_s`), m.
        touchdown_position_gain_per_s: TOUCHDOWN's gain toward the predicted deck centre, 1/s.
        touchdown_max_correction_mps: Largest speed of the blind final's and TOUCHDOWN's
            correction toward the predicted deck centre, m/s (it is slip at contact).
        intercept: Limits of the intercept catch-up (:mod:`deckland.control.intercept`); None:
            the paper's catch-up along the road.
        lead_s: Feed-forward lead of the intercept catch-up on the deck's turn, seconds.
        yaw_target_rad: Yaw of the tracker-flown states (None: ``road_direction_rad``; facing
            the traffic: the road direction + pi).
        deck_plane_z_w_m: The deck's height (ENU z), metres: the intercept catch-up descends
            toward it as it closes (None: holds the hover height).
        rendezvous_lead_s: The intercept catch-up aims at the relative position predicted this
            far ahead at the current relative velocity (:func:`lead_relative_position_w`): a
            velocity loop lagging by about this starts (and brakes) in time, seconds; 0 = none.
        turn_ahead_m: Facing the traffic, the catch-up turns to the road direction once a
            detected deck is more than this (at most :data:`TURN_AHEAD_SEEN_M`) ahead of it,
            and turns back only once the deck is more than this behind (a deck alongside is
            servoed on facing the traffic, without a half turn that hides it), metres.
        descend_behind: The intercept catch-up's approach descent also while the deck is still
            behind, coming up in the camera's view (the moving start facing the traffic).
        lateral_hold_behind_m: While the deck is more than this behind, the intercept
            catch-up flies along the road only (no steering across toward a far deck), m; 0 =
            off.
        rendezvous_ahead_m: The intercept catch-up aims this far ahead of the deck along the
            road (facing the traffic, the camera keeps the deck behind and below, where the
            gimbal can look; a deck ahead is out of its reach), metres.
        depth_aware_target: IBVS aims the deck's centre where the landing pose's offset from
            the camera puts it at the current depth (:func:`depth_aware_features`), not at
            ``s*``'s normalized centre (which, high above the deck, is a metric offset
            ``Z / Z*`` times larger).
        low_guard_height_m: Below this height above the deck, SERVO descends only while the
            deck centre predicted at touchdown (:func:`predicted_touchdown_offset_m`, the
            relative velocity included) is within ``commit_offset_m``: it does not reach the
            blind phase still sliding off the deck (a speed deficit at highway speed), m; 0 =
            off.
        low_cone_height_m: Below this height above the deck SERVO descends only while the
            deck (after the vehicle's extra response lag) is within ``low_cone_radius_m``
            horizontally, whatever the descent cone allows, m; 0 = off.
        low_cone_radius_m: That radius, m.
        odometry_height_hold_m: Below this height above the deck SERVO does not descend while
            that height is the odometry's alone (:attr:`GuidanceBelief.height_from_odometry`),
            m; 0 = off.
        final_descent_mps: With the low guard, below ``low_guard_height_m`` and while the
            deck centre predicted at touchdown is within ``commit_offset_m``, SERVO descends at
            least this fast (the law's own descent slows as it nears ``Z*``: the deck then
            drifts out of view before the lidar's landing height), m/s; 0 = off.
        blind_drift_sigma_factor: The blind commitment's drift rate is at least this times
            the deck filter's velocity standard deviation (an uncertain velocity, e.g. a
            vehicle accelerating, is no ground for a blind descent); 0 = off.
        blind_max_relative_speed_mps: No blind descent while the UAV's horizontal speed
            relative to the deck exceeds this, m/s; 0 = off.
        curve_hold_height_m: While the road's curvature changes where the deck drives
            during the rest of the landing (:attr:`GuidanceBelief.landing_curve_change_per_m`
            above ``curve_hold_per_m``), SERVO descends no lower than this height above the
            deck (it climbs back to it), and no blind descent or touchdown starts: the deck's
            predicted path through a curve's entry or exit is only as good as the map's
            alignment, m; 0 = off.
        curve_hold_per_m: That threshold on the change of curvature, 1/m.
        abort_clear_height_m: :func:`abort_command` flies with the deck while lower than this
            above it, metres; 0 = climbs in place at once.
    """

    hover_point_w_m: tuple[float, float]
    hover_height_m: float
    road_direction_rad: float
    gains: TrackerGains
    catch_up_speed_margin_mps: float
    catch_up_gain_per_s: float
    catch_up_standoff_m: float
    abort_climb_mps: float
    blind_position_gain_per_s: float
    blind_descent_mps: float
    touchdown_descent_mps: float
    descent_cone_slope: float
    servo_horizontal_gain_per_s: float = 0.0
    servo_vertical_gain_per_s: float = 0.0
    servo_descent_max_mps: float = math.inf
    fast_descent_cone_slope: float = 0.0
    commit_offset_m: float = math.inf
    blind_drift_mps: float = 0.0
    contact_max_offset_m: float = math.inf
    lidar_landing_height_m: float = 0.0
    touchdown_position_gain_per_s: float = 0.0
    touchdown_max_correction_mps: float = math.inf
    intercept: InterceptLimits | None = None
    lead_s: float = 0.0
    yaw_target_rad: float | None = None
    deck_plane_z_w_m: float | None = None
    rendezvous_lead_s: float = 0.0
    turn_ahead_m: float = 0.0
    descend_behind: bool = False
    lateral_hold_behind_m: float = 0.0
    rendezvous_ahead_m: float = 0.0
    depth_aware_target: bool = False
    low_guard_height_m: float = 0.0
    low_cone_height_m: float = 0.0
    low_cone_radius_m: float = math.inf
    odometry_height_hold_m: float = 0.0
    final_descent_mps: float = 0.0
    blind_drift_sigma_factor: float = 0.0
    blind_max_relative_speed_mps: float = 0.0
    curve_hold_height_m: float = 0.0
    curve_hold_per_m: float = math.inf
    abort_clear_height_m: float = 0.0

    @property
    def hover_w_m(self) -> FloatArray:
        """(3,) the hover point with its height, ENU metres."""
        return np.array([self.hover_point_w_m[0], self.hover_point_w_m[1], self.hover_height_m])

    @property
    def yaw_rad(self) -> float:
        """Yaw target of the tracker-flown states (ENU), radians."""
        return self.road_direction_rad if self.yaw_target_rad is None else self.yaw_target_rad

    @property
    def road_w(self) -> FloatArray:
        """(2,) unit vector of the road direction, ENU."""
        return np.array([math.cos(self.road_direction_rad), math.sin(self.road_direction_rad)])


def feed_forward(belief: GuidanceBelief) -> FloatArray:
    """(4,) the deck's estimated velocity in the heading frame ``[vx, vy, 0, 0]``, m/s.

    A belief that estimates the deck's turn may offer ``deck_velocity_ff_w_mps`` (the velocity
    the deck will have after the vehicle's response lag, through curves); it is used then.
    """
    v = getattr(belief, "deck_velocity_ff_w_mps", None)
    return feed_forward_heading(belief.deck_velocity_w_mps if v is None else v, belief.yaw_rad)


def blind_feed_forward(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """(4,) the feed-forward of the blind final and touchdown, heading frame, m/s.

    Where the road is straight (:attr:`GuidanceBelief.landing_curvature_per_m` at most
    ``curve_hold_per_m``) and the belief offers ``deck_road_velocity_w_mps``: the deck's speed
    along the road in the road's direction (its velocity across the road, a driver's wander
    or an odometry velocity error, is not carried blind to the contact). In a curve, the
    servo's (:func:`feed_forward`: the deck's filtered velocity carried along the road,
    keeping its angle to it): the deck's position is measured in the odometry frame, off the
    map by the GPS error along the road, and in a curve of radius ``R`` that error ``e``
    turns the road's direction at the predicted place by ``e / R`` (6 deg, 0.7 m/s at
    24 km/h, for 2 m on the figure 8's 18 m curves), while the filter's velocity is measured.
    Without a road velocity, :func:`feed_forward`.
    """
    v = getattr(belief, "deck_road_velocity_w_mps", None)
    curved = float(belief.landing_curvature_per_m) > params.curve_hold_per_m
    if v is None or curved:
        return feed_forward(belief)
    return feed_forward_heading(v, belief.yaw_rad)


def deck_within(rel_w_m: FloatArray | None, height_m: float, slope: float) -> bool:
    """Whether the deck is within ``0.3 m + slope * height`` horizontally.

    Args:
        rel_w_m: (2,) deck minus UAV, ENU metres, or None if unknown.
        height_m: Height above the deck, metres (NaN if unknown).
        slope: Growth of the radius per metre of height.

    Returns:
        True when the distance or the height is unknown (the check only ever delays).
    """
    if rel_w_m is None or not math.isfinite(height_m):
        return True
    return float(np.hypot(*rel_w_m)) <= 0.3 + slope * max(height_m, 0.0)


def goto_hover_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray | None:
    """Fly to the hover point, yaw along the road (None without odometry: the mux hovers)."""
    p = belief.position_w_m
    if p is None:
        return None
    v_w = goto_velocity_w(p, params.hover_w_m, params.gains)
    return track_command(v_w, belief.yaw_rad, params.yaw_rad, params.gains)


def abort_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """Climb at ``abort_climb_mps``, in place once clear of the deck.

    Lower than ``abort_clear_height_m`` above a deck whose position is known, horizontally as
    TOUCHDOWN flies (:func:`touchdown_command`: the deck's velocity and a small correction
    toward its centre): a climb begun low over a moving deck still sinks for a few tenths of a
    second (the vehicle's response and the command latency), and stopped over the ground the
    UAV would slide across the deck's rear edge at the deck's speed before it rises clear; if
    it touches down meanwhile, the nearer the centre the better. Without odometry: in place
    (away from the deck).
    """
    h = belief.height_above_deck_m
    if (belief.position_w_m is not None and belief.deck_relative_w_m is not None
            and math.isfinite(h) and h < params.abort_clear_height_m):
        out = _touchdown_horizontal(belief, params)
        out[2] = params.abort_climb_mps
        return out
    v_w = np.array([0.0, 0.0, params.abort_climb_mps])
    return track_command(v_w, belief.yaw_rad, params.yaw_rad, params.gains)


def abort_follow_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """Climb at ``abort_climb_mps`` to the hover height keeping pace with the deck.

    Horizontally the catch-up's velocity (:func:`catch_up_velocity_w`: the deck's velocity
    plus a correction toward it); vertically ``abort_climb_mps`` up to the hover height, then
    held there; yaw along the deck's course (the road's direction when it is slower than
    1 m/s). Without odometry or a deck position: :func:`abort_command`.
    """
    v_w = catch_up_velocity_w(belief, params)
    p = belief.position_w_m
    if v_w is None or p is None or belief.deck_relative_w_m is None:
        return abort_command(belief, params)
    out = np.array(v_w, dtype=np.float64)
    up = params.gains.vertical_gain_per_s * (params.hover_height_m - float(p[2]))
    out[2] = min(params.abort_climb_mps, max(up, 0.0))
    v_deck = belief.deck_velocity_w_mps
    yaw = (math.atan2(float(v_deck[1]), float(v_deck[0]))
           if float(np.hypot(*v_deck)) >= 1.0 else params.road_direction_rad)
    return track_command(out, belief.yaw_rad, yaw, params.gains)


#: Detections fused before the deck's speed counts as measured: the first only replaces the
#: far track's position (:meth:`deckland.control.estimator.DeckVelocityEstimator.seed_state`),
#: so until the next ones the speed is still the far track's; the catch-up stays under
#: :func:`unseen_speed_cap_mps` till then (a deck detected once at the edge of the view and
#: not again is overdue again, not chased at the far track's speed).
DECK_SPEED_MEASURED_UPDATES = 3

#: Before the deck is first detected (its speed only the far track's, which errs by up to
#: a few m/s), the UAV's speed along the road is at most that speed less this, m/s: a deck
#: estimated too fast would otherwise be outrun and never come into view behind.
UNSEEN_SPEED_MARGIN_MPS = 2.0


#: Before the first detection, the deck is *overdue* once the far track predicts it less than
#: this behind the UAV (or ahead of it): a camera facing back sees a deck 9-10 m behind from
#: the hover height (the far track's deck, if right, is detected before it gets this near),
#: metres.
UNSEEN_VIEW_RANGE_M = 6.0
#: Each metre the unseen deck is overdue takes this off the catch-up's speed cap, (m/s)/m: a
#: deck that should be in view and is not is slower than the far track says (its speed errs by
#: up to +5 m/s), so the UAV slows until it comes into view, 1/s.
UNSEEN_OVERDUE_GAIN_PER_S = 1.0
#: ... but never more than this under the far track's speed: the far track errs by -2.3 to
#: +4.8 m/s, so a deck overdue is still at least 3 m/s faster than the UAV slowed this far
#: and closes in, while one met at a larger speed deficit passes under the UAV before the
#: catch-up has matched it (the velocity loop lags; a deck just ahead is out of the view of a
#: camera facing back), m/s.
UNSEEN_MAX_DEFICIT_MPS = 8.0


def unseen_speed_cap_mps(deck_speed_mps: float, deck_ahead_m: float,
                         margin_mps: float = UNSEEN_SPEED_MARGIN_MPS,
                         view_range_m: float = UNSEEN_VIEW_RANGE_M,
                         overdue_gain_per_s: float = UNSEEN_OVERDUE_GAIN_PER_S,
                         max_deficit_mps: float = UNSEEN_MAX_DEFICIT_MPS) -> float:
    """Largest along-road speed of a catch-up that has not seen the deck yet, m/s (>= 0).

    The far track's speed less ``margin_mps``, less ``overdue_gain_per_s`` times the distance
    by which the deck is overdue: predicted ``deck_ahead_m`` along the road relative to the UAV
    (negative: behind), it is overdue by ``max(deck_ahead_m + view_range_m, 0)`` (predicted
    within the camera's view range behind, or past the UAV, yet not detected). Not seeing a
    deck that should be seen says it is behind where it is predicted, hence slower than its
    estimate: slowing lets it come into view (flying on at the estimate, faster than the deck,
    it never would). The prediction runs on at the estimated speed while the UAV slows, so an
    absent deck keeps lowering the cap, down to ``max_deficit_mps`` under the estimate (and
    never below 0).

    Args:
        deck_speed_mps: The far track's (chased) speed of the deck, m/s.
        deck_ahead_m: Predicted deck minus UAV along the road, metres.
        margin_mps: Margin under the estimate, m/s.
        view_range_m: Distance behind within which an unseen deck is overdue, metres.
        overdue_gain_per_s: Speed taken off per metre overdue, 1/s.
        max_deficit_mps: Largest reduction under ``deck_speed_mps``, m/s (at least
            ``margin_mps`` is taken off).

    Returns:
        The cap; NaN inputs give 0 (no chase on an unknown estimate).
    """
    speed, ahead = float(deck_speed_mps), float(deck_ahead_m)
    if not (math.isfinite(speed) and math.isfinite(ahead)):
        return 0.0
    overdue = max(ahead + view_range_m, 0.0)
    cap = max(speed - margin_mps - overdue_gain_per_s * overdue,
              speed - max(max_deficit_mps, margin_mps))
    return cap if cap > 0.0 else 0.0


def _unseen_approach_cap(v_w: FloatArray, deck_velocity_w_mps: FloatArray,
                         road_w: FloatArray, deck_ahead_m: float) -> FloatArray:
    """``v_w`` with its along-road speed at most :func:`unseen_speed_cap_mps`."""
    cap = unseen_speed_cap_mps(float(np.hypot(*deck_velocity_w_mps)), deck_ahead_m)
    along = float(v_w[:2] @ road_w)
    if along <= cap:
        return v_w
    out = np.array(v_w, dtype=np.float64)
    out[:2] -= (along - cap) * road_w
    return out


#: Fraction of the speed limit a possibly-catchable deck is chased at.
_CHASE_AT_LIMIT = 0.999


def catchable_velocity_w(
    deck_velocity_w_mps: FloatArray, sigma_mps: float, max_speed_mps: float
) -> FloatArray:
    """The deck's velocity to chase: capped at the UAV's limit when it may be within it.

    A deck estimated faster than ``max_speed_mps`` but by less than
    :data:`~deckland.control.intercept.SPEED_SIGMA_MARGIN` times its velocity standard
    deviation (a far track's speed, before detections refine it) may well be catchable: it is
    chased at the limit (just under it) in its direction; a deck faster by more is returned
    unchanged (the intercept does not chase it). ENU m/s.
    """
    v = np.asarray(deck_velocity_w_mps, dtype=np.float64)
    speed = float(np.hypot(*v))
    sigma = float(sigma_mps) if math.isfinite(float(sigma_mps)) else 0.0
    if speed <= max_speed_mps or speed - SPEED_SIGMA_MARGIN * sigma > max_speed_mps:
        return v
    out: FloatArray = v * (_CHASE_AT_LIMIT * max_speed_mps / speed)
    return out


def catch_up_velocity_w(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray | None:
    """(3,) ENU velocity toward a point ``catch_up_standoff_m`` behind the predicted deck.

    The velocity is the deck's plus a proportional correction; the along-road speed is capped
    at the deck's speed + ``catch_up_speed_margin_mps`` (and never backwards), the height held
    at the hover height. Without any deck position: straight along the road at the capped
    speed (Hoffmann line through the hover point). None without odometry.
    """
    p = belief.position_w_m
    if p is None:
        return None
    if params.intercept is not None and belief.deck_relative_w_m is not None:
        rel_aim = belief.deck_relative_w_m + params.rendezvous_ahead_m * params.road_w
        v_uav = getattr(belief, "velocity_w_mps", None)
        seen = getattr(belief, "deck_updates", 0) >= DECK_SPEED_MEASURED_UPDATES
        if params.rendezvous_lead_s > 0.0 and v_uav is not None:
            rel_aim = lead_relative_position_w(rel_aim, belief.deck_velocity_w_mps,
                                               np.asarray(v_uav)[:2], params.rendezvous_lead_s)
        v_chase = catchable_velocity_w(
            belief.deck_velocity_w_mps, getattr(belief, "deck_velocity_sigma_mps", 0.0),
            params.intercept.max_speed_mps,
        )
        out = intercept_catch_up_velocity_w(
            p, rel_aim, v_chase,
            getattr(belief, "deck_yaw_rate_radps", 0.0), params.intercept,
            hold_height_m=params.hover_height_m,
            vertical_gain_per_s=params.gains.vertical_gain_per_s, lead_s=params.lead_s,
            road_w=params.road_w, deck_plane_z_w_m=params.deck_plane_z_w_m,
            uav_velocity_w_mps=v_uav,
            # below the far view only once the deck itself is seen: seen from low ahead, the
            # vehicle's cab hides it, and the far track's position is only as good as its speed
            descend_behind=params.descend_behind and seen,
            lateral_hold_behind_m=params.lateral_hold_behind_m,
        )
        if params.yaw_target_rad is not None and not seen:
            ahead = float(belief.deck_relative_w_m @ params.road_w)
            out = _unseen_approach_cap(out, v_chase, params.road_w, ahead)
        return out
    v_deck = belief.deck_velocity_w_mps
    speed_cap = float(np.hypot(*v_deck)) + params.catch_up_speed_margin_mps
    rel = belief.deck_relative_w_m
    if rel is None:
        return line_velocity_w(
            p, params.hover_w_m, params.road_direction_rad, speed_cap, params.hover_height_m,
            params.gains,
        )
    d = params.road_w
    n = np.array([-d[1], d[0]])
    aim = rel - params.catch_up_standoff_m * d
    v = v_deck + params.catch_up_gain_per_s * aim
    along = min(max(float(v @ d), 0.0), speed_cap)
    across = float(np.clip(v @ n, -speed_cap, speed_cap))
    out = np.zeros(3)
    out[:2] = along * d + across * n
    out[2] = params.gains.vertical_gain_per_s * (params.hover_height_m - float(p[2]))
    return out


def lead_relative_position_w(
    rel_w_m: FloatArray, deck_velocity_w_mps: FloatArray, uav_velocity_w_mps: FloatArray,
    lead_s: float,
) -> FloatArray:
    """(2,) the deck's position relative to the UAV ``lead_s`` ahead, both velocities held, m.

    ``rel + (v_deck - v_uav) * lead_s``: what a law should act on when its vehicle answers
    about ``lead_s`` late (a first-order velocity loop of that time constant).
    """
    out: FloatArray = np.asarray(rel_w_m, dtype=np.float64) + (
        np.asarray(deck_velocity_w_mps, dtype=np.float64)
        - np.asarray(uav_velocity_w_mps, dtype=np.float64)
    ) * float(lead_s)
    return out


#: Facing the traffic, the catch-up turns to the road direction once a detected deck is this
#: far ahead, metres.
TURN_AHEAD_SEEN_M = 1.0


def catch_up_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray | None:
    """(4,) :func:`catch_up_velocity_w` in H, yaw along the road (None without odometry).

    Facing the traffic (``yaw_target_rad`` set), the UAV turns to the road direction once the
    deck has passed it, so that the camera sees the deck ahead during the chase: once a
    detected deck is :data:`TURN_AHEAD_SEEN_M` ahead (a camera facing back, pitched at most
    straight down, cannot see a deck just ahead of the UAV); never before the first detection
    (the deck, only the far track's estimate, comes from behind, where the camera looks; the
    catch-up then flies under its estimated speed, :func:`unseen_speed_cap_mps`, and slower
    still while that deck is overdue, so that it does arrive). Once turned (the UAV's yaw
    nearer the road direction than the traffic's) it stays turned until the deck is more than
    ``turn_ahead_m`` behind: a deck that drifts back toward the UAV does not swing it round.
    """
    v_w = catch_up_velocity_w(belief, params)
    if v_w is None:
        return None
    yaw = params.yaw_rad
    rel = belief.deck_relative_w_m
    if params.yaw_target_rad is not None and rel is not None:
        ahead = float(rel @ params.road_w)
        # before the first detection the deck comes from behind, where the camera looks
        turn_at = (math.inf if getattr(belief, "deck_updates", 0) == 0
                   else min(params.turn_ahead_m, TURN_AHEAD_SEEN_M))
        turned = abs(wrap_angle(belief.yaw_rad - params.road_direction_rad)) < 0.5 * math.pi
        if ahead > turn_at or (turned and ahead > -params.turn_ahead_m):
            yaw = params.road_direction_rad
    return track_command(v_w, belief.yaw_rad, yaw, params.gains)


def curve_hold(belief: GuidanceBelief, params: GuidanceParams) -> bool:
    """Whether the landing waits for the deck to pass a change of the road's curvature.

    True while :attr:`GuidanceBelief.landing_curve_change_per_m` exceeds ``curve_hold_per_m``
    with ``curve_hold_height_m`` set (see :class:`GuidanceParams`).
    """
    change = float(belief.landing_curve_change_per_m)
    return (params.curve_hold_height_m > 0.0 and math.isfinite(change)
            and change > params.curve_hold_per_m)


def descent_guard(
    command_h: FloatArray, belief: GuidanceBelief, params: GuidanceParams
) -> FloatArray:
    """No descent while the deck is estimated outside the descent cone, or a curve comes.

    The cone is judged on the relative position predicted after the vehicle's extra response
    lag (:attr:`GuidanceBelief.deck_relative_lagged_w_m`); below ``low_cone_height_m`` its
    radius is at most ``low_cone_radius_m``, and below ``low_guard_height_m`` the deck centre
    predicted at touchdown must be within ``commit_offset_m``. While the landing would cross
    a change of the road's curvature (:func:`curve_hold`) the descent is limited to
    ``servo_vertical_gain_per_s`` times the height above ``curve_hold_height_m`` (a UAV below
    it climbs back, at most ``_CURVE_HOLD_CLIMB_MPS``). Below ``odometry_height_hold_m`` no
    descent on the odometry's height alone: the deck's offset is
    measured at that height, and a GPS height a third too low made a UAV 0.55 m beside the deck
    in a curve (banked 30 deg: the lidar's spot on the road) see it 0.4 m away and descend onto
    the deck's edge.
    """
    h = belief.height_above_deck_m
    if command_h[2] < 0.0 and math.isfinite(h) and curve_hold(belief, params):
        gain = params.servo_vertical_gain_per_s if params.servo_vertical_gain_per_s > 0.0 \
            else 1.0
        floor_mps = min(gain * (params.curve_hold_height_m - h), _CURVE_HOLD_CLIMB_MPS)
        if floor_mps > command_h[2]:
            command_h = command_h.copy()
            command_h[2] = floor_mps
            if floor_mps >= 0.0:
                return command_h
    rel = belief.deck_relative_lagged_w_m
    low_ok = not (
        params.low_guard_height_m > 0.0 and math.isfinite(h) and h < params.low_guard_height_m
        and predicted_touchdown_offset_m(belief, params.blind_descent_mps)
        > params.commit_offset_m
    ) and not (
        rel is not None and math.isfinite(h) and h < params.low_cone_height_m
        and float(np.hypot(*rel)) > params.low_cone_radius_m
    ) and not (
        belief.height_from_odometry and math.isfinite(h) and h < params.odometry_height_hold_m
    )
    if command_h[2] >= 0.0 or (low_ok and deck_within(rel, h, params.descent_cone_slope)):
        return command_h
    out = command_h.copy()
    out[2] = 0.0
    return out


#: Fastest climb back to ``curve_hold_height_m`` (:func:`descent_guard`), m/s.
_CURVE_HOLD_CLIMB_MPS = 0.5

#: Largest factor a depth schedule multiplies the IBVS correction by.
_MAX_SCHEDULE = 10.0


def depth_scheduled_ibvs(
    command_h: FloatArray,
    ff_h: FloatArray,
    depth_m: float,
    ibvs_gain_per_s: float,
    z_star_m: float,
    params: GuidanceParams,
    fast_descent: bool = True,
) -> FloatArray:
    """The IBVS correction raised, by depth, to the metric gains of ``params``.

    With ``L(s*, Z*)`` constant, a metre of horizontal (or vertical) error at depth ``Z`` gives
    about ``gain * Z*/Z`` m/s: the law is slow high above the deck (its descent tends to
    ``gain * Z*``). Where that falls below ``servo_horizontal_gain_per_s`` (or
    ``servo_vertical_gain_per_s``) the correction ``command - ff`` is multiplied up to it (at
    most ``_MAX_SCHEDULE`` times); near the landing pose the law is unchanged. The descent is
    capped at ``servo_descent_max_mps``.

    Args:
        command_h: (4,) the IBVS command (feed-forward included), heading frame, m/s, rad/s.
        ff_h: (4,) the feed-forward it includes.
        depth_m: Camera depth of the deck (camera height above it), metres (NaN: unscheduled).
        ibvs_gain_per_s: IBVS gain lambda, 1/s.
        z_star_m: Depth of the landing pose, metres.
        params: Guidance parameters.
        fast_descent: Whether the descent may be scheduled up too (the deck well aligned).

    Returns:
        (4,) the scheduled command (the yaw rate unchanged).
    """
    out = np.array(command_h, dtype=np.float64)
    if math.isfinite(depth_m) and depth_m > z_star_m:
        base = ibvs_gain_per_s * z_star_m / depth_m
        k_h = min(max(params.servo_horizontal_gain_per_s / base, 1.0), _MAX_SCHEDULE)
        k_v = min(max(params.servo_vertical_gain_per_s / base, 1.0), _MAX_SCHEDULE)
        if not fast_descent:
            k_v = 1.0
        corr = out - ff_h
        out[:2] = ff_h[:2] + k_h * corr[:2]
        out[2] = ff_h[2] + k_v * corr[2]
    out[2] = max(out[2], -params.servo_descent_max_mps)
    return out


def ibvs_servo_command(
    belief: GuidanceBelief, params: GuidanceParams, ibvs: IbvsController, b_t_c_m: FloatArray
) -> FloatArray:
    """IBVS on fresh features + the deck's velocity fed forward, within the descent cone.

    Without fresh features (or if IBVS rejects them) the UAV keeps the deck's velocity at
    constant height, steering toward the deck's predicted centre (as the blind final does).

    Args:
        belief: The mission's belief.
        params: Guidance parameters.
        ibvs: The IBVS law (constant ``L(s*, Z*)``).
        b_t_c_m: (3,) camera optical centre in the body frame FLU, metres.
    """
    ff = feed_forward(belief)
    servo = belief.servo_features
    if servo is None:
        v = ff + blind_correction_h(belief, params.blind_position_gain_per_s)
    else:
        c_R_b, c_t_b_m = camera_from_body(servo.h_R_c, b_t_c_m)
        s_use = servo.s_now
        if params.depth_aware_target:
            s_use = depth_aware_features(s_use, ibvs.s_star, ibvs.z_star_m,
                                         belief.height_above_deck_m + float(b_t_c_m[2]))
        try:
            v = ibvs.command(s_use, c_R_b, c_t_b_m, ff)
        except ValueError:
            v = ff
        else:
            depth = belief.height_above_deck_m + float(b_t_c_m[2])
            aligned = deck_within(
                belief.deck_relative_lagged_w_m, belief.height_above_deck_m,
                params.fast_descent_cone_slope,
            )
            v = depth_scheduled_ibvs(v, ff, depth, ibvs.gain, ibvs.z_star_m, params, aligned)
            v = final_descent(v, belief, params)
    return descent_guard(v, belief, params)


def final_descent(command_h: FloatArray, belief: GuidanceBelief,
                  params: GuidanceParams) -> FloatArray:
    """At least ``final_descent_mps`` down while low and committed (see :class:`GuidanceParams`).

    Low: below ``low_guard_height_m`` above the deck (and above the lidar's landing height);
    committed: a blind descent from here is expected to end on the deck
    (:func:`blind_committed`: the deck centre predicted at touchdown within
    ``commit_offset_m``, with the prediction's drift and the relative speed within their
    bounds): the forced descent is the blind final's, begun while the deck is still seen.
    Otherwise ``command_h`` unchanged.
    """
    h = belief.height_above_deck_m
    if not (params.final_descent_mps > 0.0 and math.isfinite(h)
            and params.lidar_landing_height_m < h < params.low_guard_height_m):
        return command_h
    if not blind_committed(belief, params):
        return command_h
    out = np.array(command_h, dtype=np.float64)
    out[2] = min(out[2], -params.final_descent_mps)
    return out


def depth_aware_features(
    s: FloatArray, s_star: FloatArray, z_star_m: float, depth_m: float
) -> FloatArray:
    """(5, 2) features shifted so that IBVS centres the deck under the landing pose's offset.

    At the landing pose the deck centre is seen at ``c* = s*[0]`` (the camera is not above
    the body origin: ``c*`` is the camera's offset over ``Z*``); at depth ``Z`` the same metric
    offset is seen at ``c* Z*/Z``. Shifting every feature by ``c* (1 - Z*/Z)`` makes the law's
    equilibrium that point (the deck under the body at any height) instead of the normalized
    ``c*`` (a metric offset of ``c* Z`` high up). The corners' spread (the depth error) is
    unchanged. Unknown or smaller depths return ``s`` unchanged.

    Args:
        s: (5, 2) normalized features (centre first).
        s_star: (5, 2) desired features.
        z_star_m: Depth of the landing pose, metres.
        depth_m: Current depth of the deck (camera height above it), metres.
    """
    if not (math.isfinite(depth_m) and depth_m > z_star_m > 0.0):
        return s
    shift = np.asarray(s_star, dtype=np.float64)[0] * (1.0 - z_star_m / depth_m)
    out: FloatArray = np.asarray(s, dtype=np.float64) + shift
    return out


def blind_correction_h(
    belief: GuidanceBelief, gain_per_s: float, max_mps: float = math.inf
) -> FloatArray:
    """(4,) horizontal correction toward the predicted deck centre, heading frame, m/s.

    ``gain_per_s`` times the predicted offset, its magnitude at most ``max_mps``.
    """
    out = np.zeros(4)
    rel = belief.deck_relative_w_m
    if belief.position_w_m is None or rel is None:
        return out
    c = gain_per_s * np.asarray(rel, dtype=np.float64)
    norm = float(np.hypot(*c))
    if norm > max_mps:
        c = c * (max_mps / norm)
    corr_w = np.array([c[0], c[1], 0.0])
    out[:3] = heading_from_world(corr_w, belief.yaw_rad)
    return out


def predicted_touchdown_offset_m(belief: GuidanceBelief, descent_mps: float,
                                 response_s: float = 0.0) -> float:
    """Horizontal distance to the deck centre predicted at touchdown, metres (0 if unknown).

    The relative position carried on by the relative velocity over the time to go: the height
    above the deck at ``descent_mps`` (at most 1 s), plus ``response_s``, the time the
    vehicle's vertical response adds to that (latency, the sink's build-up). Unknown counts as
    0 so that missing estimates never block a descent by themselves (the states' timeouts
    still bound it).
    """
    rel = belief.deck_relative_w_m
    if rel is None:
        return 0.0
    rv = belief.deck_relative_velocity_w_mps
    h = belief.height_above_deck_m
    if rv is not None and math.isfinite(h) and descent_mps > 0.0:
        rel = rel + rv * (min(max(h, 0.0) / descent_mps, 1.0) + response_s)
    return float(np.hypot(*rel))


def blind_contact_time_s(
    height_m: float, landing_height_m: float, blind_descent_mps: float,
    touchdown_descent_mps: float,
) -> float:
    """Time from ``height_m`` above the deck to contact, s: blind descent, then touchdown's.

    Down to ``landing_height_m`` at ``blind_descent_mps``, the rest at
    ``touchdown_descent_mps``. NaN for an unknown height or a non-positive speed.
    """
    if not (math.isfinite(height_m) and blind_descent_mps > 0.0 and touchdown_descent_mps > 0.0):
        return math.nan
    h = max(height_m, 0.0)
    low = min(h, max(landing_height_m, 0.0))
    return (h - low) / blind_descent_mps + low / touchdown_descent_mps


def blind_committed(belief: GuidanceBelief, params: GuidanceParams) -> bool:
    """Whether a blind descent from here is expected to end on the deck.

    The deck centre predicted at touchdown (:func:`predicted_touchdown_offset_m`) must be
    within ``commit_offset_m``, and, with ``blind_drift_mps > 0``, that offset plus the
    prediction's drift over the time the deck will have been unseen at contact
    (``lost_s`` + :func:`blind_contact_time_s`, times ``blind_drift_mps``, or
    ``blind_drift_sigma_factor`` times the deck filter's velocity standard deviation if that
    is larger) within ``contact_max_offset_m``; with ``blind_max_relative_speed_mps`` > 0 the
    UAV must also move with the deck within that speed (one still swinging across the deck
    lands wherever the swing ends, at that slip): a long blind phase (a frozen or dark camera, a
    dropout) lands wherever the deck's estimated velocity was wrong. Without odometry: False
    (no dead reckoning). An unknown height or loss time adds no drift.
    """
    if belief.position_w_m is None or curve_hold(belief, params):
        return False
    pred = predicted_touchdown_offset_m(belief, params.blind_descent_mps)
    if pred > params.commit_offset_m:
        return False
    rv = belief.deck_relative_velocity_w_mps
    if params.blind_max_relative_speed_mps > 0.0 and rv is not None and (
        float(np.hypot(*rv)) > params.blind_max_relative_speed_mps
    ):
        return False
    if params.blind_drift_mps <= 0.0:
        return True
    lost = float(belief.lost_s)
    t_go = blind_contact_time_s(belief.height_above_deck_m, params.lidar_landing_height_m,
                                params.blind_descent_mps, params.touchdown_descent_mps)
    unseen = (lost if math.isfinite(lost) else 0.0) + (t_go if math.isfinite(t_go) else 0.0)
    drift = params.blind_drift_mps
    if params.blind_drift_sigma_factor > 0.0:
        sigma = float(getattr(belief, "deck_velocity_sigma_mps", 0.0))
        if math.isfinite(sigma):
            drift = max(drift, params.blind_drift_sigma_factor * sigma)
    return pred + drift * unseen <= params.contact_max_offset_m


def blind_final_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """The deck's velocity + a correction toward its predicted centre, descending if committed.

    The deck-velocity estimator keeps predicting the deck's position from its last detections
    (constant velocity); steering toward that prediction keeps the blind final over the deck
    instead of only matching the vehicle's velocity. It descends only while the predicted
    touchdown offset, with the prediction's drift, lands on the deck (:func:`blind_committed`);
    otherwise it holds its height while it corrects (the mode logic aborts if that does not
    come right).
    """
    out = blind_feed_forward(belief, params) + blind_correction_h(
        belief, params.blind_position_gain_per_s, params.touchdown_max_correction_mps
    )
    if blind_committed(belief, params):
        out[2] -= params.blind_descent_mps
    return out


def _touchdown_horizontal(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """(4,) TOUCHDOWN's command before its descent (heading frame).

    The deck's velocity plus a correction toward its centre.
    """
    out: FloatArray = blind_feed_forward(belief, params) + blind_correction_h(
        belief, params.touchdown_position_gain_per_s, params.touchdown_max_correction_mps
    )
    return out


def touchdown_command(belief: GuidanceBelief, params: GuidanceParams) -> FloatArray:
    """The deck's velocity + a correction toward its centre, descending fast."""
    out = _touchdown_horizontal(belief, params)
    out[2] -= params.touchdown_descent_mps
    return out


def gimbal_pitch_at_deck_rad(
    belief: GuidanceBelief, b_t_c_m: FloatArray, deck_plane_z_w_m: float
) -> float | None:
    """Gimbal pitch (optical axis below the horizon) that looks at the predicted deck, radians.

    In the heading frame's x-z plane; None when the deck or the UAV's position is unknown.
    """
    rel = belief.deck_relative_w_m
    p = belief.position_w_m
    if rel is None or p is None:
        return None
    yaw = belief.yaw_rad
    ahead = math.cos(yaw) * rel[0] + math.sin(yaw) * rel[1]
    cam_z = float(p[2]) + float(b_t_c_m[2]) - deck_plane_z_w_m
    return math.atan2(max(cam_z, 0.1), ahead - float(b_t_c_m[0]))
