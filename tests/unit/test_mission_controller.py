"""State-machine transitions of MissionController on synthetic observations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import camera_pose_world, project_circle
from deckland.control.guidance import predicted_touchdown_offset_m
from deckland.messages import (
    CameraFrame,
    Command,
    DeckDetection,
    GimbalAngles,
    Observation,
    Odometry,
    VelocityCommand,
)
from deckland.mission.config import MissionConfig, SwitchMode
from deckland.mission.controller import MissionController, MissionPilot, MissionState
from deckland.mission.modes import AbortReason
from deckland.vision.features import Ellipse, ellipse_features_px

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])
DT = 1.0 / 30.0
ROAD_RANGE = 4.9
TRUCK_MPS = 15.0 / 3.6


class ScriptedTracker:
    """Returns whatever the test put in ``next`` (a detection, None, or an exception)."""

    def __init__(self) -> None:
        self.next: DeckDetection | Exception | None = None
        self.calls = 0
        self.resets = 0

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        self.calls += 1
        if isinstance(self.next, Exception):
            raise self.next
        return self.next

    def reset(self) -> None:
        self.resets += 1


def deck_detection(p_w: np.ndarray, yaw: float, pitch: float, deck_w: np.ndarray,
                   t_s: float) -> DeckDetection | None:
    g = GimbalAngles(0.0, pitch, 0.0)
    pose = camera_pose_world(p_w, 0.0, 0.0, yaw, g, B_T_C_M)
    ell = project_circle(CAM, pose, deck_w, 1.0)
    if ell is None:
        return None
    e = Ellipse((float(ell.center_px[0]), float(ell.center_px[1])),
                (float(ell.axes_px[0]), float(ell.axes_px[1])), float(ell.angle_deg))
    return DeckDetection(t_s, np.array(ell.center_px), np.array(ell.axes_px),
                         float(ell.angle_deg), 0.9, ellipse_features_px(e), g)


class Rig:
    def __init__(self, **overrides: object) -> None:
        self.cfg = MissionConfig(**overrides)  # type: ignore[arg-type]
        self.tracker = ScriptedTracker()
        self.mc = MissionController(self.cfg, CAM, B_T_C_M, self.tracker)
        self.t = 0.0
        self.p = np.array([0.0, 0.0, 5.0])
        self.v = np.zeros(3)
        self.yaw = 0.0
        self.pitch = math.pi / 2
        self.ranges = np.full(3, ROAD_RANGE)
        self.gps_error = np.zeros(3)  # reported minus true position (GPS wander, glitches)
        self.frames = 0
        self.frozen = False  # the camera repeats its last picture (under new stamps)
        self.yaw_report_error = 0.0  # reported minus true yaw (a compass step)
        self.history: list[tuple[MissionState, Command]] = []

    def tick(self, *, frame: bool = True, odom: bool = True, ranges: np.ndarray | None = None,
             deck_rel: np.ndarray | None = None, n: int = 1):
        out = None
        for _ in range(n):
            if deck_rel is not None:
                self.tracker.next = deck_detection(self.p, self.yaw, self.pitch,
                                                   self.p + deck_rel, self.t)
            elif not isinstance(self.tracker.next, Exception):
                self.tracker.next = None  # no deck in this frame
            o = (Odometry(self.t, self.p + self.gps_error, self.v.copy(), 0.0, 0.0,
                          self.yaw + self.yaw_report_error) if odom else None)
            if not self.frozen:
                self.frames += 1  # a new picture every frame (a real camera's noise)
            fr = CameraFrame(np.full((2, 2), self.frames % 251, np.uint8), self.t,
                             GimbalAngles(0.0, self.pitch, 0.0)) if frame else None
            r = self.ranges if ranges is None else ranges
            obs = Observation(self.t, o, np.asarray(r, float), self.t, fr,
                              GimbalAngles(0.0, self.pitch, 0.0))
            out = self.mc.update(obs)
            self.history.append((out[0], Command(out[1], out[2])))
            self.t += DT
        assert out is not None
        return out

    @property
    def state(self) -> MissionState:
        return self.mc.state

    def to_wait(self) -> None:
        self.tick()
        assert self.state is MissionState.WAIT_FOR_VEHICLE

    def to_catch_up(self) -> None:
        self.to_wait()
        self.tick(n=8)
        low = np.array([ROAD_RANGE - 1.5, ROAD_RANGE / math.cos(math.radians(30))] * 1 + [6.0])
        self.tick(ranges=low, n=3)
        assert self.state is MissionState.CATCH_UP

    def to_servo(self, deck_rel=(0.5, 0.0, -3.5)) -> None:
        self.to_catch_up()
        self.tick(deck_rel=np.array(deck_rel), n=2)
        assert self.state is MissionState.SERVO


def test_goto_hover_waits_for_position_and_settled_speed() -> None:
    rig = Rig(hover_point_w_m=(10.0, 0.0))
    _, v, g = rig.tick()
    assert rig.state is MissionState.GOTO_HOVER
    assert v.vx_mps == pytest.approx(6.0)  # cruise toward the point ahead
    assert g.pitch_rad == pytest.approx(math.pi / 2)
    rig.p = np.array([10.2, 0.1, 5.1])
    rig.v = np.array([1.0, 0.0, 0.0])  # still moving
    rig.tick()
    assert rig.state is MissionState.GOTO_HOVER
    rig.v = np.zeros(3)
    rig.tick()
    assert rig.state is MissionState.WAIT_FOR_VEHICLE


def test_no_odometry_means_hover_in_place() -> None:
    rig = Rig(hover_point_w_m=(10.0, 0.0))
    _, v, _ = rig.tick(odom=False)
    assert rig.state is MissionState.GOTO_HOVER
    assert v.as_array().tolist() == [0.0, 0.0, 0.0, 0.0]


def test_laser_trigger_starts_catch_up_and_records_first_detection() -> None:
    rig = Rig()
    rig.to_wait()
    rig.tick(n=8)
    low = np.array([ROAD_RANGE - 1.5, ROAD_RANGE, ROAD_RANGE])
    rig.tick(ranges=low, n=2)
    assert rig.state is MissionState.WAIT_FOR_VEHICLE
    t_fire = rig.t
    _, v, _ = rig.tick(ranges=low)
    assert rig.state is MissionState.CATCH_UP
    assert rig.mc.first_detection_t_s == pytest.approx(t_fire)
    assert rig.mc.tries == 1
    assert rig.mc.last_trigger is not None and rig.mc.last_trigger.laser_name == "down"
    # the deck is placed front_to_deck_m behind the laser hit: the UAV waits for it to come
    deck = rig.mc.estimator.position_w_m(t_fire)
    assert deck is not None and deck[0] == pytest.approx(-2.2)
    assert 0.0 <= v.vx_mps < TRUCK_MPS


def test_single_spike_does_not_trigger() -> None:
    rig = Rig()
    rig.to_wait()
    rig.tick(n=8)
    rig.tick(ranges=np.array([0.3, ROAD_RANGE, ROAD_RANGE]))
    rig.tick(ranges=np.array([np.nan, np.inf, -1.0]))
    rig.tick(n=10)
    assert rig.state is MissionState.WAIT_FOR_VEHICLE
    assert rig.mc.first_detection_t_s is None


def test_camera_trigger() -> None:
    rig = Rig(idle_detection_stride=1)
    rig.to_wait()
    rig.tick(deck_rel=np.array([0.0, 0.0, -3.5]))
    assert rig.state is MissionState.WAIT_FOR_VEHICLE
    rig.tick(deck_rel=np.array([0.1, 0.0, -3.5]))
    assert rig.state is MissionState.CATCH_UP


def test_waiting_runs_the_detector_on_every_third_frame_then_every_frame() -> None:
    rig = Rig(idle_detection_stride=3)
    rig.to_wait()
    calls0 = rig.tracker.calls
    rig.tick(n=9)
    assert rig.tracker.calls - calls0 == 3
    # Two consecutive *processed* detections fire the camera trigger (0.2 s at 10 Hz).
    for _ in range(6):
        rig.tick(deck_rel=np.array([0.0, 0.0, -3.5]))
        if rig.state is MissionState.CATCH_UP:
            break
    assert rig.state is MissionState.CATCH_UP
    calls1 = rig.tracker.calls
    rig.tick(n=4)
    assert rig.tracker.calls - calls1 == 4  # every frame once the landing has begun


def test_camera_trigger_can_be_disabled() -> None:
    rig = Rig(camera_trigger=False)
    rig.to_wait()
    rig.tick(deck_rel=np.array([0.0, 0.0, -3.5]), n=5)
    assert rig.state is MissionState.WAIT_FOR_VEHICLE


def test_time_switch_after_t_a() -> None:
    rig = Rig(switch_mode=SwitchMode.TIME, catch_up_time_s=1.0)
    rig.to_catch_up()
    rig.tick(n=29)  # no deck seen: still catching up before t_a
    assert rig.state is MissionState.CATCH_UP
    rig.tick(n=2)
    assert rig.state is MissionState.SERVO


def test_vision_switch_and_its_timeout() -> None:
    rig = Rig(switch_mode=SwitchMode.VISION, catch_up_timeout_s=2.0)
    rig.to_catch_up()
    rig.tick(n=20)
    assert rig.state is MissionState.CATCH_UP
    rig.tick(deck_rel=np.array([2.0, 0.0, -3.5]))
    assert rig.state is MissionState.CATCH_UP  # one detection is not enough
    rig.tick(deck_rel=np.array([2.0, 0.0, -3.5]))
    assert rig.state is MissionState.SERVO

    rig2 = Rig(switch_mode=SwitchMode.VISION, catch_up_timeout_s=2.0)
    rig2.to_catch_up()
    rig2.tick(n=58)
    assert rig2.state is MissionState.CATCH_UP
    rig2.tick(n=3)
    # aborted; already at the hover height, so the climb ends at once and the retry starts
    assert MissionState.ABORT in [st for st, _ in rig2.history]
    assert rig2.state is MissionState.GOTO_HOVER and rig2.mc.aborts == 1
    assert rig2.mc.abort_reasons == (AbortReason.CATCH_UP_TIMEOUT,)


def test_vision_switch_waits_until_the_deck_is_close() -> None:
    rig = Rig(switch_mode=SwitchMode.VISION, vision_switch_slope=1.0)
    rig.to_catch_up()
    deck_x = rig.p[0] + 8.0  # seen far ahead, driving at the prior speed
    gaps = []
    while rig.state is MissionState.CATCH_UP and len(gaps) < 120:
        deck_x += TRUCK_MPS * DT
        rig.p = rig.p + np.array([TRUCK_MPS + 3.0, 0.0, 0.0]) * DT  # closing at 3 m/s
        gaps.append(deck_x - rig.p[0])
        rig.tick(deck_rel=np.array([deck_x - rig.p[0], 0.0, -3.5]))
    assert rig.state is MissionState.SERVO
    assert 3.0 < gaps[-1] <= 0.3 + 1.0 * 3.5 + 0.2  # switched once within the cone


def test_servo_command_moves_toward_the_deck_with_feed_forward() -> None:
    rig = Rig()
    rig.to_servo()
    _, v, g = rig.tick(deck_rel=np.array([1.0, 0.3, -3.5]))
    assert rig.state is MissionState.SERVO
    assert v.vx_mps > TRUCK_MPS * 0.9  # feed-forward plus the correction toward the deck
    assert v.vy_mps > 0.0
    assert v.vz_mps < 0.0
    assert g.pitch_rad < math.pi / 2  # the gimbal looks ahead at the deck
    assert rig.mc.telemetry is not None and math.isfinite(rig.mc.telemetry.feature_error_norm)


def test_servo_holds_height_when_the_deck_is_far_to_the_side() -> None:
    rig = Rig(switch_mode=SwitchMode.TIME, catch_up_time_s=0.1)
    rig.to_catch_up()
    rig.tick(n=4)
    assert rig.state is MissionState.SERVO
    _, v, _ = rig.tick(deck_rel=np.array([6.0, 0.0, -3.5]), n=10)
    assert v.vz_mps == pytest.approx(0.0)  # outside the descent cone


def test_loss_high_aborts_after_timeout() -> None:
    rig = Rig(loss_timeout_s=1.0)
    rig.to_servo()
    _, v, _ = rig.tick(n=25)  # 0.83 s without the deck
    assert rig.state is MissionState.SERVO
    # while lost it keeps the vehicle's velocity at constant height, steering toward the
    # deck's predicted centre
    b = rig.mc.belief.estimate()
    assert b.deck_relative_w_m is not None
    gain = rig.cfg.blind_position_gain_per_s
    expected = rig.mc.estimator.velocity_w_mps + gain * b.deck_relative_w_m
    assert v.vx_mps == pytest.approx(expected[0], abs=0.2) and v.vz_mps == 0.0
    rig.tick(n=8)
    assert MissionState.ABORT in [st for st, _ in rig.history[-8:]]
    assert rig.mc.aborts == 1 and rig.mc.abort_reasons == (AbortReason.DECK_LOST,)


def _to_blind(rig: Rig) -> Command:
    rig.to_servo(deck_rel=(0.0, 0.0, -3.5))
    rig.p = np.array([rig.p[0], 0.0, 1.5 + 1.0])  # 1 m above the deck
    rig.ranges = np.array([0.9, 1.1, 1.1])
    rig.tick(deck_rel=np.array([0.0, 0.0, -1.0]), n=3)
    assert rig.state is MissionState.SERVO
    rig.tick(n=2)
    assert rig.state is MissionState.SERVO
    _, v, g = rig.tick(n=2)
    assert rig.state is MissionState.BLIND_FINAL
    return Command(v, g)


def test_loss_low_goes_blind_then_lidar_touchdown_then_landed() -> None:
    # the UAV and the deck hold still (no speed prior): the relative velocity is matched
    rig = Rig(low_loss_timeout_s=0.1, safe_height_m=1.5, use_speed_prior=False)
    v = _to_blind(rig).velocity
    assert v.vz_mps == pytest.approx(-1.0)
    # Keeps the deck's velocity, plus a correction toward the predicted deck centre.
    predicted = rig.mc.estimator.position_w_m(rig.t - DT)
    assert predicted is not None
    rel = predicted - rig.p[:2]
    gain = rig.mc.config.blind_position_gain_per_s
    assert v.vx_mps == pytest.approx(rig.mc.estimator.velocity_w_mps[0] + gain * rel[0], abs=0.05)
    assert v.vy_mps == pytest.approx(rig.mc.estimator.velocity_w_mps[1] + gain * rel[1], abs=0.05)
    rig.ranges = np.array([0.55, 0.6, 0.6])  # lidar landing height over the deck
    rig.p[2] = 1.5 + 0.65
    rig.tick()
    assert rig.state is MissionState.BLIND_FINAL  # one reading is not enough
    _, v, _ = rig.tick()
    assert rig.state is MissionState.TOUCHDOWN
    assert v.vz_mps == pytest.approx(-rig.cfg.touchdown_descent_mps) and not v.motors_off
    rig.v[2] = -1.5
    rig.tick(n=5)
    assert rig.state is MissionState.TOUCHDOWN  # still descending
    rig.v[2] = 0.0  # on the deck: the descent stalls
    rig.ranges = np.full(3, np.nan)  # below the lidar's minimum range
    rig.tick(n=5)
    assert rig.state is MissionState.LANDED
    _, v, _ = rig.tick(ranges=np.array([9.0, 9.0, 9.0]), odom=False)
    assert rig.state is MissionState.LANDED and v.motors_off
    assert v.as_array().tolist() == [0.0] * 4


def _slide(rig: Rig, v_xy_mps: object, ticks: int = 4, **tick: object) -> VelocityCommand:
    """Ramp the UAV's horizontal velocity to ``v_xy_mps`` over ``ticks`` ticks; the last command.

    Spread over ticks (at most 0.5 m/s a tick): a larger change within one odometry interval is
    no vehicle's acceleration, and the belief reads it as a step of the odometry's velocity
    bias. ``tick`` is passed to every :meth:`Rig.tick` (a scalar ``v_xy_mps`` is along x).
    """
    target = np.asarray(v_xy_mps, dtype=float).reshape(-1)
    if target.shape == (1,):
        target = np.array([target[0], 0.0])
    v0 = rig.v[:2].copy()
    v = None
    for k in range(1, ticks + 1):
        rig.v[:2] = v0 + (target - v0) * k / ticks
        _, v, _ = rig.tick(**tick)  # type: ignore[arg-type]
    assert v is not None
    return v


def test_blind_final_holds_height_until_the_relative_velocity_is_matched() -> None:
    # Deck and UAV still (no speed prior), then the UAV slides at 1.5 m/s: the deck centre
    # predicted at touchdown is over a metre away, so the blind final corrects at constant
    # height instead of descending ...
    rig = Rig(low_loss_timeout_s=0.1, safe_height_m=1.5, use_speed_prior=False)
    assert _to_blind(rig).velocity.vz_mps == pytest.approx(-1.0)
    v = _slide(rig, 1.5)
    assert rig.state is MissionState.BLIND_FINAL and v.vz_mps == 0.0
    # ... descends again once the relative velocity is matched ...
    v = _slide(rig, 0.0)
    assert rig.state is MissionState.BLIND_FINAL and v.vz_mps == pytest.approx(-1.0)
    # ... and climbs away if the deck centre drifts out of reach.
    _slide(rig, 1.5)
    rig.tick(n=int(0.6 / DT))
    assert MissionState.ABORT in [st for st, _ in rig.history[-int(0.6 / DT):]]
    assert rig.history[-1][1].velocity.vz_mps > 0.0


def _settle_low(rig: Rig, ticks: int = 20) -> None:
    """1 m above the centred deck, the lidar over it, for ``ticks`` frames: the rig moves the
    UAV by jumps, and the deck's estimate (latency-compensated, filtered) needs frames to
    follow one (what a real descent never asks)."""
    rig.p[2] = 1.5 + 1.0
    rig.v[:2] = rig.mc.estimator.velocity_w_mps
    rig.tick(deck_rel=np.array([0.0, 0.0, -1.0]), ranges=np.array([0.9, 1.1, 1.1]), n=ticks)


@pytest.mark.parametrize("down_m", [0.58, 0.5])
def test_touchdown_aborts_a_miss_only_while_the_climb_clears(down_m: float) -> None:
    """Sliding off in TOUCHDOWN: at 0.58 m (above contact_range_m + touchdown_abort_loss_m =
    0.55 m) it climbs (TOUCHDOWN_MISS); at 0.5 m a climb would still sink onto the deck, so
    TOUCHDOWN goes on, descending fast (and steering toward the deck's centre)."""
    # the rig drops the UAV 2.9 m in a tick: its deck estimate needs a few frames to follow,
    # and the entry check (test_touchdown_starts_only_over_the_deck) is opened wide here
    rig = Rig(commit_offset_m=5.0)
    ranges = np.array([down_m, 0.6, 0.6])
    rig.to_servo()
    _slide(rig, rig.mc.estimator.velocity_w_mps, ticks=10, deck_rel=np.array([0.5, 0.0, -3.5]))
    rig.p[2] = 1.5 + 0.6
    rig.v[:2] = rig.mc.estimator.velocity_w_mps
    rig.tick(deck_rel=np.array([0.0, 0.0, -0.6]), ranges=ranges, n=2)
    assert rig.state is MissionState.TOUCHDOWN
    # sliding sideways (+y) at 1.5 m/s: 0.56 m predicted at contact, beyond 0.45 m
    _slide(rig, rig.mc.estimator.velocity_w_mps + np.array([0.0, 1.5]), ticks=4, ranges=ranges)
    b = rig.mc.belief.estimate()
    assert predicted_touchdown_offset_m(
        b, rig.cfg.touchdown_descent_mps, rig.cfg.touchdown_response_s
    ) > rig.cfg.touchdown_max_offset_m
    _, v, _ = rig.tick(ranges=ranges)
    if down_m > rig.cfg.contact_range_m + rig.cfg.touchdown_abort_loss_m:
        assert rig.state is MissionState.ABORT
        assert rig.mc.abort_reasons == (AbortReason.TOUCHDOWN_MISS,)
        assert v.vz_mps == pytest.approx(rig.cfg.abort_climb_mps) and not v.motors_off
    else:
        assert rig.state is MissionState.TOUCHDOWN and rig.mc.abort_reasons == ()
        assert v.vz_mps == pytest.approx(-rig.cfg.touchdown_descent_mps, abs=0.3)
        assert not v.motors_off


def test_lidar_landing_height_from_servo_directly() -> None:
    rig = Rig()
    rig.to_servo()
    _settle_low(rig)
    assert rig.state is MissionState.SERVO
    rig.p[2] = 1.5 + 0.6
    rig.tick(deck_rel=np.array([0.0, 0.0, -0.6]), ranges=np.array([0.5, 0.6, 0.6]), n=2)
    assert rig.state is MissionState.TOUCHDOWN


def test_single_spurious_lidar_return_does_not_start_touchdown() -> None:
    rig = Rig()
    rig.to_servo()
    for k in range(6):  # a spurious short return every other reading, high above the deck
        r = np.array([0.5 if k % 2 == 0 else 3.4, 5.0, 5.0])
        rig.tick(deck_rel=np.array([0.0, 0.0, -3.5]), ranges=r)
        assert rig.state is MissionState.SERVO


def test_ground_below_is_not_landing_height() -> None:
    # a low UAV over the road (the lidar sees the ground, not the deck) never starts TOUCHDOWN
    rig = Rig()
    rig.to_servo()
    rig.p[2] = 0.55
    rig.tick(deck_rel=np.array([0.0, 0.0, 1.0]), ranges=np.array([0.45, 0.5, 0.5]), n=3)
    assert rig.state is not MissionState.TOUCHDOWN


def test_blind_final_aborts_when_the_predicted_deck_runs_away() -> None:
    # The deck holds still while the UAV slides away at 2 m/s: the predicted offset grows past
    # blind_final_max_offset_m and the blind final climbs away.
    rig = Rig(blind_final_duration_s=5.0, blind_final_max_offset_m=0.6, commit_grace_s=5.0,
              use_speed_prior=False)
    rig.to_servo(deck_rel=(0.0, 0.0, -3.5))
    rig.p[2] = 1.5 + 1.0
    rig.tracker.next = None
    rig.tick(n=5)
    assert rig.state is MissionState.BLIND_FINAL
    _slide(rig, 2.0)
    for _ in range(60):
        rig.tick()
        if rig.state is not MissionState.BLIND_FINAL:
            break
    assert rig.state is MissionState.ABORT
    b = rig.mc.belief.estimate()
    assert b.deck_relative_w_m is not None and np.hypot(*b.deck_relative_w_m) > 0.6


def test_blind_final_timeout_aborts() -> None:
    rig = Rig(blind_final_duration_s=0.5, blind_final_max_offset_m=100.0, use_speed_prior=False)
    rig.to_servo(deck_rel=(0.0, 0.0, -3.5))
    rig.p[2] = 1.5 + 1.0
    rig.tracker.next = None
    rig.tick(n=5)
    assert rig.state is MissionState.BLIND_FINAL
    rig.tick(n=12)
    assert rig.state is MissionState.BLIND_FINAL
    rig.tick(n=4)
    assert MissionState.ABORT in [st for st, _ in rig.history[-4:]]
    assert rig.mc.abort_reasons == (AbortReason.BLIND_TIMEOUT,)


def test_abort_climbs_then_retries_until_exhausted() -> None:
    rig = Rig(max_retries=1, loss_timeout_s=0.5, abort_follow_deck=False)
    rig.to_servo()
    rig.p[2] = 3.0  # 1.5 m above the deck: a high loss
    rig.tracker.next = None
    rig.tick(n=20)
    assert rig.state is MissionState.ABORT
    _, v, g = rig.tick()
    assert v.vz_mps == pytest.approx(2.0) and g.pitch_rad == pytest.approx(math.pi / 2)
    rig.p = np.array([rig.p[0], 0.0, 4.6])
    rig.tick()
    assert rig.state is MissionState.GOTO_HOVER  # retry 1
    rig.p = np.array([0.0, 0.0, 5.0])
    rig.to_servo()
    assert rig.mc.tries == 2
    rig.p[2] = 3.0
    rig.tracker.next = None
    rig.tick(n=20)
    assert rig.state is MissionState.ABORT
    rig.p[2] = 5.0
    rig.tick()
    assert rig.state is MissionState.FAILED  # retries exhausted
    assert rig.mc.aborts == 2
    # FAILED is terminal: triggers are ignored, the UAV returns to the hover point
    rig.p = np.array([5.0, 0.0, 5.0])
    _, v, _ = rig.tick(ranges=np.array([1.0, 1.0, 1.0]), deck_rel=np.array([0.0, 0, -3.5]), n=5)
    assert rig.state is MissionState.FAILED
    assert v.vx_mps < 0.0


def test_tracker_exception_is_a_missed_frame() -> None:
    rig = Rig()
    rig.to_wait()
    rig.tracker.next = RuntimeError("detector crashed")
    _, v, _ = rig.tick(n=3)
    assert rig.state is MissionState.WAIT_FOR_VEHICLE
    assert np.all(np.isfinite(v.as_array()))


def test_time_going_backwards_does_not_advance_timers() -> None:
    rig = Rig(switch_mode=SwitchMode.TIME, catch_up_time_s=1.0)
    rig.to_catch_up()
    clock = rig.mc.clock_s
    rig.t -= 5.0  # the clock jumps back
    rig.tick(n=10)
    assert rig.mc.clock_s == pytest.approx(clock + 9 * DT)
    assert rig.state is MissionState.CATCH_UP


def test_pilot_wraps_the_controller_as_a_sim_controller() -> None:
    rig = Rig()
    pilot = MissionPilot(rig.mc)
    obs = Observation(0.0, Odometry(0.0, np.array([0.0, 0.0, 5.0]), np.zeros(3), 0, 0, 0))
    cmd = pilot.update(obs)
    assert isinstance(cmd, Command)
    assert rig.mc.state is MissionState.WAIT_FOR_VEHICLE
    pilot.reset()
    assert rig.mc.state is MissionState.GOTO_HOVER and rig.tracker.resets == 2


def test_construction_checks() -> None:
    with pytest.raises(TypeError, match="tracker"):
        MissionController(MissionConfig(), CAM, B_T_C_M, object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="landing pose"):
        MissionController(MissionConfig(landing_gimbal_pitch_rad=0.0), CAM, B_T_C_M,
                          ScriptedTracker())
    with pytest.raises(ValueError, match="b_t_c_m"):
        MissionController(MissionConfig(), CAM, [0.0, 0.0], ScriptedTracker())


def test_telemetry_record_is_flat_and_numeric() -> None:
    rig = Rig()
    rig.to_servo()
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]))
    tm = rig.mc.telemetry
    assert tm is not None
    rec = tm.as_record()
    assert rec["mission_state"] == "servo" and rec["mission_source"] == "ibvs"
    assert rec["mission_detected"] is True and rec["mission_tries"] == 1
    assert rec["mission_height_above_deck_m"] == pytest.approx(3.5)
    assert all(k.startswith("mission_") for k in rec)
    assert math.isfinite(float(rec["mission_feature_error_norm"]))


