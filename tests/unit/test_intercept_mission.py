"""Issue 11's guidance in the mission: catch-up law, handover, a deck too fast to land on."""

from __future__ import annotations

import itertools
import logging
import math
from types import SimpleNamespace

import numpy as np
import pytest

from deckland.control.guidance import (
    DECK_SPEED_MEASURED_UPDATES,
    UNSEEN_MAX_DEFICIT_MPS,
    UNSEEN_SPEED_MARGIN_MPS,
)
from deckland.control.intercept import InterceptLimits, intercept_catch_up_velocity_w
from deckland.mission.config import MissionConfig
from deckland.mission.path import intercept_attempt_ok, intercept_handover_ok
from deckland.sim.config import load_sim_config
from deckland.sim.render import GimbalAngles, Renderer, camera_pose_w
from deckland.sim.truck import Truck
from deckland.sim.world import Track

LIM = InterceptLimits()
KW = {"hold_height_m": 7.0, "vertical_gain_per_s": 1.0, "lead_s": 0.5}


def test_catch_up_chases_within_the_speed_limit_and_holds_when_hopeless() -> None:
    p = np.array([0.0, 0.0, 7.0])
    v = intercept_catch_up_velocity_w(p, [20.0, 0.0], [13.9, 0.0], 0.0, LIM, **KW)
    assert v[:2] == pytest.approx([17.0, 0.0])  # full speed toward a deck 20 m ahead
    assert v[2] == pytest.approx(0.0)
    # a deck faster than the UAV: no chase, hold position (and height)
    low = np.array([0.0, 0.0, 6.0])
    v = intercept_catch_up_velocity_w(low, [5.0, 0.0], [20.0, 0.0], 0.0, LIM, **KW)
    assert v == pytest.approx([0.0, 0.0, 1.0])
    # a deck still behind: slower than it, never backwards along the road
    v = intercept_catch_up_velocity_w(p, [-3.0, 0.0], [13.9, 0.0], 0.0, LIM, road_w=[1.0, 0.0],
                                      **KW)
    assert 0.0 <= v[0] < 13.9
    v = intercept_catch_up_velocity_w(p, [-30.0, 0.0], [5.0, 0.0], 0.0, LIM, road_w=[1.0, 0.0],
                                      **KW)
    assert v[0] == pytest.approx(0.0)
    # the feed-forward turns with the deck: on a left curve it leads to the left
    v = intercept_catch_up_velocity_w(p, [0.0, 0.0], [13.9, 0.0], 13.9 / 300.0, LIM, **KW)
    assert v[1] == pytest.approx(13.9 * math.sin(0.5 * 13.9 / 300.0))


def test_approach_descends_only_once_ahead_and_matched() -> None:
    p = np.array([0.0, 0.0, 7.0])
    common = {"road_w": [1.0, 0.0], "deck_plane_z_w_m": 1.5, **KW}
    slow = intercept_catch_up_velocity_w(p, [5.0, 0.0], [13.9, 0.0], 0.0, LIM,
                                         uav_velocity_w_mps=[8.0, 0.0, 0.0], **common)
    assert slow[2] == pytest.approx(0.0)  # still falling behind: hold the height
    fast = intercept_catch_up_velocity_w(p, [5.0, 0.0], [13.9, 0.0], 0.0, LIM,
                                         uav_velocity_w_mps=[14.5, 0.0, 0.0], **common)
    assert fast[2] == pytest.approx(1.5 + 2.0 - 7.0)  # toward 2 m above the deck
    far = intercept_catch_up_velocity_w(p, [10.0, 0.0], [13.9, 0.0], 0.0, LIM,
                                        uav_velocity_w_mps=[14.5, 0.0, 0.0], **common)
    assert far[2] == pytest.approx(1.5 + 0.4 * 10.0 - 7.0)
    behind = intercept_catch_up_velocity_w(p, [-2.0, 0.0], [13.9, 0.0], 0.0, LIM,
                                           uav_velocity_w_mps=[14.5, 0.0, 0.0], **common)
    assert behind[2] == pytest.approx(0.0)


def _belief(v_deck: tuple[float, float], updates: int, v_uav: tuple[float, float] | None,
            rel: tuple[float, float] = (0.2, 0.1), h: float = 2.0,
            sigma: float = 0.3) -> SimpleNamespace:
    return SimpleNamespace(
        deck_velocity_w_mps=np.array(v_deck), deck_updates=updates,
        deck_velocity_sigma_mps=sigma,
        velocity_w_mps=None if v_uav is None else np.array([*v_uav, 0.0]),
        deck_relative_w_m=np.array(rel), height_above_deck_m=h,
    )


