"""Mission parameters: one frozen dataclass, loadable from TOML (``configs/mission.toml``).

The dataclass is flat (``dataclasses.replace`` and keyword construction stay simple); the TOML
file groups the same keys in tables (``[map]``, ``[trigger]``, ...) for reading only: the loader
merges every table and rejects unknown or repeated keys, naming them. Degrees and km/h appear
only in the file: a key ``foo_deg`` sets the field ``foo_rad``, ``foo_degps`` sets ``foo_radps``
and ``foo_kmh`` sets ``foo_mps``, converted once here (DESIGN.md, "Degrees only at the edges").
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from deckland._validate import (
    finite_float,
    float_in_range,
    non_negative_float,
    positive_float,
    positive_int,
)
from deckland.control.estimator import EstimatorConfig
from deckland.control.gimbal import GimbalPitchController
from deckland.control.guidance import GuidanceParams
from deckland.control.intercept import InterceptLimits
from deckland.control.limits import VehicleLimits
from deckland.control.response import VelocityResponseModel
from deckland.control.road_map import RoadMap
from deckland.control.tracker import TrackerGains
from deckland.mission.trigger import LaserTriggerConfig

__all__ = ["MissionConfig", "SwitchMode", "load_mission_config"]

#: With the far track's moving start, the UAV facing the traffic turns back to face it only
#: once the deck is this far behind (:attr:`GuidanceParams.turn_ahead_m`; it turns to the road
#: direction once a detected deck is 1 m ahead), metres.
_TURN_AHEAD_M = 4.0
#: With the far track's moving start, no steering across the road toward a deck farther
#: behind than this (it arrives along the road the UAV hovers over), metres.
_LATERAL_HOLD_BEHIND_M = 6.0
#: With it, the catch-up aims this far ahead of the deck (the camera faces back), metres.
_RENDEZVOUS_AHEAD_M = 0.0


class SwitchMode(Enum):
    """How CATCH_UP hands over to SERVO (Keipour et al., Section 3.3)."""

    TIME = "time"  # after catch_up_time_s (t_a)
    VISION = "vision"  # when the deck is detected again


@dataclass(frozen=True)
class MissionConfig:
    """Everything the mission knows before take-off (map, vehicle, gains, timeouts).

    Heights ``*_height_m`` are ENU z of the ground-relative mission unless they say "above the
    deck". All times in seconds of the mission clock.

    Attributes:
        hover_point_w_m: (x, y) ENU of the road point to hover over, metres (from the map).
        road_direction_rad: Direction of travel of the vehicle at the hover point (ENU yaw).
        road_map_w_m: The road's centreline, ``(x, y)`` ENU points in the direction of travel,
            metres (from the map; empty: no map). With a map the deck's track turns with the
            road (:mod:`deckland.control.road_map`): its filter is a coordinated turn at the
            road's rate, its prediction and feed-forward follow the road through curves, and
            the blind final and touchdown feed forward the velocity along the road.
        road_map_closed: Whether the mapped road is a loop (the figure 8).
        use_road_map: Whether a trial's composition hands the mission the track's map
            (``road_map_w_m``); False: the mission is told only the hover point and direction.
        hover_height_m: Hover height, ENU z, metres (the road is at ``ground_height_w_m``).
        ground_height_w_m: ENU z of the road surface, metres.
        deck_height_m: Height of the deck above the road, metres (MBZIRC 2017: 1.5).
        deck_circle_diameter_m: Diameter of the deck's outer circle, metres.
        hover_tolerance_m: Position tolerance to declare the hover point reached, metres.
        hover_speed_tolerance_mps: Speed below which the hover counts as settled, m/s.
        trigger_drop_m: Laser range drop meaning "vehicle below" (< deck height), metres.
        trigger_confirm_readings: Consecutive low readings to fire the laser trigger.
        trigger_baseline_readings: Readings in the laser trigger's median baseline.
        trigger_max_gap_s: Dropout gap that resets a laser's low streak, s.
        camera_trigger: Whether a deck detection while waiting also triggers.
        camera_trigger_detections: Consecutive detections that fire the camera trigger.
        idle_detection_stride: While going to the hover point and waiting, the detector runs on
            every n-th camera frame only (3: 10 Hz from a 30 Hz camera; the paper's detector
            needed > 10 Hz); 1 runs it on every frame.
        min_detection_confidence: Detections below this confidence are ignored.
        reject_frozen_frames: A frame with the same pixels as the previous one (a frozen
            camera) is not run through the detector: the deck counts as lost meanwhile.
        switch_mode: CATCH_UP -> SERVO by time (``t_a``) or by vision.
        catch_up_time_s: ``t_a`` of the time switch, s.
        catch_up_speed_margin_mps: Catch-up speed above the vehicle's, m/s.
        catch_up_gain_per_s: Catch-up position gain toward the aim point behind the deck, 1/s.
        catch_up_standoff_m: The catch-up aims this far behind the predicted deck centre, m.
        laser_tilt_rad: Tilt of the side lasers from the down laser, about the body x axis.
        laser_mount_z_m: Height of the lasers' origin in the body frame (FLU z, negative
            below the body origin), metres.
        front_to_deck_m: Along-road distance from the vehicle's front (what the lasers see
            first) back to the deck centre, metres; places the deck at the laser trigger.
        trigger_position_sigma_m: Uncertainty of that trigger-based deck position, metres.
        catch_up_timeout_s: Vision switch: abort if the deck is not seen within this, s.
        vision_switch_detections: Consecutive detections for the vision switch.
        vision_switch_slope: The vision switch also needs the deck estimated within
            ``0.3 m + slope * height above the deck`` horizontally (else catch-up goes on).
        wait_gimbal_pitch_rad: Gimbal pitch while going to the hover point and waiting.
        catch_up_gimbal_pitch_rad: Gimbal pitch during catch-up while the deck is not seen.
        truck_speed_prior_mps: Known vehicle speed (paper's assumption), m/s.
        use_speed_prior: Whether the estimator starts from the known speed and direction.
        prior_sigma_mps: Standard deviation of that prior, m/s.
        estimator_accel_sigma_mps2: Estimator process noise, m/s^2.
        estimator_position_sigma_m: Estimator measurement noise, metres.
        estimator_jerk_sigma_mps3: White-jerk noise of the estimator's acceleration state
            (:class:`deckland.control.estimator.EstimatorConfig`): in traffic the vehicle
            accelerates for seconds, the feed-forward and the blind prediction follow it,
            m/s^3; None: constant velocity.
        estimator_accel_time_constant_s: That acceleration decays with this time constant
            (Singer: a curve's centripetal acceleration ends with the curve, the traffic's
            with its speed change), s; None: held constant.
        lidar_backprojection: With the down lidar over the deck, a detection is
            back-projected from the lidar's height above it
            (:func:`deckland.control.deck_geometry.lidar_body_z_w_m`) instead of the
            odometry's (within ``lidar_height_tolerance_m`` of it): the GPS height's error
            (0.3-0.4 m in a figure-8 curve) scales every offset measured close to the deck.
        ring_size_height: With the down lidar off the deck (tilted in a curve, or the UAV
            beside the deck), a detection whose whole ring is fitted is back-projected from
            the height its ring's apparent size gives
            (:func:`deckland.control.circle_pose.circle_center_from_ellipse`, the ring's known
            diameter), within ``lidar_height_tolerance_m`` of the odometry's, and that height
            is the height above the deck for ``feature_hold_s``: off the deck the GPS height
            is the only other one.
        cut_ring_sigma_scale: A detection whose ring leaves the frame
            (:func:`deckland.control.deck_geometry.ellipse_leaves_frame`: fitted to the arcs
            inside it, its centre biased by a slowly changing amount) is fused into the deck's
            track with this times ``estimator_position_sigma_m`` (1: like any other).
        ibvs_gain: IBVS gain lambda, 1/s.
        landing_height_m: Height of the body origin above the deck in the landing pose, m.
        landing_gimbal_pitch_rad: Gimbal pitch in the landing pose (defines s*).
        servo_virtual_camera: Servo on the detection de-rotated into a virtual camera at the
            landing pose's gimbal angles (True), or on the raw features with the current gimbal
            angles (False; the gimbal's tracking then hides most of the horizontal error).
        gimbal_gain: Gimbal pitch controller gain, in (0, 1].
        gimbal_mount_pitch_offset_rad: Optical-axis pitch minus reported gimbal pitch.
        feature_hold_s: Features older than this are not servoed on, s.
        loss_timeout_s: Deck lost above the safe height longer than this aborts, s.
        gimbal_reacquire_s: Deck lost longer than this in CATCH_UP or SERVO: the gimbal turns
            from the last detection's row to the deck's predicted position, to find it again
            before ``loss_timeout_s`` aborts, s.
        low_loss_timeout_s: Deck lost below the safe height longer than this -> BLIND_FINAL, s.
        safe_height_m: Height above the deck separating "high" from "low" losses, metres.
        servo_timeout_s: SERVO longer than this aborts, s.
        turn_abort_rad: Abort (high up) when the vehicle's course leaves the road direction by
            more than this (the vehicle is turning).
        descent_cone_slope: SERVO descends only while the estimated horizontal distance to the
            deck is below ``0.3 m + slope * height above the deck`` (else it holds height).
        servo_horizontal_gain_per_s: Metric horizontal gain the IBVS correction is raised to
            where the constant-``L(s*, Z*)`` law is weaker (its gain is ``ibvs_gain * Z*/Z``
            at depth ``Z``), 1/s; 0 = the paper's law unscheduled.
        servo_vertical_gain_per_s: The same for the descent, 1/s; 0 = unscheduled.
        servo_descent_max_mps: Fastest SERVO descent, m/s.
        servo_final_descent_mps: Slowest SERVO descent below ``safe_height_m`` while the deck
            is predicted centred at touchdown (with the endless road's low guard; see
            :class:`deckland.control.guidance.GuidanceParams`), m/s; 0 = off.
        estimator_sigma_height_m: Below this height above the deck the deck filter's position
            sigma shrinks in proportion to the height (to a fifth of it at most): the
            back-projection's error grows with the range, and close over the deck a lagging
            velocity slides the deck away in a curve or while the vehicle speeds up (on the
            figure 8 a filter with a constant sigma lagged a 1 m/s^2 speed-up by 0.3-0.4 m/s
            in the last half second and the UAV touched down on the deck's edge), m; 0 = a
            constant sigma.
        fast_descent_cone_slope: The descent is scheduled up only while the deck is estimated
            within ``0.3 m + slope * height above the deck``.
        low_descent_radius_m: Below ``safe_height_m`` above the deck SERVO descends only while
            the deck is estimated within this horizontally (after the vehicle's response
            lag), whatever the descent cone allows there: the cone's 2 m at 1.5 m let a UAV
            held 0.6 m beside the deck in a curve descend onto its edge, m; 0 = off.
        low_descent_needs_lidar: Below ``safe_height_m`` SERVO does not descend while the
            height above the deck is the odometry's alone (the down lidar's spot off the deck
            longer than ``lidar_hold_s``): the deck's offset is measured at that height, and
            the GPS height's error scales it.
        curve_hold_per_m: With a road map: while the road's curvature changes by more than
            this where the deck drives during the rest of the landing (from the safe height:
            the blind descent's and touchdown's times at the deck's speed, plus
            ``curve_margin_m`` before and after), SERVO holds at ``safe_height_m`` and no
            blind descent or touchdown starts: a curve's entry or exit is where the predicted
            path is only as good as the map's alignment, 1/m; 0 = off.
        curve_margin_m: The map's misalignment along the road that margin allows for: the
            deck is measured in the odometry frame, off the map by the GPS error, m.
        blind_final_duration_s: Longest blind final before the lidar must see landing height, s.
        blind_final_max_offset_m: The blind final aborts (climbs) when the predicted horizontal
            distance to the deck centre exceeds this: landing blind off the deck is a crash.
        blind_position_gain_per_s: Gain steering the blind final toward the predicted deck
            centre (added to the vehicle's velocity), 1/s.
        blind_descent_mps: Descent speed during the blind final, m/s.
        commit_offset_m: The blind final descends only while the deck centre predicted at
            touchdown (the relative position plus the relative velocity over the time to go)
            is within this; otherwise it holds its height and corrects, m.
        commit_grace_s: The blind final aborts when it stays uncommitted this long, s.
        blind_drift_mps: How fast the blind prediction of the deck may drift from the truth
            (the deck's velocity is known only to about this): the blind final descends only
            while the predicted touchdown offset plus this times the time without a detection
            at contact stays within ``touchdown_max_offset_m`` (0 = no such margin), m/s.
        blind_drift_sigma_factor: That drift rate is at least this times the deck filter's
            velocity standard deviation (0 = off).
        blind_max_relative_speed_mps: No blind descent while the UAV moves relative to the
            deck faster than this horizontally (0 = off), m/s.
        touchdown_max_offset_m: TOUCHDOWN aborts (climbs) when the predicted touchdown offset
            exceeds this (the feet would leave the deck); nor does it start while the deck's
            centre is farther than this now, whatever the prediction, m.
        touchdown_response_s: The time the vehicle's vertical response adds to the fast
            descent's ``height / touchdown_descent_mps`` (command latency, the sink's build-up),
            s: the touchdown offset that starts TOUCHDOWN and that aborts it is predicted over
            the sum (0 = the kinematic time alone).
        touchdown_abort_loss_m: The height a climb commanded in TOUCHDOWN still loses before it
            rises (the command latency, the fast descent's sink building up: 0.2-0.38 m on the
            simulated vehicle after 0.1-0.3 s of TOUCHDOWN at 0.04-0.15 s of latency), m: lower
            than ``contact_range_m`` plus this, a predicted miss no longer aborts TOUCHDOWN (the
            climb would touch down anyway, later and further out), which keeps steering toward
            the deck's centre (0 = always abort).
        touchdown_position_gain_per_s: Gain steering TOUCHDOWN toward the predicted deck
            centre, 1/s.
        lidar_hold_s: While the down lidar's spot lies beyond the deck's edge (the UAV tilted
            beside the deck: the beam reaches the truck's lower parts), the height above the
            deck is the lidar's last one over it, carried by the odometry's vertical velocity,
            for at most this long, then the odometry's corrected by the lidar's bias, s.
        lidar_spot_margin_m: The spot counts as beyond the edge this far inside it, m.
        lidar_spot_max_height_m: The spot is placed only below this height above the deck,
            m: close over the deck its estimate is good to centimetres; higher up, the
            approach's estimate errs by tenths of a metre, and a spot placed beyond the edge
            was as often on the cab's roof, 0.15 m below the deck, whose range is a better
            height than the odometry's (at 50 km/h it slowed the landings by a second).
        deck_side_m: Side of the deck's square, metres (MBZIRC 2017: 1.5).
        touchdown_max_correction_mps: Largest horizontal speed TOUCHDOWN's and the blind
            final's correction toward the predicted deck centre may add to the feed-forward,
            m/s: the correction is a velocity relative to the deck at contact (slip), so it is
            kept small (the offset is corrected while the deck is seen).
        lidar_landing_height_m: Down-lidar range (over the deck) that starts TOUCHDOWN, metres.
        lidar_confirm_readings: Consecutive new down-lidar readings needed for the landing
            height (and for the TOUCHDOWN abort range): rejects single spurious returns.
        lidar_height_tolerance_m: A landing-height reading counts, and the lidar's height
            back-projects the detections, only within this of the odometry's height above the
            deck corrected by the lidar's bias measured over the deck (rejects spikes and a
            stuck laser; the bias follows the GPS height's drift), metres.
        touchdown_descent_mps: Fast descent speed in TOUCHDOWN, m/s.
        contact_range_m: Down-lidar range at contact (lidar height above the skids), metres.
        contact_vz_mps: |vertical speed| below which a stalled descent means contact, m/s.
        contact_min_s: Time in TOUCHDOWN before a stalled descent counts as contact, s.
        touchdown_timeout_s: TOUCHDOWN longer than this without contact aborts, s.
        touchdown_abort_range_m: Down range above this in TOUCHDOWN (deck gone) aborts, metres.
        max_retries: Aborts allowed before FAILED (attempts = max_retries + 1).
        abort_climb_mps: Climb speed in ABORT, m/s.
        abort_clear_height_m: An abort (not following the deck) flies with the deck (as
            TOUCHDOWN: its velocity and a small correction toward its centre) while lower than
            this above it, then climbs in place, metres; 0 = in place at
            once (a climb begun at 0.7 m still sank 0.3 m while the truck drove 3 m on: the
            UAV slid onto the deck's rear edge).
        estimate_heading_bias: Estimate the compass bias from GPS course vs command in flight.
        velocity_response_tau_s: Time constant of the flight controller's velocity response, s:
            the 63 % rise time of a 2 m/s step from hover (DJI M100 class 0.49; issue 9's
            SITLs: PX4 0.95, ArduPilot 0.86).
        velocity_response_gain: Steady-state velocity per unit set-point of that response (PX4:
            about 0.94), in (0.5, 1.5].
        feed_forward_lead_s: Lead of the road-map feed-forward beyond
            ``velocity_response_tau_s``, s: with a road map, the servo feeds forward the deck's
            velocity this much later than the response time on the map's road.
            A velocity loop follows a turning set-point with the mean delay of its whole chain
            (command latency, attitude loop, then the velocity loop), more than its step's 63 %
            rise time; in the figure 8's curves (2.2 m/s^2 at 23 km/h) each 0.1 s missing leaves
            0.2 m/s of feed-forward deficit, held off by an offset outward of the curve.
        guidance_response_tau_s: Velocity response time constant the guidance gains were tuned
            for, s; with ``precompensate_response`` every horizontal command is shaped so that
            the vehicle responds with it (:mod:`deckland.control.response`).
        precompensate_response: Pre-compensate the commands for the vehicle's response.
        compensate_latency: Propagate each detection from its frame's exposure time to the
            command's time with the deck's estimated motion and the UAV's odometry (IBVS
            features and the deck-position measurement; :mod:`deckland.mission.compensation`).
        max_horizontal_speed_mps: Vehicle limit on the horizontal command norm, m/s.
        max_vertical_speed_mps: Vehicle limit on |vz|, m/s.
        max_yaw_rate_radps: Vehicle limit on |yaw rate|, rad/s.
        min_gimbal_pitch_rad: Gimbal pitch lower limit (0 = forward).
        max_gimbal_pitch_rad: Gimbal pitch upper limit (pi/2 = down).
        hold_last_s: A non-finite command holds the last valid one this long, then hovers, s.
        odometry_timeout_s: Odometry older than this counts as missing, s.
        max_dt_s: Largest mission-clock step per tick (clock jumps are clamped), s.
        cruise_speed_mps: Tracker cruise speed to the hover point, m/s.
        position_gain_per_s: Tracker position gain, 1/s.
        cross_track_gain_per_s: Tracker Hoffmann cross-track gain, 1/s.
        vertical_gain_per_s: Tracker height gain, 1/s.
        yaw_gain_per_s: Tracker yaw gain, 1/s.
        intercept_guidance: Catch up by the minimum-time rendezvous within the vehicle's limits
            (:mod:`deckland.control.intercept`) with a feed-forward that follows the deck's
            estimated turn, hand over to SERVO only once speed-matched, and do not chase a deck
            faster than the UAV can fly (issue 11; off: the paper's catch-up).
        max_tilt_rad: Vehicle tilt limit (M100: 35 deg): acceleration ``g tan(tilt)``.
        intercept_accel_fraction: Fraction of that acceleration the intercept plans with.
        intercept_handover_speed_mps: With intercept guidance, CATCH_UP hands over to SERVO only
            when the UAV's speed relative to the deck is below this, m/s.
        face_traffic: Wait and catch up yawed against the road direction, the camera (at
            ``wait_gimbal_pitch_rad``) watching the vehicle approach: the intercept then starts
            while the vehicle is still behind (a moving start); the yaw target of every
            tracker-flown state is :attr:`yaw_target_rad`.
        approach_detection: While waiting (facing the traffic), watch the road for a moving
            object (:mod:`deckland.vision.motion`, :mod:`deckland.mission.approach`): its track
            measures the vehicle's speed far up the road (before its deck can be detected),
            seeds the deck's estimate and triggers the moving start when it is due
            (:meth:`deckland.mission.modes.ModeLogic.approach_due`); its first estimate is the
            first detection.
        abort_follow_deck: On an abort, climb keeping pace with the deck (gimbal on it) and
            go back to SERVO when it is re-acquired at the hover height, instead of returning
            to the hover point (an endless road: the vehicle never passes it again; on a
            circuit, the retry need not wait a lap for it); see :mod:`deckland.mission.modes`.
        approach_lead_s: The moving start fires this much earlier than a rendezvous from rest
            needs (the velocity loop's lag, the estimate's noise), seconds.
        velocity_trim_gain_per_s: Integral gain of the feed-forward's trim while servoing (the
            deck's velocity minus the UAV's, integrated, at most ``_MAX_TRIM_MPS``, added to the
            feed-forward): removes the steady speed deficit of a velocity loop without an
            integrator at highway speed (drag), 1/s; 0 = off.
        offset_trim_gain_per_s2: Integral gain of the same trim on the offset from the deck
            (its predicted centre minus the UAV, while it is seen): the servo's integral
            action, which removes the steady offset a constant disturbance of the velocity loop
            leaves (at highway speed the residual compass bias rotates the feed-forward:
            ``v * bias``), 1/s^2; 0 = off; only with ``velocity_trim_gain_per_s > 0``.
    """

    # [map]
    hover_point_w_m: tuple[float, float] = (0.0, 0.0)
    road_direction_rad: float = 0.0
    road_map_w_m: tuple[tuple[float, float], ...] = ()
    road_map_closed: bool = True
    use_road_map: bool = True
    hover_height_m: float = 5.0
    ground_height_w_m: float = 0.0
    deck_height_m: float = 1.5
    deck_circle_diameter_m: float = 1.0
    hover_tolerance_m: float = 0.5
    hover_speed_tolerance_mps: float = 0.5
    # [trigger]
    trigger_drop_m: float = 1.0
    trigger_confirm_readings: int = 3
    trigger_baseline_readings: int = 5
    trigger_max_gap_s: float = 0.5
    camera_trigger: bool = True
    camera_trigger_detections: int = 2
    idle_detection_stride: int = 3
    min_detection_confidence: float = 0.5
    reject_frozen_frames: bool = True
    # [catch_up]
    switch_mode: SwitchMode = SwitchMode.VISION
    catch_up_time_s: float = 1.5
    catch_up_speed_margin_mps: float = 2.0
    catch_up_gain_per_s: float = 1.0
    catch_up_standoff_m: float = 1.0
    laser_tilt_rad: float = math.radians(30.0)
    laser_mount_z_m: float = -0.10
    front_to_deck_m: float = 2.2
    trigger_position_sigma_m: float = 1.5
    catch_up_timeout_s: float = 6.0
    vision_switch_detections: int = 2
    vision_switch_slope: float = 1.0
    wait_gimbal_pitch_rad: float = math.pi / 2.0
    catch_up_gimbal_pitch_rad: float = math.radians(60.0)
    # [estimator]
    truck_speed_prior_mps: float = 15.0 / 3.6
    use_speed_prior: bool = True
    prior_sigma_mps: float = 1.0
    estimator_accel_sigma_mps2: float = 1.0
    estimator_position_sigma_m: float = 0.15
    estimator_jerk_sigma_mps3: float | None = None
    estimator_accel_time_constant_s: float | None = None
    lidar_backprojection: bool = True
    ring_size_height: bool = True
    cut_ring_sigma_scale: float = 1.0
    # [servo]
    ibvs_gain: float = 2.5
    landing_height_m: float = 0.5
    landing_gimbal_pitch_rad: float = math.pi / 2.0
    servo_virtual_camera: bool = True
    gimbal_gain: float = 0.8
    gimbal_mount_pitch_offset_rad: float = 0.0
    feature_hold_s: float = 0.25
    loss_timeout_s: float = 1.0
    gimbal_reacquire_s: float = 0.4
    low_loss_timeout_s: float = 0.1
    safe_height_m: float = 1.5
    servo_timeout_s: float = 20.0
    turn_abort_rad: float = math.radians(45.0)
    descent_cone_slope: float = 1.2
    servo_horizontal_gain_per_s: float = 1.0
    servo_vertical_gain_per_s: float = 1.0
    servo_descent_max_mps: float = 1.2
    servo_final_descent_mps: float = 0.0
    estimator_sigma_height_m: float = 3.0
    fast_descent_cone_slope: float = 0.5
    low_descent_radius_m: float = 0.45
    low_descent_needs_lidar: bool = True
    curve_hold_per_m: float = 0.02
    curve_margin_m: float = 3.0
    # [blind_final]
    blind_final_duration_s: float = 1.5
    blind_final_max_offset_m: float = 0.6
    blind_position_gain_per_s: float = 1.0
    blind_descent_mps: float = 1.0
    commit_offset_m: float = 0.3
    commit_grace_s: float = 0.3
    blind_drift_mps: float = 0.25
    blind_drift_sigma_factor: float = 0.0
    blind_max_relative_speed_mps: float = 0.0
    touchdown_max_offset_m: float = 0.45
    touchdown_response_s: float = 0.1
    touchdown_abort_loss_m: float = 0.4
    touchdown_position_gain_per_s: float = 1.0
    touchdown_max_correction_mps: float = 0.25
    lidar_hold_s: float = 1.0
    lidar_spot_margin_m: float = 0.05
    lidar_spot_max_height_m: float = 1.5
    deck_side_m: float = 1.5
    # [touchdown]
    lidar_landing_height_m: float = 0.6
    lidar_confirm_readings: int = 2
    lidar_height_tolerance_m: float = 0.6
    touchdown_descent_mps: float = 1.6
    contact_range_m: float = 0.15
    contact_vz_mps: float = 0.1
    contact_min_s: float = 0.3
    touchdown_timeout_s: float = 2.5
    touchdown_abort_range_m: float = 1.5
    # [abort]
    max_retries: int = 2
    abort_climb_mps: float = 2.0
    abort_clear_height_m: float = 1.0
    # [heading]
    estimate_heading_bias: bool = True
    # [response]
    velocity_response_tau_s: float = 0.49
    velocity_response_gain: float = 1.0
    feed_forward_lead_s: float = 0.1
    guidance_response_tau_s: float = 0.49
    precompensate_response: bool = True
    compensate_latency: bool = True
    # [limits]
    max_horizontal_speed_mps: float = 17.0
    max_vertical_speed_mps: float = 4.0
    max_yaw_rate_radps: float = math.radians(100.0)
    min_gimbal_pitch_rad: float = 0.0
    max_gimbal_pitch_rad: float = math.pi / 2.0
    hold_last_s: float = 0.2
    odometry_timeout_s: float = 0.5
    max_dt_s: float = 0.5
    # [tracker]
    cruise_speed_mps: float = 6.0
    position_gain_per_s: float = 0.8
    cross_track_gain_per_s: float = 1.0
    vertical_gain_per_s: float = 1.0
    yaw_gain_per_s: float = 1.0
    # [intercept] (issue 11: beyond the paper's speeds; off on the paper's scenarios)
    intercept_guidance: bool = False
    max_tilt_rad: float = math.radians(35.0)
    intercept_accel_fraction: float = 0.6
    intercept_handover_speed_mps: float = 1.5
    face_traffic: bool = False
    approach_detection: bool = False
    approach_lead_s: float = 0.6
    velocity_trim_gain_per_s: float = 0.0
    offset_trim_gain_per_s2: float = 0.0
    abort_follow_deck: bool = True

    def __post_init__(self) -> None:
        hp = self.hover_point_w_m
        if not isinstance(hp, tuple) or len(hp) != 2:
            raise ValueError(f"hover_point_w_m: expected (x, y), got {hp!r}")
        for i, v in enumerate(hp):
            finite_float(v, f"hover_point_w_m[{i}]")
        self.road_map()  # checks the points
        if not isinstance(self.switch_mode, SwitchMode):
            raise TypeError(f"switch_mode: expected SwitchMode, got {self.switch_mode!r}")
        for name in (
            "camera_trigger", "use_speed_prior", "servo_virtual_camera", "estimate_heading_bias",
            "precompensate_response", "compensate_latency", "intercept_guidance", "face_traffic",
            "road_map_closed", "use_road_map",
            "approach_detection", "abort_follow_deck", "lidar_backprojection",
            "ring_size_height", "low_descent_needs_lidar",
        ):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name}: expected a bool, got {getattr(self, name)!r}")
        for name in (
            "trigger_confirm_readings",
            "trigger_baseline_readings",
            "camera_trigger_detections",
            "idle_detection_stride",
            "vision_switch_detections",
            "lidar_confirm_readings",
        ):
            positive_int(getattr(self, name), name)
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or (
            self.max_retries < 0
        ):
            raise ValueError(f"max_retries: must be an integer >= 0, got {self.max_retries!r}")
        for name in (
            "road_direction_rad", "ground_height_w_m", "gimbal_mount_pitch_offset_rad",
            "laser_mount_z_m",
        ):
            finite_float(getattr(self, name), name)
        for name in (
            "hover_height_m", "deck_height_m", "deck_circle_diameter_m", "hover_tolerance_m",
            "hover_speed_tolerance_mps", "trigger_drop_m", "trigger_max_gap_s",
            "catch_up_time_s", "catch_up_timeout_s", "prior_sigma_mps", "catch_up_gain_per_s",
            "laser_tilt_rad", "trigger_position_sigma_m", "descent_cone_slope",
            "vision_switch_slope",
            "estimator_accel_sigma_mps2", "estimator_position_sigma_m", "ibvs_gain",
            "landing_height_m", "feature_hold_s", "loss_timeout_s", "gimbal_reacquire_s",
            "low_loss_timeout_s",
            "safe_height_m", "servo_timeout_s", "turn_abort_rad", "blind_final_duration_s",
            "blind_final_max_offset_m", "blind_position_gain_per_s",
            "blind_descent_mps", "lidar_landing_height_m", "touchdown_descent_mps",
            "commit_offset_m", "touchdown_max_offset_m", "commit_grace_s",
            "lidar_height_tolerance_m", "lidar_hold_s", "deck_side_m", "lidar_spot_max_height_m",
            "cut_ring_sigma_scale",
            "contact_range_m", "contact_vz_mps", "touchdown_timeout_s",
            "touchdown_abort_range_m", "abort_climb_mps", "max_horizontal_speed_mps",
            "max_vertical_speed_mps", "max_yaw_rate_radps", "odometry_timeout_s", "max_dt_s",
            "cruise_speed_mps", "position_gain_per_s", "cross_track_gain_per_s",
            "vertical_gain_per_s", "yaw_gain_per_s", "velocity_response_tau_s",
            "guidance_response_tau_s", "servo_descent_max_mps", "max_tilt_rad",
            "intercept_accel_fraction", "intercept_handover_speed_mps",
        ):
            positive_float(getattr(self, name), name)
        for name in (
            "catch_up_speed_margin_mps", "truck_speed_prior_mps", "contact_min_s", "hold_last_s",
            "catch_up_standoff_m", "front_to_deck_m", "servo_horizontal_gain_per_s",
            "servo_vertical_gain_per_s", "touchdown_position_gain_per_s",
            "touchdown_max_correction_mps",
            "fast_descent_cone_slope", "blind_drift_mps", "approach_lead_s",
            "velocity_trim_gain_per_s",
            "offset_trim_gain_per_s2",
            "servo_final_descent_mps",
            "estimator_sigma_height_m",
            "blind_drift_sigma_factor",
            "blind_max_relative_speed_mps",
            "low_descent_radius_m",
            "curve_hold_per_m",
            "curve_margin_m",
            "feed_forward_lead_s",
            "abort_clear_height_m",
            "lidar_spot_margin_m",
            "touchdown_response_s",
            "touchdown_abort_loss_m",
        ):
            non_negative_float(getattr(self, name), name)
        for name in ("estimator_jerk_sigma_mps3", "estimator_accel_time_constant_s"):
            if getattr(self, name) is not None:
                positive_float(getattr(self, name), name)
        if self.offset_trim_gain_per_s2 > 0.0 and self.velocity_trim_gain_per_s <= 0.0:
            raise ValueError(
                f"offset_trim_gain_per_s2: {self.offset_trim_gain_per_s2} needs"
                f" velocity_trim_gain_per_s > 0 (the trim is off), got"
                f" {self.velocity_trim_gain_per_s}"
            )
        if self.cut_ring_sigma_scale < 1.0:
            raise ValueError(
                f"cut_ring_sigma_scale: must be >= 1, got {self.cut_ring_sigma_scale}"
            )
        float_in_range(self.min_detection_confidence, "min_detection_confidence", 0.0, 1.0)
        if self.trigger_drop_m >= self.deck_height_m:
            raise ValueError(
                f"trigger_drop_m: must be below deck_height_m ({self.deck_height_m}) so the deck"
                f" itself fires it, got {self.trigger_drop_m}"
            )
        if self.hover_height_m - self.ground_height_w_m <= self.deck_height_m + self.safe_height_m:
            raise ValueError(
                f"hover_height_m: must be above ground + deck_height_m + safe_height_m"
                f" ({self.ground_height_w_m + self.deck_height_m + self.safe_height_m}),"
                f" got {self.hover_height_m}"
            )
        if self.trigger_baseline_readings < 1:
            raise ValueError("trigger_baseline_readings: must be >= 1")
        if self.contact_range_m >= self.lidar_landing_height_m:
            raise ValueError(
                f"contact_range_m: must be below lidar_landing_height_m"
                f" ({self.lidar_landing_height_m}), got {self.contact_range_m}"
            )
        if self.touchdown_abort_range_m <= self.lidar_landing_height_m:
            raise ValueError(
                f"touchdown_abort_range_m: must be above lidar_landing_height_m"
                f" ({self.lidar_landing_height_m}), got {self.touchdown_abort_range_m}"
            )
        float_in_range(self.gimbal_gain, "gimbal_gain", 1e-6, 1.0)
        # Build the sub-configs once so their own checks name the offending field.
        self.vehicle_limits()
        self.gimbal_controller(0.0)
        self.laser_trigger_config()
        self.estimator_config()
        self.tracker_gains()
        self.response_model()

    # --- views on the sub-configs of the control pieces -------------------------------------

    def road_map(self) -> RoadMap | None:
        """The road map of ``road_map_w_m`` (None without one).

        Raises:
            ValueError: Points that are not finite ``(x, y)`` pairs, or fewer than two.
        """
        pts = self.road_map_w_m
        if not isinstance(pts, tuple):
            raise TypeError(f"road_map_w_m: expected a tuple of (x, y), got {type(pts).__name__}")
        if not pts:
            return None
        try:
            arr = np.asarray(pts, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("road_map_w_m: expected (x, y) number pairs") from None
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"road_map_w_m: expected (x, y) pairs, got shape {arr.shape}")
        try:
            return RoadMap.from_polyline(arr, closed=self.road_map_closed)
        except ValueError as exc:
            raise ValueError(f"road_map_w_m: {exc}") from None

    @property
    def deck_plane_z_w_m(self) -> float:
        """ENU z of the deck's surface, metres."""
        return self.ground_height_w_m + self.deck_height_m

    def vehicle_limits(self) -> VehicleLimits:
        """The command limits."""
        return VehicleLimits(
            max_horizontal_speed_mps=self.max_horizontal_speed_mps,
            max_vertical_speed_mps=self.max_vertical_speed_mps,
            max_yaw_rate_radps=self.max_yaw_rate_radps,
            min_gimbal_pitch_rad=self.min_gimbal_pitch_rad,
            max_gimbal_pitch_rad=self.max_gimbal_pitch_rad,
        )

    def gimbal_controller(self, desired_y_norm: float) -> GimbalPitchController:
        """The gimbal pitch controller holding the deck centre at ``desired_y_norm``."""
        return GimbalPitchController(
            desired_y_norm=desired_y_norm,
            gain=self.gimbal_gain,
            mount_pitch_offset_rad=self.gimbal_mount_pitch_offset_rad,
            min_pitch_rad=self.min_gimbal_pitch_rad,
            max_pitch_rad=self.max_gimbal_pitch_rad,
        )

    def laser_trigger_config(self) -> LaserTriggerConfig:
        """Parameters of the hardened Algorithm 1."""
        return LaserTriggerConfig(
            drop_m=self.trigger_drop_m,
            confirm_readings=self.trigger_confirm_readings,
            baseline_readings=self.trigger_baseline_readings,
            min_baseline_readings=min(3, self.trigger_baseline_readings),
            max_gap_s=self.trigger_max_gap_s,
        )

    def estimator_config(self) -> EstimatorConfig:
        """Deck-velocity estimator parameters (prior along the road direction)."""
        return EstimatorConfig(
            accel_sigma_mps2=self.estimator_accel_sigma_mps2,
            position_sigma_m=self.estimator_position_sigma_m,
            prior_speed_mps=self.truck_speed_prior_mps if self.use_speed_prior else None,
            prior_direction_rad=self.road_direction_rad,
            prior_sigma_mps=self.prior_sigma_mps,
            jerk_sigma_mps3=self.estimator_jerk_sigma_mps3,
            accel_time_constant_s=self.estimator_accel_time_constant_s,
        )

    def response_model(self) -> VelocityResponseModel:
        """The vehicle's horizontal velocity response (first-order model)."""
        try:
            return VelocityResponseModel(self.velocity_response_tau_s, self.velocity_response_gain)
        except ValueError as exc:  # name the mission field
            raise ValueError(str(exc).replace("tau_s:", "velocity_response_tau_s:").replace(
                "steady_gain:", "velocity_response_gain:")) from None

    def tracker_gains(self) -> TrackerGains:
        """Path tracker gains."""
        return TrackerGains(
            cruise_speed_mps=self.cruise_speed_mps,
            position_gain_per_s=self.position_gain_per_s,
            cross_track_gain_per_s=self.cross_track_gain_per_s,
            vertical_gain_per_s=self.vertical_gain_per_s,
            yaw_gain_per_s=self.yaw_gain_per_s,
        )

    def guidance_params(self) -> GuidanceParams:
        """Parameters of the per-state guidance laws (:mod:`deckland.control.guidance`)."""
        slow = min(1.0, self.guidance_response_tau_s / self.velocity_response_tau_s)
        return GuidanceParams(
            hover_point_w_m=(float(self.hover_point_w_m[0]), float(self.hover_point_w_m[1])),
            hover_height_m=self.hover_height_m,
            road_direction_rad=self.road_direction_rad,
            gains=self.tracker_gains(),
            catch_up_speed_margin_mps=self.catch_up_speed_margin_mps,
            catch_up_gain_per_s=self.catch_up_gain_per_s,
            catch_up_standoff_m=self.catch_up_standoff_m,
            abort_climb_mps=self.abort_climb_mps,
            abort_clear_height_m=self.abort_clear_height_m,
            blind_position_gain_per_s=self.blind_position_gain_per_s,
            blind_descent_mps=self.blind_descent_mps,
            touchdown_descent_mps=self.touchdown_descent_mps,
            commit_offset_m=self.commit_offset_m,
            blind_drift_mps=self.blind_drift_mps,
            contact_max_offset_m=self.touchdown_max_offset_m,
            lidar_landing_height_m=self.lidar_landing_height_m,
            touchdown_position_gain_per_s=self.touchdown_position_gain_per_s,
            touchdown_max_correction_mps=self.touchdown_max_correction_mps,
            descent_cone_slope=self.descent_cone_slope,
            # a vehicle slower than the guidance's nominal one gets proportionally lower gains
            servo_horizontal_gain_per_s=self.servo_horizontal_gain_per_s * slow,
            servo_vertical_gain_per_s=self.servo_vertical_gain_per_s * slow,
            servo_descent_max_mps=self.servo_descent_max_mps,
            fast_descent_cone_slope=self.fast_descent_cone_slope,
            intercept=self.intercept_limits() if self.intercept_guidance else None,
            lead_s=self.velocity_response_tau_s,
            rendezvous_lead_s=self.velocity_response_tau_s if self.approach_detection else 0.0,
            turn_ahead_m=_TURN_AHEAD_M if self.approach_detection else 0.0,
            descend_behind=self.approach_detection,
            lateral_hold_behind_m=_LATERAL_HOLD_BEHIND_M if self.approach_detection else 0.0,
            rendezvous_ahead_m=_RENDEZVOUS_AHEAD_M if self.approach_detection else 0.0,
            depth_aware_target=self.approach_detection,
            low_guard_height_m=self.safe_height_m if self.approach_detection else 0.0,
            low_cone_height_m=self.safe_height_m if self.low_descent_radius_m > 0.0 else 0.0,
            low_cone_radius_m=self.low_descent_radius_m,
            odometry_height_hold_m=self.safe_height_m if self.low_descent_needs_lidar else 0.0,
            curve_hold_height_m=self.safe_height_m if self.curve_hold_per_m > 0.0 else 0.0,
            curve_hold_per_m=self.curve_hold_per_m,
            final_descent_mps=self.servo_final_descent_mps,
            blind_drift_sigma_factor=self.blind_drift_sigma_factor,
            blind_max_relative_speed_mps=self.blind_max_relative_speed_mps,
            yaw_target_rad=self.yaw_target_rad,
            deck_plane_z_w_m=self.deck_plane_z_w_m if self.intercept_guidance else None,
        )

    @property
    def yaw_target_rad(self) -> float:
        """Yaw held while going to the hover point, waiting and catching up (ENU), radians."""
        return self.road_direction_rad + (math.pi if self.face_traffic else 0.0)

    def intercept_limits(self) -> InterceptLimits:
        """What the intercept guidance may ask of the vehicle (speed and tilt limits)."""
        return InterceptLimits(
            max_speed_mps=self.max_horizontal_speed_mps,
            max_tilt_rad=self.max_tilt_rad,
            accel_fraction=min(self.intercept_accel_fraction, 1.0),
            speed_margin_mps=0.0,
        )

    # --- TOML --------------------------------------------------------------------------------

    @classmethod
    def from_mapping(cls, data: typing.Mapping[str, Any], source: str = "config") -> MissionConfig:
        """Build from a (possibly table-grouped) mapping, as :func:`load_mission_config` does.

        Raises:
            ValueError: On an unknown or repeated key, naming it and ``source``.
            TypeError: On a value of the wrong type, naming the key.
        """
        flat: dict[str, Any] = {}
        where: dict[str, str] = {}

        def put(key: str, value: Any, table: str) -> None:
            if key in flat:
                raise ValueError(
                    f"{source}: key {key!r} given twice (in [{where[key]}] and [{table}])"
                )
            flat[key] = value
            where[key] = table

        for key, value in data.items():
            if isinstance(value, dict):
                for k, v in value.items():
                    put(k, v, key)
            else:
                put(key, value, "top level")
        hints = typing.get_type_hints(cls)
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in flat.items():
            name, conv = key, value
            if key.endswith("_deg") and key[:-4] + "_rad" in names:
                name, conv = key[:-4] + "_rad", math.radians(_number(value, f"{source}: {key}"))
            elif key.endswith("_degps") and key[:-6] + "_radps" in names:
                name = key[:-6] + "_radps"
                conv = math.radians(_number(value, f"{source}: {key}"))
            elif key.endswith("_kmh") and key[:-4] + "_mps" in names:
                name, conv = key[:-4] + "_mps", _number(value, f"{source}: {key}") / 3.6
            if name not in names:
                raise ValueError(
                    f"{source}: unknown key {key!r} (in [{where[key]}]); known keys: "
                    + ", ".join(sorted(names))
                )
            if name in kwargs:
                raise ValueError(f"{source}: {name!r} set twice (e.g. as _deg and _rad)")
            kwargs[name] = _coerce(hints[name], conv, f"{source}: {key}")
        return cls(**kwargs)


def _number(value: Any, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{label}: expected a number, got {value!r}")
    return float(value)


def _coerce(hint: Any, value: Any, label: str) -> Any:
    if hint is bool:
        if not isinstance(value, bool):
            raise TypeError(f"{label}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"{label}: expected an integer, got {value!r}")
        return value
    if hint is float or hint == float | None:
        # TOML has no null: an optional number that is set is a number
        return _number(value, label)
    if hint is SwitchMode:
        try:
            return SwitchMode(value)
        except ValueError as exc:
            raise ValueError(
                f"{label}: expected one of {[m.value for m in SwitchMode]}, got {value!r}"
            ) from exc
    if hint == tuple[tuple[float, float], ...]:
        if not isinstance(value, list | tuple):
            raise TypeError(f"{label}: expected a list of [x, y], got {value!r}")
        return tuple(_coerce(tuple[float, float], v, label) for v in value)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise TypeError(f"{label}: expected [x, y], got {value!r}")
        return (_number(value[0], label), _number(value[1], label))
    raise TypeError(f"{label}: unsupported field type {hint!r}")  # pragma: no cover


def load_mission_config(path: str | Path) -> MissionConfig:
    """Read a mission TOML file (see ``configs/mission.toml``).

    Raises:
        ValueError: On an unknown key, a bad value (naming the key) or invalid TOML.
        OSError: If the file cannot be read.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: invalid TOML: {exc}") from exc
    return MissionConfig.from_mapping(data, str(p))