def test_height_bias_of_odometry_is_removed_with_the_lidar_over_the_road() -> None:
    # Odometry says 5.0 m; the down lidar (0.10 m below the body) reads 4.1 m to the road, so
    # the body is really 4.2 m up: the 0.8 m bias is learnt while waiting and removed after.
    rig = Rig()
    rig.ranges = np.array([4.1, 4.1 / math.cos(math.radians(30)), 4.1 / math.cos(math.radians(30))])
    rig.to_wait()
    rig.tick(n=40)
    tel = rig.mc.telemetry
    assert tel is not None
    # Not over the deck: the height above the deck plane comes from the corrected odometry.
    assert tel.height_above_deck_m == pytest.approx(4.2 - 1.5, abs=1e-6)
    assert rig.mc.belief.altitude_bias_m == pytest.approx(0.8, abs=1e-6)
    # A passing vehicle (a sudden 2.6 m shorter range) does not move the estimate.
    rig.tick(ranges=np.array([1.5, 6.0, 6.0]), n=2)
    assert rig.mc.belief.altitude_bias_m == pytest.approx(0.8, abs=1e-6)


@pytest.mark.parametrize("jump", [False, True])
def test_gps_wander_or_jump_does_not_move_the_deck_track(jump: bool) -> None:
    # The deck is measured relative to the UAV: its track lives in the frame of the integrated
    # odometry velocity, so a GPS position drifting at 0.3 m/s (or jumping by 3 m) while the
    # UAV and the deck hold still gives neither a deck velocity nor a relative-position error.
    rig = Rig(use_speed_prior=False)
    rel = np.array([0.5, 0.2, -3.5])
    rig.to_servo(deck_rel=tuple(rel))
    for k in range(60):
        if jump:
            rig.gps_error = np.array([3.0, -2.0, 0.0]) if k >= 30 else np.zeros(3)
        else:
            rig.gps_error = np.array([0.3, -0.2, 0.0]) * (k * DT)
        rig.tick(deck_rel=rel)
    assert rig.state is MissionState.SERVO
    assert np.hypot(*rig.mc.estimator.velocity_w_mps) < 0.05
    b = rig.mc.belief.estimate()
    assert b.deck_relative_w_m is not None
    np.testing.assert_allclose(b.deck_relative_w_m, rel[:2], atol=0.03)