def test_a_deck_faster_than_the_uav_is_not_attempted(caplog: pytest.LogCaptureFixture) -> None:
    cfg = MissionConfig(intercept_guidance=True)
    assert intercept_attempt_ok(_belief((13.9, 0.0), 20, (0.0, 0.0)), cfg)  # type: ignore[arg-type]
    assert intercept_attempt_ok(_belief((25.0, 0.0), 2, (0.0, 0.0)), cfg)  # type: ignore[arg-type]
    with caplog.at_level(logging.WARNING):
        ok = intercept_attempt_ok(_belief((22.2, 0.0), 5, (0.0, 0.0)), cfg)  # type: ignore[arg-type]
    assert not ok
    assert "22.2 m/s, faster than the UAV can fly" in caplog.text
    assert "17.0 m/s" in caplog.text
    # the same speed on an uncertain velocity (the filter's sigma 3 m/s, a margin of 6 m/s
    # over the 17 m/s limit) is not judged yet
    uncertain = _belief((22.2, 0.0), 5, (0.0, 0.0), sigma=3.0)
    assert intercept_attempt_ok(uncertain, cfg)  # type: ignore[arg-type]


def test_handover_needs_matched_speed_and_the_deck_below() -> None:
    cfg = MissionConfig(intercept_guidance=True)
    assert intercept_handover_ok(_belief((13.9, 0.0), 20, (13.0, 0.5)), cfg)  # type: ignore[arg-type]
    assert not intercept_handover_ok(_belief((13.9, 0.0), 20, (11.0, 0.0)), cfg)  # type: ignore[arg-type]
    assert not intercept_handover_ok(_belief((13.9, 0.0), 20, None), cfg)  # type: ignore[arg-type]
    far = _belief((13.9, 0.0), 20, (13.9, 0.0), rel=(1.5, 0.0), h=2.0)  # 1.5 > 0.3 + 0.4 * 2
    assert not intercept_handover_ok(far, cfg)  # type: ignore[arg-type]


def test_intercept_settings_reach_the_guidance_and_are_off_by_default() -> None:
    base = MissionConfig()
    assert base.guidance_params().intercept is None
    assert base.yaw_target_rad == base.road_direction_rad
    cfg = MissionConfig(intercept_guidance=True, face_traffic=True, road_direction_rad=0.3)
    g = cfg.guidance_params()
    assert g.intercept is not None
    assert g.intercept.max_accel_mps2 == pytest.approx(0.6 * 9.80665 * math.tan(math.radians(35)))
    assert g.yaw_rad == pytest.approx(0.3 + math.pi)
    assert g.deck_plane_z_w_m == pytest.approx(cfg.deck_plane_z_w_m)
    with pytest.raises(TypeError, match="face_traffic"):
        MissionConfig(face_traffic=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="intercept_accel_fraction"):
        MissionConfig(intercept_accel_fraction=0.0)


def test_memoised_paint_order_matches_a_fresh_render_close_in() -> None:
    # a camera approaching the truck from ahead: the memo filled far away must not hide the
    # deck top close in (the order depends on the distance)
    cfg = load_sim_config()
    tr = Track.from_config(cfg.world)
    st = Truck(cfg.truck, tr, np.random.default_rng(1)).state
    b_t_c = np.array(cfg.camera.b_t_c_m)
    memo = Renderer(cfg, np.random.default_rng(0))
    for dist in np.linspace(25.0, 2.0, 24):
        pos = st.to_world(np.array([dist - 0.4, 0.0, 5.0]))
        pos[2] = 5.0
        pitch = math.radians(min(max(math.degrees(math.atan2(3.5, dist)), 20.0), 90.0))
        w_R_c, w_t_c = camera_pose_w(pos, np.eye(3), st.heading_rad + math.pi,
                                     GimbalAngles(0.0, pitch, 0.0), b_t_c)
        a = memo.render(w_R_c, w_t_c, st, effects=False)
        b = Renderer(cfg, np.random.default_rng(0)).render(w_R_c, w_t_c, st, effects=False)
        np.testing.assert_array_equal(a, b)


