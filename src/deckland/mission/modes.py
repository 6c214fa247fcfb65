"""The mission's mode logic: transitions on the belief (Keipour et al., Sensors 2022, Fig. 6).

States (:class:`MissionState`) and transitions:

* ``GOTO_HOVER`` -> ``WAIT_FOR_VEHICLE``: the hover point (``hover_point_w_m`` at
  ``hover_height_m``, yaw along ``road_direction_rad``) is reached and the speed has settled.
* ``WAIT_FOR_VEHICLE`` -> ``CATCH_UP``: the hardened Algorithm 1 fires on any laser, or (if
  ``camera_trigger``) the deck is detected in ``camera_trigger_detections`` consecutive frames.
  This instant is :attr:`ModeLogic.first_detection_t_s` (of the first attempt).
* ``CATCH_UP`` (fly along the road at the vehicle's speed + margin, at hover height) -> ``SERVO``
  after ``catch_up_time_s`` (``switch_mode = time``) or when the deck is detected in
  ``vision_switch_detections`` consecutive frames and estimated within
  ``0.3 m + vision_switch_slope * height above the deck`` horizontally (``vision``);
  ``vision`` aborts after ``catch_up_timeout_s`` without the switch.
* ``SERVO`` (IBVS with constant ``L(s*, Z*)`` + the estimated vehicle velocity as feed-forward;
  the gimbal keeps the deck centre at ``s*``'s row): -> ``TOUCHDOWN`` when the down lidar reads
  at most ``lidar_landing_height_m`` over the deck in ``lidar_confirm_readings`` consecutive
  readings and the deck centre is predicted at contact within ``commit_offset_m`` and is within
  ``touchdown_max_offset_m`` now (not on a closing speed alone) (-> ``ABORT``
  instead if it is predicted beyond ``touchdown_max_offset_m``, or if the deck is lost then
  and a blind descent is not committed; in between SERVO holds); not while the road's
  curvature changes where the deck drives during the landing (``curve_hold_per_m``: SERVO
  holds at ``safe_height_m``, and no blind final starts either); deck lost below
  ``safe_height_m`` (height above the deck) for ``low_loss_timeout_s`` -> ``BLIND_FINAL`` if
  committed (the deck centre predicted at touchdown within ``commit_offset_m``; else it holds
  height, steering toward the predicted deck); lost for ``loss_timeout_s``, longer than
  ``servo_timeout_s`` in SERVO, the vehicle turning by more than ``turn_abort_rad`` while
  high, or the deck's track diverging while high (also in CATCH_UP) -> ``ABORT``. While the
  deck is briefly lost the UAV keeps the vehicle's velocity at constant height.
* ``BLIND_FINAL`` (keep the vehicle's velocity, descend at ``blind_descent_mps``) -> ``TOUCHDOWN``
  at the lidar's landing height with the deck centre within ``touchdown_max_offset_m`` (as from
  ``SERVO``, not on a closing speed alone; farther, -> ``ABORT``); -> ``SERVO`` if the deck is
  detected again; -> ``ABORT`` after
  ``blind_final_duration_s``, or when the predicted deck centre is still more than
  ``blind_final_max_offset_m`` away after a short grace. It descends only while the deck centre
  predicted at touchdown is within ``commit_offset_m``, and within ``touchdown_max_offset_m``
  with the prediction's drift over the time without a detection at contact
  (``blind_drift_mps``; :func:`deckland.control.guidance.blind_committed`) (else it holds
  height and corrects, and
  aborts when that lasts ``commit_grace_s``).
* ``TOUCHDOWN`` (keep the vehicle's velocity, descend at ``touchdown_descent_mps``) -> ``LANDED``
  on contact: the down range at most ``contact_range_m``, or the descent stalled (odometry
  ``|vz| < contact_vz_mps`` after ``contact_min_s``); -> ``ABORT`` after ``touchdown_timeout_s`` or
  when the range exceeds ``touchdown_abort_range_m`` (the deck went away), or when the deck
  centre predicted at touchdown is more than ``touchdown_max_offset_m`` away while a climb can
  still clear the deck (the down range above ``contact_range_m + touchdown_abort_loss_m``; lower,
  the climb would touch down anyway, later and further out, so TOUCHDOWN goes on).
* ``LANDED``: terminal, ``motors_off = True`` on every later command.
* ``ABORT``: climb at ``abort_climb_mps`` to the hover height (without odometry: for the time
  that climb takes from the deck), then ``GOTO_HOVER`` for a retry;
  after ``max_retries`` aborts it goes to ``FAILED`` instead. With ``abort_follow_deck`` (the
  default: on the endless road the vehicle never comes back, and on the figure 8 the next pass
  is a lap away) and a deck track that is still good (the
  abort was not for a diverged track, a deck too fast or a turn), the climb keeps pace with
  the deck and the gimbal on it; at the hover height, the deck detected again in
  ``vision_switch_detections`` consecutive frames and the handover conditions of the catch-up
  met, -> ``SERVO`` directly (a new attempt). The follow ends (the plain abort above) when the
  deck's track diverges, it is unseen for ``loss_timeout_s``, or the re-acquisition takes
  longer than ``catch_up_timeout_s``.
* ``FAILED``: terminal; the UAV returns to the hover point and holds there (never retries).

The mode logic reads only the :class:`deckland.mission.belief.Belief` (and the laser trigger's
and camera trigger's own streaks); what it asks of the belief on entering a state is returned in
:class:`ModeStep` and applied by the mission.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from deckland.control.guidance import (
    blind_committed,
    curve_hold,
    deck_within,
    predicted_touchdown_offset_m,
)
from deckland.control.intercept import moving_start_gap_m
from deckland.control.mux import CommandSource
from deckland.frames import wrap_angle
from deckland.mission.approach import road_coordinates
from deckland.mission.belief import Belief
from deckland.mission.config import MissionConfig, SwitchMode
from deckland.mission.path import intercept_attempt_ok, intercept_handover_ok
from deckland.mission.trigger import CameraTrigger, LaserDropTrigger, LaserTriggerEvent

__all__ = [
    "ESTIMATING_STATES",
    "GIMBAL_TRACKING_STATES",
    "IDLE_STATES",
    "OVER_ROAD_STATES",
    "STATE_SOURCES",
    "AbortReason",
    "MissionState",
    "ModeLogic",
    "ModeStep",
]

_LOG = logging.getLogger(__name__)

#: Time the blind final's correction gets before a predicted off-deck offset aborts it, s.
_BLIND_OFFSET_GRACE_S = 0.4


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


class AbortReason(Enum):
    """Why an attempt was aborted (one per entry into ``ABORT``)."""

    TOO_FAST = "too_fast"  # CATCH_UP: the deck cannot be intercepted within the limits
    TRACK_DIVERGED = "track_diverged"  # CATCH_UP or SERVO (high): the deck's track diverged
    CATCH_UP_TIMEOUT = "catch_up_timeout"  # CATCH_UP: no vision switch in time
    LOST_LOW = "lost_low"  # SERVO at the landing height, deck lost and not committed
    DECK_LOST = "deck_lost"  # SERVO: lost for ``loss_timeout_s``
    SERVO_TIMEOUT = "servo_timeout"  # SERVO: longer than ``servo_timeout_s``
    VEHICLE_TURNING = "vehicle_turning"  # SERVO (high): the deck's course left the road
    BLIND_TIMEOUT = "blind_timeout"  # BLIND_FINAL: longer than ``blind_final_duration_s``
    BLIND_OFF_DECK = "blind_off_deck"  # BLIND_FINAL: predicted deck still too far
    BLIND_UNCOMMITTED = "blind_uncommitted"  # BLIND_FINAL: not committed for the grace
    TOUCHDOWN_MISS = "touchdown_miss"  # TOUCHDOWN: the feet predicted off the deck
    TOUCHDOWN_TIMEOUT = "touchdown_timeout"  # TOUCHDOWN: no contact in time
    DECK_GONE = "deck_gone"  # TOUCHDOWN: the down range went far (the deck went away)


#: Aborts after which the deck's track is still good enough to follow (``abort_follow_deck``).
FOLLOWABLE_ABORTS = frozenset({
    AbortReason.CATCH_UP_TIMEOUT,
    AbortReason.LOST_LOW,
    AbortReason.DECK_LOST,
    AbortReason.SERVO_TIMEOUT,
    AbortReason.BLIND_TIMEOUT,
    AbortReason.BLIND_OFF_DECK,
    AbortReason.BLIND_UNCOMMITTED,
    AbortReason.TOUCHDOWN_MISS,
    AbortReason.TOUCHDOWN_TIMEOUT,
    AbortReason.DECK_GONE,
})

#: States in which the camera is only watched for the vehicle (reduced detection rate).
IDLE_STATES = frozenset({MissionState.GOTO_HOVER, MissionState.WAIT_FOR_VEHICLE})

#: States in which the UAV is over the road (the down lidar learns the height bias).
OVER_ROAD_STATES = IDLE_STATES

#: States in which detections feed the deck-velocity estimator.
ESTIMATING_STATES = frozenset(
    {
        MissionState.WAIT_FOR_VEHICLE,
        MissionState.CATCH_UP,
        MissionState.SERVO,
        MissionState.BLIND_FINAL,
        MissionState.TOUCHDOWN,
    }
)

#: States in which the gimbal tracks the deck.
GIMBAL_TRACKING_STATES = frozenset(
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


@dataclass(frozen=True)
class ModeStep:
    """The outcome of one tick of the mode logic.

    Attributes:
        state: The state after the tick.
        entered: The state entered this tick (None if no transition).
        laser_event: The laser trigger that started this attempt (seed the deck from it), or
            None.
    """

    state: MissionState
    entered: MissionState | None = None
    laser_event: LaserTriggerEvent | None = None


class ModeLogic:
    """The mission's state machine (see the module docstring).

    Args:
        config: Mission parameters.
    """

    def __init__(self, config: MissionConfig) -> None:
        self.config = config
        self._guidance = config.guidance_params()
        self.laser_trigger = LaserDropTrigger(config.laser_trigger_config())
        self.camera_trigger = CameraTrigger(
            config.camera_trigger_detections, config.min_detection_confidence
        )
        self.reset()

    def reset(self) -> None:
        """Back to GOTO_HOVER, no attempts, triggers reset."""
        self.state = MissionState.GOTO_HOVER
        self.tries = 0
        self.aborts = 0
        self.abort_reasons: list[AbortReason] = []
        self.following = False
        self.first_detection_t_s: float | None = None
        self.last_trigger: LaserTriggerEvent | None = None
        self.entry_clock_s = 0.0
        self._uncommitted_since_s = math.inf
        self.laser_trigger.reset()
        self.camera_trigger.reset()

    def enter(
        self, state: MissionState, clock_s: float, reason: AbortReason | None = None
    ) -> None:
        """Enter ``state`` at mission time ``clock_s`` (counts tries and aborts).

        Args:
            state: The state entered.
            clock_s: Mission time, seconds.
            reason: Why, when ``state`` is ``ABORT`` (kept in :attr:`abort_reasons`).
        """
        if state is not self.state:
            _LOG.info("mission: %s -> %s at clock %.3f s%s", self.state.name, state.name,
                      clock_s, f" ({reason.value})" if reason is not None else "")
        if state is MissionState.SERVO and self.state is MissionState.ABORT:
            self.tries += 1  # re-acquired while following the deck: a new attempt
        self.state = state
        self.following = False
        self.entry_clock_s = clock_s
        self._uncommitted_since_s = math.inf
        if state is MissionState.WAIT_FOR_VEHICLE:
            self.laser_trigger.reset()
            self.camera_trigger.reset()
        elif state is MissionState.CATCH_UP:
            self.tries += 1
        elif state is MissionState.ABORT:
            self.aborts += 1
            if reason is not None:
                self.abort_reasons.append(reason)

    def step(self, b: Belief) -> ModeStep:
        """One tick: the transition (at most one) that the belief calls for."""
        before = self.state
        event = self._transition(b)
        entered = self.state if self.state is not before else None
        return ModeStep(self.state, entered, event)

    # --- predicates on the belief -----------------------------------------------------------

    def at_hover(self, b: Belief) -> bool:
        """At the hover point, settled and yawed along the road."""
        cfg = self.config
        odom = b.odometry
        if odom is None:
            return False
        p = np.asarray(odom.position_w_m, dtype=np.float64)
        v = np.asarray(odom.velocity_w_mps, dtype=np.float64)
        dxy = math.hypot(p[0] - cfg.hover_point_w_m[0], p[1] - cfg.hover_point_w_m[1])
        return (
            dxy <= cfg.hover_tolerance_m
            and abs(p[2] - cfg.hover_height_m) <= cfg.hover_tolerance_m
            and float(np.linalg.norm(v)) <= cfg.hover_speed_tolerance_mps
            and abs(wrap_angle(b.yaw_rad - cfg.yaw_target_rad)) < math.radians(10)
        )

    def approach_due(self, b: Belief) -> bool:
        """Whether the moving start must begin now to meet the deck at its speed.

        From rest at the planned acceleration ``a`` the UAV matches the deck's speed ``V``
        after ``V^2 / (2a)`` of the deck's gap behind it
        (:func:`deckland.control.intercept.moving_start_gap_m`); the start fires when the
        deck's predicted gap (the tracked front, ``front_to_deck_m`` behind it) is within that
        plus ``V`` times the velocity loop's lag and ``approach_lead_s``.
        """
        est = b.approach
        p = b.position_w_m
        if est is None or p is None or not math.isfinite(b.t_s):
            return False
        cfg = self.config
        v = est.speed_mps
        uav_along, _ = road_coordinates(p[:2], np.asarray(cfg.hover_point_w_m),
                                        cfg.road_direction_rad)
        front_along = est.along_m + v * max(b.t_s - est.t_s, 0.0)
        gap = uav_along - (front_along - cfg.front_to_deck_m)
        need = moving_start_gap_m(v, cfg.intercept_limits().max_accel_mps2) + v * (
            cfg.velocity_response_tau_s + cfg.approach_lead_s
        )
        return gap <= need

    def deck_acquired(self, b: Belief) -> bool:
        """The vision switch to SERVO (from the catch-up, or an abort following the deck).

        Detected in ``vision_switch_detections`` consecutive frames, estimated within
        ``0.3 m + vision_switch_slope * height above the deck``, and with intercept guidance
        speed-matched over it (:func:`deckland.mission.path.intercept_handover_ok`).
        """
        cfg = self.config
        return (
            b.detection_streak >= cfg.vision_switch_detections
            and b.detection is not None
            and deck_within(b.deck_relative_w_m, b.height_above_deck_m, cfg.vision_switch_slope)
            and (not cfg.intercept_guidance or intercept_handover_ok(b, cfg))
        )

    def vehicle_turning(self, b: Belief) -> bool:
        """The deck's estimated course is more than ``turn_abort_rad`` off the road.

        The road's direction at the deck with a road map (a curve of the map is followed, not
        a turn off the road), else the direction at the hover point.
        """
        v = b.deck_velocity_w_mps
        if b.deck_updates < 5 or math.hypot(v[0], v[1]) < 1.0:
            return False
        course = math.atan2(v[1], v[0])
        road = b.deck_road_heading_rad
        ref = self.config.road_direction_rad if road is None else road
        return abs(wrap_angle(course - ref)) > self.config.turn_abort_rad

    def committed(self, b: Belief) -> bool:
        """Fit for a blind descent (:func:`deckland.control.guidance.blind_committed`).

        Odometry valid, the deck centre predicted at touchdown within ``commit_offset_m``, and
        with the blind prediction's drift (``blind_drift_mps`` over the time the deck will have
        been unseen at contact) within ``touchdown_max_offset_m``.
        """
        return blind_committed(b, self._guidance)

    def contact(self, b: Belief, in_state_s: float) -> bool:
        """Touching, or the descent has stalled.

        Touching: the down range at most ``contact_range_m`` while not still descending fast (a
        stuck laser is no contact).
        """
        cfg = self.config
        r = float(b.ranges_m[0])
        odom = b.odometry
        touching = math.isfinite(r) and r <= cfg.contact_range_m and (
            odom is None
            or abs(float(odom.velocity_w_mps[2])) < 0.5 * cfg.touchdown_descent_mps
        )
        stalled = (
            odom is not None
            and in_state_s >= cfg.contact_min_s
            and abs(float(odom.velocity_w_mps[2])) < cfg.contact_vz_mps
        )
        return touching or stalled

    def touchdown_offset_m(self, b: Belief) -> float:
        """The deck centre's distance predicted at TOUCHDOWN's contact, metres.

        Over TOUCHDOWN's descent plus the vehicle's vertical response (``touchdown_response_s``).
        """
        cfg = self.config
        return predicted_touchdown_offset_m(b, cfg.touchdown_descent_mps, cfg.touchdown_response_s)

    def climb_clears(self, b: Belief) -> bool:
        """A climb commanded now rises before the feet reach the deck.

        The height above the deck (the down lidar's range) above ``contact_range_m`` plus
        ``touchdown_abort_loss_m``, what a climb begun in TOUCHDOWN still sinks; unknown: True.
        """
        h = b.height_above_deck_m
        cfg = self.config
        return not math.isfinite(h) or h > cfg.contact_range_m + cfg.touchdown_abort_loss_m

    def _abort(self, b: Belief, clock_s: float, reason: AbortReason) -> None:
        """Enter ``ABORT`` for ``reason``; follow the deck if allowed (``abort_follow_deck``)."""
        self.enter(MissionState.ABORT, clock_s, reason)
        self.following = (
            self.config.abort_follow_deck
            and reason in FOLLOWABLE_ABORTS
            and self.aborts <= self.config.max_retries
            and b.deck_updates > 0
            and not b.deck_track_diverged
            and b.odometry is not None
        )
        if self.following:
            _LOG.info("abort: climbing with the deck to re-acquire it")

    def _follow_abort(self, b: Belief, clock_s: float, in_state_s: float) -> None:
        """ABORT while following the deck: back to SERVO on it, or end the follow."""
        cfg = self.config
        odom = b.odometry
        if odom is None or b.deck_track_diverged or in_state_s > cfg.catch_up_timeout_s:
            _LOG.info("abort: the deck is no longer followed")
            self.following = False
            return
        high = float(odom.position_w_m[2]) >= cfg.hover_height_m - cfg.hover_tolerance_m
        if high and self.deck_acquired(b):
            self.enter(MissionState.SERVO, clock_s)

    # --- the transitions --------------------------------------------------------------------

    def _transition(self, b: Belief) -> LaserTriggerEvent | None:
        cfg = self.config
        st = self.state
        clock = b.clock_s
        in_state_s = clock - self.entry_clock_s
        landing_height = b.landing_streak >= cfg.lidar_confirm_readings
        h_deck = b.height_above_deck_m
        if st is MissionState.GOTO_HOVER:
            if self.at_hover(b):
                self.enter(MissionState.WAIT_FOR_VEHICLE, clock)
        elif st is MissionState.WAIT_FOR_VEHICLE:
            fired = False
            event = self.laser_trigger.update(b.ranges_m, b.laser_t_s)
            if event is not None:
                self.last_trigger = event
                fired = True
                _LOG.info("laser trigger: %s dropped %.2f -> %.2f m",
                          event.laser_name, event.baseline_m, event.range_m)
            if b.frame_arrived and cfg.camera_trigger and self.camera_trigger.update(b.detection):
                fired = True
            if cfg.approach_detection and b.approach is not None:
                if self.first_detection_t_s is None and math.isfinite(b.t_s):
                    self.first_detection_t_s = b.t_s  # the vehicle seen far up the road
                if self.approach_due(b):
                    _LOG.info("moving start: vehicle at %.1f m/s, front %.1f m up the road",
                              b.approach.speed_mps, -b.approach.along_m)
                    fired = True
            if fired:
                if self.first_detection_t_s is None and math.isfinite(b.t_s):
                    self.first_detection_t_s = b.t_s
                self.enter(MissionState.CATCH_UP, clock)
                return event
        elif st is MissionState.CATCH_UP:
            if cfg.switch_mode is SwitchMode.TIME:
                if in_state_s >= cfg.catch_up_time_s:
                    self.enter(MissionState.SERVO, clock)
            elif cfg.intercept_guidance and not intercept_attempt_ok(b, cfg):
                # logged: the deck is too fast to land on
                self._abort(b, clock, AbortReason.TOO_FAST)
            elif b.deck_track_diverged:
                _LOG.warning("deck track diverged in catch-up: abort and retry")
                self._abort(b, clock, AbortReason.TRACK_DIVERGED)
            elif self.deck_acquired(b):
                self.enter(MissionState.SERVO, clock)
            elif in_state_s >= cfg.catch_up_timeout_s:
                self._abort(b, clock, AbortReason.CATCH_UP_TIMEOUT)
        elif st is MissionState.SERVO:
            low = math.isfinite(h_deck) and h_deck < cfg.safe_height_m
            if landing_height and b.lost_s > cfg.low_loss_timeout_s and not self.committed(b):
                # down at the landing height on a stale picture, the deck predicted off: the
                # fast descent would land on its edge (a gust, a frozen camera): climb now
                self._abort(b, clock, AbortReason.LOST_LOW)
            elif landing_height and not curve_hold(b, self._guidance) and (
                ((pto := self.touchdown_offset_m(b)) <= cfg.commit_offset_m
                 and b.deck_offset_m <= cfg.touchdown_max_offset_m)
                or pto > cfg.touchdown_max_offset_m
            ):
                # the fast descent starts only over the deck (the centre predicted within
                # commit_offset_m at contact, and within touchdown_max_offset_m now: not on a
                # closing speed that a gust or a curve may take away); with the feet predicted
                # off it, climb as TOUCHDOWN would; in between SERVO holds correcting here
                if pto <= cfg.commit_offset_m:
                    self.enter(MissionState.TOUCHDOWN, clock)
                else:
                    self._abort(b, clock, AbortReason.TOUCHDOWN_MISS)
            elif low and b.lost_s > cfg.low_loss_timeout_s and self.committed(b):
                self.enter(MissionState.BLIND_FINAL, clock)
            elif b.lost_s > cfg.loss_timeout_s:
                self._abort(b, clock, AbortReason.DECK_LOST)
            elif in_state_s > cfg.servo_timeout_s:
                self._abort(b, clock, AbortReason.SERVO_TIMEOUT)
            elif not low and self.vehicle_turning(b):
                self._abort(b, clock, AbortReason.VEHICLE_TURNING)
            elif not low and b.deck_track_diverged:
                _LOG.warning("deck track diverged in servo: abort and retry")
                self._abort(b, clock, AbortReason.TRACK_DIVERGED)
        elif st is MissionState.BLIND_FINAL:
            if landing_height:
                if b.deck_offset_m <= cfg.touchdown_max_offset_m:
                    self.enter(MissionState.TOUCHDOWN, clock)
                else:
                    # as from SERVO, the fast descent starts only over the deck, not on a
                    # closing speed that the dead reckoning may have wrong: climb while it can
                    self._abort(b, clock, AbortReason.BLIND_OFF_DECK)
            elif b.detection is not None:
                self.enter(MissionState.SERVO, clock)
            elif in_state_s > cfg.blind_final_duration_s:
                self._abort(b, clock, AbortReason.BLIND_TIMEOUT)
            elif (
                in_state_s > _BLIND_OFFSET_GRACE_S
                and b.deck_offset_m > cfg.blind_final_max_offset_m
            ):
                # still off the deck: do not land blind
                self._abort(b, clock, AbortReason.BLIND_OFF_DECK)
            elif self.committed(b):
                self._uncommitted_since_s = math.inf
            elif clock - min(self._uncommitted_since_s, clock) > cfg.commit_grace_s:
                # not coming right: climb while high
                self._abort(b, clock, AbortReason.BLIND_UNCOMMITTED)
            else:
                self._uncommitted_since_s = min(self._uncommitted_since_s, clock)
        elif st is MissionState.TOUCHDOWN:
            if self.contact(b, in_state_s):
                self.enter(MissionState.LANDED, clock)
            elif self.climb_clears(b) and (
                self.touchdown_offset_m(b) > cfg.touchdown_max_offset_m
            ):
                # the feet would miss the deck: climb (lower down the climb would touch down
                # anyway: TOUCHDOWN keeps steering toward the centre)
                self._abort(b, clock, AbortReason.TOUCHDOWN_MISS)
            elif in_state_s > cfg.touchdown_timeout_s:
                self._abort(b, clock, AbortReason.TOUCHDOWN_TIMEOUT)
            elif b.far_streak >= cfg.lidar_confirm_readings:
                self._abort(b, clock, AbortReason.DECK_GONE)
        elif st is MissionState.ABORT:
            if self.following:
                self._follow_abort(b, clock, in_state_s)
                return None
            odom = b.odometry
            # without odometry the climb is timed: from the deck to the hover height
            blind_climb_s = (cfg.hover_height_m - cfg.deck_plane_z_w_m) / cfg.abort_climb_mps
            if (odom is not None and float(odom.position_w_m[2]) >= (
                cfg.hover_height_m - cfg.hover_tolerance_m
            )) or (odom is None and in_state_s > blind_climb_s):
                if self.aborts > cfg.max_retries:
                    self.enter(MissionState.FAILED, clock)
                else:
                    self.enter(MissionState.GOTO_HOVER, clock)
        return None