def test_a_frozen_camera_is_a_lost_deck_not_a_fresh_detection() -> None:
    # The camera repeats its last picture under new time stamps (and a detector would find the
    # same stale deck in it): the mission does not run the detector on it, the deck counts as
    # lost, and high above the deck the loss ends in an abort.
    rig = Rig(loss_timeout_s=1.0, abort_follow_deck=False)
    rig.to_servo()
    calls = rig.tracker.calls
    rig.frozen = True
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]), n=20)
    assert rig.tracker.calls == calls  # no detector run on a repeated picture
    assert rig.mc.telemetry is not None and not rig.mc.telemetry.detected
    assert rig.mc.belief.frozen_frames == 20
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]), n=15)
    assert MissionState.ABORT in [st for st, _ in rig.history[-15:]]
    # pictures change again: detections count again
    rig.frozen = False
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]), n=3)  # (back over the road: every 3rd frame)
    assert rig.tracker.calls == calls + 1


def test_repeated_or_backward_frame_stamps_are_not_new_pictures() -> None:
    rig = Rig()
    rig.to_servo()
    calls = rig.tracker.calls
    rig.t -= 5 * DT  # the camera's clock (and the observation's) jump back
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]), n=3)
    assert rig.tracker.calls == calls


def test_laser_spikes_high_above_the_deck_do_not_start_touchdown() -> None:
    # 1.7 m above the deck the down laser reads 0.48 m twice in a row (spikes): the odometry's
    # height above the deck contradicts them, so TOUCHDOWN does not start ...
    # (the rig's deck stands still: no 15 km/h prior, whose error the deck filter would still
    # be shedding when the close-range detections, weighted at a fifth of the sigma, arrive)
    rig = Rig(use_speed_prior=False)
    rig.to_servo()
    rig.p[2] = 1.5 + 1.7
    spike = np.array([0.48, 1.9, 1.9])
    rig.tick(deck_rel=np.array([0.0, 0.0, -1.7]), ranges=spike, n=4)
    assert rig.state is MissionState.SERVO
    # ... while readings that agree with it do
    rig.p[2] = 1.5 + 0.55
    rig.tick(deck_rel=np.array([0.0, 0.0, -0.55]), ranges=np.array([0.5, 0.7, 0.7]), n=2)
    assert rig.state is MissionState.TOUCHDOWN