def _chase(yaw: float, along_m: float, updates: int) -> float:
    """Yaw-rate command of the catch-up facing the traffic, the deck ``along_m`` ahead."""
    from deckland.control.guidance import catch_up_command

    cfg = MissionConfig(intercept_guidance=True, face_traffic=True, approach_detection=True,
                        road_direction_rad=0.0, hover_height_m=7.0)
    b = SimpleNamespace(
        position_w_m=np.array([0.0, 0.0, 5.0]), velocity_w_mps=np.array([13.9, 0.0, 0.0]),
        deck_relative_w_m=np.array([along_m, 0.0]), deck_velocity_w_mps=np.array([13.9, 0.0]),
        deck_yaw_rate_radps=0.0, deck_updates=updates, yaw_rad=yaw,
    )
    cmd = catch_up_command(b, cfg.guidance_params())  # type: ignore[arg-type]
    assert cmd is not None
    return float(cmd[3])


def test_facing_the_traffic_the_chase_turns_once_the_seen_deck_has_passed() -> None:
    # facing the traffic (yaw pi), a detected deck 2 m ahead: turn to the road direction (the
    # camera facing back cannot see it); the far track's deck 2 m ahead (+-1.5 m): not yet
    assert abs(_chase(math.pi, 2.0, updates=10)) > 1.0
    assert _chase(math.pi, 2.0, updates=0) == pytest.approx(0.0, abs=1e-9)
    assert _chase(math.pi, -3.0, updates=10) == pytest.approx(0.0, abs=1e-9)
    # turned (yaw 0.1 rad off the road), the deck drifting back to 0.5 m ahead or 3 m behind:
    # stay turned (a small correction toward the road, not a swing round); 5 m behind: turn back
    for along in (0.5, -3.0):
        assert _chase(0.1, along, updates=10) == pytest.approx(_chase(0.1, 10.0, updates=10))
        assert abs(_chase(0.1, along, updates=10)) < 0.5
    assert abs(_chase(0.1, -5.0, updates=10)) > 1.0


def test_a_deck_maybe_within_the_limit_is_chased_at_the_limit() -> None:
    from deckland.control.guidance import catchable_velocity_w

    # 19.9 m/s estimated with sigma 2 m/s (a far track): may be 15.9 m/s, below the 17 m/s
    # limit: chased along its direction just under the limit
    v = catchable_velocity_w(np.array([19.9, 0.0]), 2.0, 17.0)
    assert v == pytest.approx([17.0 * 0.999, 0.0])
    d = catchable_velocity_w(np.array([0.0, -19.9]), 2.0, 17.0)
    assert d == pytest.approx([0.0, -17.0 * 0.999])
    # known to be too fast (sigma 0.4 m/s), or within the limit: unchanged
    assert catchable_velocity_w(np.array([19.9, 0.0]), 0.4, 17.0) == pytest.approx([19.9, 0.0])
    assert catchable_velocity_w(np.array([13.9, 1.0]), 2.0, 17.0) == pytest.approx([13.9, 1.0])
    assert catchable_velocity_w(np.array([19.9, 0.0]), math.nan, 17.0) == pytest.approx(
        [19.9, 0.0])


def test_before_the_first_detection_the_catch_up_stays_slower_than_the_far_estimate() -> None:
    from deckland.control.guidance import catch_up_velocity_w

    cfg = MissionConfig(intercept_guidance=True, face_traffic=True, approach_detection=True,
                        road_direction_rad=0.0, hover_height_m=7.0)

    def along(updates: int) -> float:
        b = SimpleNamespace(
            position_w_m=np.array([0.0, 0.0, 7.0]), velocity_w_mps=np.array([14.0, 0.0, 0.0]),
            deck_relative_w_m=np.array([3.0, 0.0]), deck_velocity_w_mps=np.array([16.8, 0.0]),
            deck_yaw_rate_radps=0.0, deck_updates=updates, yaw_rad=math.pi,
            deck_velocity_sigma_mps=2.0,
        )
        v = catch_up_velocity_w(b, cfg.guidance_params())  # type: ignore[arg-type]
        assert v is not None
        return float(v[0])

    # the far track's 16.8 m/s may be 3 m/s too fast, and its deck 3 m ahead (overdue: it
    # should have been seen): unseen, the UAV slows to the cap's floor under the estimate
    assert along(0) == pytest.approx(16.8 - UNSEEN_MAX_DEFICIT_MPS)
    # detected once or twice: the position measured, the speed still the far track's
    assert along(1) == pytest.approx(along(0)) and along(2) == pytest.approx(along(0))
    assert along(DECK_SPEED_MEASURED_UPDATES) > 16.8  # measured: the intercept closes the gap
    assert along(5) > 16.8