def test_a_laser_stuck_at_contact_range_is_no_contact_while_descending() -> None:
    rig = Rig()
    rig.to_servo()
    _settle_low(rig)
    rig.p[2] = 1.5 + 0.6
    rig.tick(deck_rel=np.array([0.0, 0.0, -0.6]), ranges=np.array([0.5, 0.6, 0.6]), n=2)
    assert rig.state is MissionState.TOUCHDOWN
    rig.v[2] = -1.5  # still descending fast, the laser stuck at 0.1 m
    _, v, _ = rig.tick(ranges=np.array([0.1, 0.6, 0.6]), n=3)
    assert rig.state is MissionState.TOUCHDOWN and not v.motors_off
    rig.v[2] = 0.0  # now the feet are down
    _, v, _ = rig.tick(ranges=np.array([0.1, 0.6, 0.6]), n=2)
    assert rig.state is MissionState.LANDED and v.motors_off


def test_no_blind_descent_without_odometry_and_the_abort_still_climbs() -> None:
    rig = Rig(low_loss_timeout_s=0.1, safe_height_m=1.5, loss_timeout_s=1.0,
              use_speed_prior=False)
    rig.to_servo(deck_rel=(0.0, 0.0, -3.5))
    rig.p[2] = 1.5 + 1.0
    rig.ranges = np.array([0.9, 1.1, 1.1])
    rig.tick(deck_rel=np.array([0.0, 0.0, -1.0]), n=3)
    assert rig.state is MissionState.SERVO
    # the deck leaves the view and the odometry drops out: no blind final (no prediction) ...
    _, v, _ = rig.tick(odom=False, n=10)
    assert rig.state is MissionState.SERVO and v.vz_mps == 0.0
    # ... the loss ends in an abort, which climbs without odometry, for the climb's time
    rig.tick(odom=False, n=25)
    assert MissionState.ABORT in [st for st, _ in rig.history[-25:]]
    assert rig.history[-1][1].velocity.vz_mps == pytest.approx(rig.cfg.abort_climb_mps)
    rig.tick(odom=False, n=int(3.5 / rig.cfg.abort_climb_mps / DT))
    assert rig.state is MissionState.GOTO_HOVER
    assert rig.history[-1][1].velocity.as_array().tolist() == [0.0] * 4  # hover in place


def test_a_compass_step_is_absorbed_not_flown() -> None:
    # The reported yaw steps by -12 deg between two odometry messages (no vehicle turns that
    # fast): the mission keeps its heading continuous, so its commands in H are those of the
    # same flight without the step.
    def fly(step_rad: float) -> tuple[list[np.ndarray], float]:
        rig = Rig()
        rig.to_servo()
        rel = np.array([0.5, 0.2, -3.5])
        rig.tick(deck_rel=rel, n=3)
        rig.yaw_report_error = step_rad
        out = [rig.tick(deck_rel=rel)[1].as_array() for _ in range(5)]
        return out, rig.mc.belief.yaw_step_rad

    plain, _ = fly(0.0)
    stepped, absorbed = fly(math.radians(-12.0))
    assert absorbed == pytest.approx(math.radians(-12.0))
    np.testing.assert_allclose(stepped, plain, atol=1e-9)


def test_gimbal_turns_to_the_predicted_deck_when_lost_before_the_abort() -> None:
    """Lost in SERVO: for ``gimbal_reacquire_s`` the gimbal keeps tracking the last centre (its
    row held, or propagated to each tick by the latency compensator), then it looks where the
    deck is predicted (ahead: it drives on while the UAV stands), before the
    ``loss_timeout_s`` abort."""
    # the deck predicted 0.5 + 4.2 m/s x 0.8 s ahead and 3.4 m below the camera: 42 deg down
    expected = math.atan2(3.5 + B_T_C_M[2], 0.5 + TRUCK_MPS * 0.8 - B_T_C_M[0])
    for reacquire_s, compensate in ((0.4, False), (0.4, True), (1.0, False)):
        rig = Rig(gimbal_reacquire_s=reacquire_s, compensate_latency=compensate)
        rig.to_servo(deck_rel=(0.5, 0.0, -3.5))
        _, _, g_track = rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]))
        lost = [rig.tick()[2].pitch_rad for _ in range(int(0.8 / DT))]
        assert rig.state is MissionState.SERVO
        n_hold = min(int(reacquire_s / DT) - 1, len(lost))
        if not compensate:
            assert lost[:n_hold] == [g_track.pitch_rad] * n_hold
        if reacquire_s < 0.8:
            assert lost[-1] < g_track.pitch_rad - 0.2
            assert lost[-1] == pytest.approx(expected, abs=math.radians(3.0))
        else:  # reacquiring only after the abort: the row is held until then
            assert lost[-1] == g_track.pitch_rad