def test_unseen_speed_cap_slows_for_an_overdue_deck() -> None:
    from deckland.control.guidance import (
        UNSEEN_OVERDUE_GAIN_PER_S,
        UNSEEN_VIEW_RANGE_M,
        unseen_speed_cap_mps,
    )

    m, r, k, floor = UNSEEN_SPEED_MARGIN_MPS, UNSEEN_VIEW_RANGE_M, UNSEEN_OVERDUE_GAIN_PER_S, \
        UNSEEN_MAX_DEFICIT_MPS
    # far behind (not yet due in view): the margin only
    assert unseen_speed_cap_mps(15.0, -30.0) == pytest.approx(15.0 - m)
    assert unseen_speed_cap_mps(15.0, -r) == pytest.approx(15.0 - m)  # continuous at the edge
    # 1.5 m overdue: the gain times that off
    assert unseen_speed_cap_mps(15.0, -r + 1.5) == pytest.approx(15.0 - m - 1.5 * k)
    # far overdue (predicted past the UAV): the floor under the estimate
    assert unseen_speed_cap_mps(15.0, 40.0) == pytest.approx(15.0 - floor)
    # never backwards, and an unknown estimate is no chase
    assert unseen_speed_cap_mps(5.0, 40.0) == 0.0
    assert unseen_speed_cap_mps(math.nan, 0.0) == 0.0
    assert unseen_speed_cap_mps(15.0, math.nan) == 0.0
    # non-increasing in the predicted position, between the floor and the margin
    caps = [unseen_speed_cap_mps(15.0, a) for a in np.linspace(-30.0, 30.0, 121)]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(caps))
    assert min(caps) == pytest.approx(15.0 - floor) and max(caps) == pytest.approx(15.0 - m)
    # a floor smaller than the margin keeps the margin
    assert unseen_speed_cap_mps(15.0, 40.0, max_deficit_mps=1.0) == pytest.approx(15.0 - m)


@pytest.mark.parametrize("far_error_mps", [2.5, 3.5, 4.8])
def test_an_overdue_deck_slows_the_uav_exponentially_until_it_closes_in(
    far_error_mps: float,
) -> None:
    from deckland.control.guidance import (
        UNSEEN_OVERDUE_GAIN_PER_S,
        UNSEEN_VIEW_RANGE_M,
        unseen_speed_cap_mps,
    )

    # A UAV flying at the cap (no lag) while the far track's deck, predicted at the estimate
    # ``est``, runs on unseen: the overdue distance o grows as do/dt = est - cap = m + k o, so
    # from o = 0 the cap is est - m exp(k t) (analytic), down to the floor est - 8 m/s. The
    # true deck (``far_error_mps`` slower, 12 m behind when o = 0; flying at est - m the UAV
    # outran it) closes in once the cap is under its speed: within ln((est - V) / m) / k s.
    m, k, r = UNSEEN_SPEED_MARGIN_MPS, UNSEEN_OVERDUE_GAIN_PER_S, UNSEEN_VIEW_RANGE_M
    true_v = 13.9
    est = true_v + far_error_mps
    dt = 1e-4
    x_uav, x_pred, x_deck = 0.0, -r, -12.0
    t_in = math.inf
    for i in range(int(6.0 / dt)):
        t = i * dt
        cap = unseen_speed_cap_mps(est, x_pred - x_uav)
        assert cap == pytest.approx(max(est - m * math.exp(k * t), est - UNSEEN_MAX_DEFICIT_MPS),
                                    abs=0.01)
        if x_uav - x_deck <= 9.0 and t_in == math.inf:
            t_in = t
        x_uav += cap * dt
        x_pred += est * dt
        x_deck += true_v * dt
    # the gap in closed form: 12 + e t - m (exp(k t) - 1) / k until the cap's floor (at
    # t_f = ln(8 / m) / k), then closing at 8 - e m/s; it is 9 m at:
    e, floor = far_error_mps, UNSEEN_MAX_DEFICIT_MPS
    t_f = math.log(floor / m) / k
    gap_f = 12.0 + e * t_f - m * (math.exp(k * t_f) - 1.0) / k
    assert gap_f > 9.0  # (these errors reach the floor before the deck is in view)
    t_expected = t_f + (gap_f - 9.0) / (floor - e)
    assert t_in == pytest.approx(t_expected, abs=0.01)
    assert t_in < 3.0  # the deck in view within 3 s of being overdue