def test_low_over_the_deck_a_detection_off_the_track_is_another_object() -> None:
    # Issue 12 (distractor_deck): below the safe height, a deck-like circle 0.9 m beside the
    # tracked deck (far outside the track's innovation gate) is neither servoed on nor fused;
    # the tracked deck is accepted again right after. High above the deck the same detection is
    # left to the estimator (not rejected by the belief).
    rig = Rig()
    rig.to_servo()
    rig.p = np.array([rig.p[0], rig.p[1], 2.5])  # 1.0 m above the deck plane (z 1.5 m)
    deck = np.array([0.2, 0.0, -1.0])
    rig.tick(deck_rel=deck, n=10)
    assert rig.mc.belief.estimator.n_updates >= 5
    n = rig.mc.belief.estimator.n_updates
    rig.tick(deck_rel=deck + np.array([0.0, 0.9, 0.0]))
    assert rig.mc.telemetry is not None and not rig.mc.telemetry.detected
    assert rig.mc.belief.inconsistent_detections == 1
    assert rig.mc.belief.estimator.n_updates == n
    rig.tick(deck_rel=deck)
    assert rig.mc.telemetry.detected
    assert rig.mc.belief.estimator.n_updates == n + 1


def test_an_odometry_velocity_bias_step_moves_the_deck_velocity_with_it() -> None:
    # Issue 12 (odom_velocity_bias): the deck is tracked in the frame of the integrated
    # odometry velocity; when that velocity's bias steps by 0.9 m/s (no vehicle accelerates by
    # 27 m/s^2), the deck's estimated velocity steps with it, so the relative velocity the
    # blind final predicts with is unchanged.
    rig = Rig()
    rig.to_servo()
    rig.tick(deck_rel=np.array([0.5, 0.0, -3.5]), n=10)
    b0 = rig.mc.belief.estimate()
    assert b0.deck_relative_velocity_w_mps is not None
    rig.v = rig.v + np.array([0.9, 0.0, 0.0])  # the reported velocity only (a bias step)
    rig.tick(frame=False)
    b1 = rig.mc.belief.estimate()
    assert b1.deck_relative_velocity_w_mps is not None
    np.testing.assert_allclose(b1.deck_velocity_w_mps - b0.deck_velocity_w_mps, [0.9, 0.0],
                               atol=1e-9)
    np.testing.assert_allclose(b1.deck_relative_velocity_w_mps,
                               b0.deck_relative_velocity_w_mps, atol=1e-9)


def test_no_deck_fusion_while_the_odometry_is_stale() -> None:
    # Issue 12 (odom_dropout): detections arriving while the odometry has stopped (its last
    # message repeated) are not fused into the deck track (the UAV's pose at their exposure
    # is unknown); after the gap the first detection re-anchors the deck's position.
    rig = Rig()
    rig.to_servo()
    deck = np.array([0.5, 0.0, -3.5])
    rig.tick(deck_rel=deck, n=10)
    n = rig.mc.belief.estimator.n_updates
    stale = Odometry(rig.t - 0.5 * DT, rig.p.copy(), rig.v.copy(), 0.0, 0.0, rig.yaw)
    for _ in range(6):  # 0.2 s of frames with the same old odometry message
        rig.tracker.next = deck_detection(rig.p, rig.yaw, rig.pitch, rig.p + deck, rig.t)
        fr = CameraFrame(np.full((2, 2), (rig.frames + 1) % 251, np.uint8), rig.t,
                         GimbalAngles(0.0, rig.pitch, 0.0))
        rig.frames += 1
        rig.mc.update(Observation(rig.t, stale, rig.ranges.copy(), rig.t, fr,
                                  GimbalAngles(0.0, rig.pitch, 0.0)))
        rig.t += DT
    # frames 0.5, 1.5, 2.5 DT after the odometry are fused (at most 0.1 s), the 3 later not
    assert rig.mc.belief.estimator.n_updates == n + 3
    rig.tick(deck_rel=deck)  # odometry back after a 0.22 s gap: re-anchored, not an update
    assert rig.mc.belief.estimator.n_updates == n + 3
    rig.tick(deck_rel=deck)
    assert rig.mc.belief.estimator.n_updates == n + 4


def test_a_diverging_deck_track_aborts_high_up_instead_of_being_chased() -> None:
    """High over the deck, detections that jump 3 m off the track's prediction (beyond the
    path fit's 2 m gate) four times in a row mean a diverged track: abort and retry."""
    rig = Rig()
    rig.to_servo(deck_rel=(0.5, 0.0, -3.5))
    deck = rig.p + np.array([0.5, 0.0, -3.5])
    for _ in range(10):  # a consistent track: the deck drives on, the UAV follows
        deck = deck + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.p = rig.p + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.v = np.array([TRUCK_MPS, 0.0, 0.0])
        rig.tick(deck_rel=deck - rig.p)
    assert rig.state is MissionState.SERVO
    assert not rig.mc.belief.path.diverged
    states = []
    for _ in range(6):  # the detector now reports something 3 m to the side
        deck = deck + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.p = rig.p + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.tick(deck_rel=deck - rig.p + np.array([0.0, 3.0, 0.0]))
        states.append(rig.state)
    assert states[:3] == [MissionState.SERVO] * 3  # three misses are not yet a divergence
    assert MissionState.ABORT in states[3:]
    assert rig.mc.abort_reasons == (AbortReason.TRACK_DIVERGED,)


def _drive(rig: Rig, deck: np.ndarray, ticks: int, seen: bool = True) -> np.ndarray:
    """The deck and the UAV move along x at the truck's speed; the deck seen or not."""
    for _ in range(ticks):
        deck = deck + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.p = rig.p + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.v = np.array([TRUCK_MPS, 0.0, 0.0])
        rig.tick(deck_rel=deck - rig.p if seen else None)
    return deck


def test_an_abort_on_an_endless_road_climbs_with_the_deck_and_retries_on_it() -> None:
    rig = Rig(abort_follow_deck=True, loss_timeout_s=0.5)
    rig.to_servo(deck_rel=(0.5, 0.0, -3.5))
    deck = _drive(rig, rig.p + np.array([0.5, 0.0, -3.5]), 15)
    rig.p[2] = 3.5  # 2 m above the deck: a high loss
    deck = _drive(rig, deck, 20, seen=False)
    assert rig.state is MissionState.ABORT and rig.mc.modes.following
    assert rig.mc.abort_reasons == (AbortReason.DECK_LOST,)
    _, v, g = rig.tick()
    # climbing at the abort's rate while keeping the deck's pace (not stopping in place), the
    # gimbal turned toward the predicted deck (ahead and below: pitched down less than 90 deg)
    up = rig.cfg.vertical_gain_per_s * (rig.cfg.hover_height_m - rig.p[2])
    assert v.vz_mps == pytest.approx(min(rig.cfg.abort_climb_mps, up)) and v.vz_mps > 1.0
    assert v.vx_mps == pytest.approx(TRUCK_MPS, abs=1.0) and abs(v.vy_mps) < 0.5
    assert 0.3 < g.pitch_rad < math.pi / 2
    rig.p[2] = rig.cfg.hover_height_m
    rig.pitch = g.pitch_rad
    deck = _drive(rig, deck, 1)
    assert rig.state is MissionState.ABORT  # one detection is not a re-acquisition
    _drive(rig, deck, 2)
    assert rig.state is MissionState.SERVO and rig.mc.tries == 2


def test_an_abort_for_a_diverged_track_does_not_follow_it() -> None:
    rig = Rig(abort_follow_deck=True)
    rig.to_servo(deck_rel=(0.5, 0.0, -3.5))
    deck = _drive(rig, rig.p + np.array([0.5, 0.0, -3.5]), 10)
    for _ in range(6):  # detections 3 m off the track: a diverged track
        deck = deck + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.p = rig.p + np.array([TRUCK_MPS * DT, 0.0, 0.0])
        rig.tick(deck_rel=deck - rig.p + np.array([0.0, 3.0, 0.0]))
    assert rig.mc.abort_reasons == (AbortReason.TRACK_DIVERGED,)
    # the plain abort (climb in place; at the hover height already, back to the hover point)
    aborting = [c for st, c in rig.history if st is MissionState.ABORT]
    assert aborting and all(c.velocity.vx_mps == 0.0 for c in aborting)
    assert rig.state is MissionState.GOTO_HOVER and not rig.mc.modes.following


def test_without_abort_follow_an_abort_climbs_in_place() -> None:
    rig = Rig(loss_timeout_s=0.5, abort_follow_deck=False)
    rig.to_servo(deck_rel=(0.5, 0.0, -3.5))
    deck = _drive(rig, rig.p + np.array([0.5, 0.0, -3.5]), 15)
    rig.p[2] = 3.5
    _drive(rig, deck, 20, seen=False)
    assert rig.state is MissionState.ABORT and not rig.mc.modes.following
    _, v, _ = rig.tick()
    assert v.vx_mps == pytest.approx(0.0, abs=1e-9)


def test_the_far_tracks_deck_is_awaited_until_detections_measure_its_speed() -> None:
    from deckland.control.guidance import DECK_SPEED_MEASURED_UPDATES

    # the first detection replaces only the far track's position; the gimbal keeps looking up
    # the road (and the catch-up stays under the unseen cap) until the speed is measured
    rig = Rig(approach_detection=True)
    belief = rig.mc.belief
    assert belief.awaiting_first_deck()
    assert belief.estimator.seed_state([-30.0, 0.0], [18.0, 0.0], 0.0, 1.5, 2.0)
    assert belief.awaiting_first_deck()
    for k in range(1, DECK_SPEED_MEASURED_UPDATES + 1):
        t = 0.1 * k
        assert belief.estimator.update([-30.0 + 14.0 * t, 0.0], t)
        assert belief.awaiting_first_deck() is (k < DECK_SPEED_MEASURED_UPDATES)
    assert not Rig().mc.belief.awaiting_first_deck()  # no road watch: nothing awaited


def test_no_touchdown_while_the_landing_would_cross_a_curve_entry() -> None:
    """With a road map whose arc begins 3.5 m ahead of the deck, the lidar's landing height
    does not start TOUCHDOWN (the landing would cross the curve's entry): SERVO climbs back
    toward the safe height instead; the same rig on a straight map touches down."""
    straight = [(float(x), 0.0) for x in np.arange(-40.0, 4.0, 1.0)]
    th = np.linspace(0.0, 0.5 * math.pi, 29)
    arc = [(4.0 + 18.0 * math.sin(a), 18.0 - 18.0 * math.cos(a)) for a in th]
    for road, touches in ((tuple(straight + arc), False),
                          (tuple(straight + [(float(x), 0.0) for x in range(4, 60)]), True)):
        # (the rig's UAV and deck do not move: the entry check on the predicted offset is
        # opened wide, test_touchdown_starts_only_over_the_deck tests it)
        rig = Rig(road_map_w_m=road, road_map_closed=False, commit_offset_m=5.0)
        rig.to_servo()
        rig.p[2] = 1.5 + 0.6
        _, v, _ = rig.tick(deck_rel=np.array([0.0, 0.0, -0.6]),
                           ranges=np.array([0.5, 0.6, 0.6]), n=2)
        assert (rig.state is MissionState.TOUCHDOWN) is touches
        b = rig.mc.belief.estimate()
        if touches:
            assert b.landing_curve_change_per_m < 1e-3
        else:
            assert rig.state is MissionState.SERVO
            assert b.landing_curve_change_per_m == pytest.approx(1.0 / 18.0, rel=0.02)
            assert 0.0 < v.vz_mps <= 0.5 + 1e-9


def test_touchdown_starts_only_over_the_deck() -> None:
    """At the lidar's landing height the fast descent starts only with the deck centre
    predicted within commit_offset_m at contact. Here the deck appeared 0.5 m off in the last
    frames (the filter sees it slide away): predicted 0.45-0.85 m off. Beyond
    touchdown_max_offset_m (0.45) it climbs (TOUCHDOWN_MISS, as TOUCHDOWN would); with that
    bound opened, SERVO holds correcting; with the entry bound opened, TOUCHDOWN starts."""
    for overrides, want in (({}, MissionState.ABORT),
                            ({"touchdown_max_offset_m": 2.0}, MissionState.SERVO),
                            ({"commit_offset_m": 2.0, "touchdown_max_offset_m": 2.0},
                             MissionState.TOUCHDOWN)):
        rig = Rig(**overrides)
        rig.to_servo()
        _slide(rig, rig.mc.estimator.velocity_w_mps, ticks=10,
               deck_rel=np.array([0.5, 0.0, -3.5]))
        rig.p[2] = 1.5 + 0.6
        rig.v[:2] = rig.mc.estimator.velocity_w_mps
        rig.tick(deck_rel=np.array([0.0, 0.0, -0.6]), ranges=np.array([0.5, 0.6, 0.6]), n=4)
        b = rig.mc.belief.estimate()
        assert 0.45 < predicted_touchdown_offset_m(b, rig.cfg.touchdown_descent_mps) < 2.0
        states = [st for st, _ in rig.history[-3:]]
        assert want in states, (overrides, states)
        if want is MissionState.ABORT:
            assert rig.mc.abort_reasons == (AbortReason.TOUCHDOWN_MISS,)
        if want is MissionState.SERVO:
            assert set(states) == {MissionState.SERVO}



def test_touchdown_does_not_start_on_a_closing_speed_alone() -> None:
    """At the landing height 0.5 m from the deck's centre, closing on it at 1 m/s: the centre
    is predicted within commit_offset_m (0.3) at contact, but it is beyond
    touchdown_max_offset_m (0.45) now, and a curve or a gust may take the closing speed away
    during the fast descent: SERVO holds correcting. With that bound at 0.6 m TOUCHDOWN starts
    (the entry rule before: the prediction alone)."""
    ranges = np.array([0.5, 0.6, 0.6])
    for overrides, want in (({}, MissionState.SERVO),
                            ({"touchdown_max_offset_m": 0.6}, MissionState.TOUCHDOWN)):
        rig = Rig(**overrides)
        rig.to_servo()
        v_deck = rig.mc.estimator.velocity_w_mps.copy()
        _slide(rig, v_deck, ticks=10, deck_rel=np.array([0.7, 0.0, -3.5]))
        rig.p[2] = 1.5 + 0.6
        deck_w = rig.p + np.array([0.7, 0.0, -0.6])
        rig.v[:2] = v_deck + np.array([1.0, 0.0])
        for _ in range(6):  # both move: the deck at its speed, the UAV 1 m/s faster
            rig.tick(deck_rel=deck_w - rig.p, ranges=ranges)
            rig.p[:2] += rig.v[:2] * DT
            deck_w[:2] += v_deck * DT
        b = rig.mc.belief.estimate()
        assert b.deck_offset_m == pytest.approx(0.5, abs=0.03)
        pto = predicted_touchdown_offset_m(b, rig.cfg.touchdown_descent_mps,
                                           rig.cfg.touchdown_response_s)
        assert pto <= rig.cfg.commit_offset_m
        states = {st for st, _ in rig.history[-3:]}
        assert want in states, (overrides, states)
        if want is MissionState.SERVO:
            assert states == {MissionState.SERVO}


def _fly(rig: Rig, vx_mps: float, ticks: int, **tick: object) -> None:
    """``ticks`` ticks at ``vx_mps`` along x, the UAV moving with it (the deck's truth holds)."""
    for _ in range(ticks):
        rig.v[0] = vx_mps
        rig.tick(**tick)  # type: ignore[arg-type]
        rig.p[:2] += rig.v[:2] * DT


def test_blind_touchdown_does_not_start_on_a_closing_speed_alone() -> None:
    """As from SERVO: the blind final reaching the landing height 0.5 m from the deck's
    dead-reckoned centre, closing on it at 1 m/s (predicted within commit_offset_m at
    contact): beyond touchdown_max_offset_m now, it climbs (BLIND_OFF_DECK) instead of starting
    the fast descent (stress seed 16 trial 49: TOUCHDOWN began blind 0.79 m off the centre, the
    dead reckoning saying 0.5 m, and the UAV sank onto the deck's edge). With that bound at
    0.6 m TOUCHDOWN starts (the rule before)."""
    for overrides, want in (({}, MissionState.ABORT),
                            ({"touchdown_max_offset_m": 0.6}, MissionState.TOUCHDOWN)):
        rig = Rig(low_loss_timeout_s=0.1, safe_height_m=1.5, use_speed_prior=False,
                  commit_grace_s=5.0, blind_final_max_offset_m=2.0, blind_final_duration_s=5.0,
                  **overrides)
        _to_blind(rig)
        deck_w = rig.p.copy()  # the deck holds still, under the UAV when it was lost

        # blind, the UAV drifts 0.6 m off the deck, then closes on it at 1 m/s
        for vx, ticks in ((-0.5, 1), (-1.0, 17), (-0.5, 1), (0.0, 1), (0.5, 1), (1.0, 1)):
            _fly(rig, vx, ticks)
        assert rig.state is MissionState.BLIND_FINAL
        rig.p[2] = 1.5 + 0.6
        for _ in range(6):
            _fly(rig, 1.0, 1, ranges=np.array([0.5, 0.6, 0.6]))
            if rig.state is not MissionState.BLIND_FINAL:
                break
        assert rig.state is want, (overrides, rig.history[-6:])
        b = rig.mc.belief.estimate()
        assert b.deck_offset_m == pytest.approx(float(np.hypot(*(deck_w - rig.p)[:2])), abs=0.05)
        assert 0.45 < b.deck_offset_m < 0.6
        pto = predicted_touchdown_offset_m(b, rig.cfg.touchdown_descent_mps,
                                           rig.cfg.touchdown_response_s)
        assert pto <= rig.cfg.commit_offset_m
        if want is MissionState.ABORT:
            assert rig.mc.abort_reasons == (AbortReason.BLIND_OFF_DECK,)


@pytest.mark.parametrize("ring", [True, False])
def test_off_the_deck_the_rings_size_corrects_the_gps_height(ring: bool) -> None:
    """The GPS height 0.4 m high and the lidar off the deck (on the road): the ring's apparent
    size gives the height above the deck (3.5 m) and scales the measured offset; without it
    the odometry's 3.9 m does, 11 % too long."""
    rig = Rig(ring_size_height=ring, use_speed_prior=False)
    rig.gps_error = np.array([0.0, 0.0, 0.4])
    rig.to_servo(deck_rel=(0.6, 0.0, -3.5))
    rig.tick(deck_rel=np.array([0.6, 0.0, -3.5]), n=10)
    b = rig.mc.belief.estimate()
    assert not b.lidar_over_deck
    want_h = 3.5 if ring else 3.9
    assert b.height_above_deck_m == pytest.approx(want_h, abs=0.03)
    assert b.deck_relative_w_m is not None
    # the camera sits 0.10 m ahead of the body: the measured offset from it scales with
    # the height used (0.5 m at 3.5 m; 0.5 x 3.9 / 3.5 at 3.9 m), plus that 0.10 m
    want_x = 0.6 if ring else 0.1 + 0.5 * 3.9 / 3.5
    assert b.deck_relative_w_m[0] == pytest.approx(want_x, abs=0.03)


def test_the_down_lidars_spot_is_placed_on_the_tracked_deck() -> None:
    """1 m above a deck tracked 0.5 m ahead (east) of the UAV: level, the down lidar's spot is
    0.5 m behind the deck's centre, on it; pitched 17 deg nose down the beam swings 0.3 m
    further back, past the 1.5 m deck's edge (less the margin): off the deck; nose up it
    swings toward the centre."""
    rig = Rig()
    rig.to_servo()
    rig.p[2] = 1.5 + 1.0
    rig.v[:2] = rig.mc.estimator.velocity_w_mps
    rig.tick(deck_rel=np.array([0.5, 0.0, -1.0]), ranges=np.array([0.9, 1.1, 1.1]), n=20)
    belief = rig.mc.belief
    rel = belief.estimate().deck_relative_w_m
    assert rel is not None and rel[0] == pytest.approx(0.5, abs=0.05)
    r = np.array([1.0, 1.1, 1.1])

    def off(pitch_deg: float) -> bool:
        odom = Odometry(rig.t - DT, rig.p.copy(), rig.v.copy(), 0.0, math.radians(pitch_deg),
                        0.0)
        return belief._lidar_spot_off_deck(r, odom)

    assert not off(0.0)
    assert off(17.0)
    assert not off(-17.0)
    assert not belief._lidar_spot_off_deck(np.array([math.nan, 1.1, 1.1]), None)
    # from lidar_spot_max_height_m up the spot is not placed (the deck's estimate is coarser)
    rig.p[2] = 1.5 + 2.0
    rig.tick(deck_rel=np.array([0.5, 0.0, -2.0]), ranges=np.array([1.9, 2.2, 2.2]), n=3)
    assert belief.height.height_above_deck_m > rig.cfg.lidar_spot_max_height_m
    assert not off(17.0)
