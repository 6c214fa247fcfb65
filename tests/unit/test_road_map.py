"""The road map and the coordinated-turn deck filter against closed forms (issue 11: curves)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.estimator import (
    DeckVelocityEstimator,
    EstimatorConfig,
    turn_transition,
)
from deckland.control.intercept import predict_constant_turn
from deckland.control.road_map import (
    RoadMap,
    curvature_spread_per_m,
    nearest_arc_length_m,
    predict_on_road,
    road_fits_track,
    road_turn_rate_radps,
)
from deckland.mission.config import MissionConfig

R_M = 18.0


def circle_map(n: int = 720) -> RoadMap:
    """A counter-clockwise circle of radius 18 m from (0, -R), heading east there."""
    th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    pts = np.column_stack([R_M * np.sin(th), -R_M * np.cos(th)])
    return RoadMap.from_polyline(pts, closed=True)


def test_circle_length_heading_curvature() -> None:
    road = circle_map()
    # a 720-gon's perimeter: 2 n R sin(pi / n)
    assert road.length_m == pytest.approx(2 * 720 * R_M * math.sin(math.pi / 720), rel=1e-9)
    assert road.turn_per_lap_rad == pytest.approx(2.0 * math.pi)
    for s in (0.0, 10.0, 55.0, 110.0, 300.0):
        assert road.curvature_at_per_m(s) == pytest.approx(1.0 / R_M, rel=1e-3)
    # heading grows by s / R, continuously over laps
    assert road.heading_at_rad(250.0) - road.heading_at_rad(20.0) == pytest.approx(
        230.0 / R_M, abs=2e-3
    )


@pytest.mark.parametrize("dt_s", [0.3, 1.0, 4.0])
def test_predict_on_circle_matches_closed_form(dt_s: float) -> None:
    road = circle_map()
    speed = 6.0
    lat = 0.4  # driving 0.4 m left of the centreline: a circle of radius R - lat
    p0 = np.array([0.0, -R_M + lat])
    v0 = np.array([speed, 0.0])
    p1, v1 = predict_on_road(road, p0, v0, dt_s)
    a = speed * dt_s / R_M  # the centreline's arc advanced at the along-road speed
    r = R_M - lat
    assert p1 == pytest.approx([r * math.sin(a), -r * math.cos(a)], abs=2e-3)
    assert v1 == pytest.approx([speed * math.cos(a), speed * math.sin(a)], abs=2e-3)


def test_misaligned_map_is_a_translation() -> None:
    """Positions measured in a frame off the map by a constant vector (the UAV's GPS error,
    here across the road where the deck is): with ``lane_offset_m=0`` the deck driving on the
    centreline is predicted exactly (the offset-curve model would turn the 0.9 m offset with
    the road and miss by up to 1.8 m). A misalignment along the road shifts the curve's
    start by as much (not tested)."""
    road = circle_map()
    e = np.array([0.0, -0.9])  # the map's misalignment
    speed = 6.0
    for dt in (0.5, 2.0, 6.0):
        p1, v1 = predict_on_road(road, np.array([0.0, -R_M]) + e, [speed, 0.0], dt,
                                 lane_offset_m=0.0)
        a = speed * dt / R_M
        expected = e + np.array([R_M * math.sin(a), -R_M * math.cos(a)])
        assert p1 == pytest.approx(expected, abs=3e-3)
        assert v1 == pytest.approx([speed * math.cos(a), speed * math.sin(a)], abs=2e-2)


def test_straight_is_constant_velocity_and_turn_rate() -> None:
    road = RoadMap.from_polyline([[0.0, 0.0], [100.0, 0.0]], closed=False)
    p, v = predict_on_road(road, [10.0, 1.0], [4.0, 0.3], 2.0)
    assert p == pytest.approx([18.0, 1.0])  # along the road at the lateral offset it has
    assert v == pytest.approx([4.0, 0.3])  # the velocity keeps its angle to the road
    assert road_turn_rate_radps(road, [10.0, 1.0], [4.0, 0.0]) == 0.0
    circle = circle_map()
    assert road_turn_rate_radps(circle, [0.0, -R_M], [5.0, 0.0]) == pytest.approx(
        5.0 / R_M, rel=1e-3
    )
    assert road_turn_rate_radps(circle, [0.0, -R_M], [-5.0, 0.0]) == 0.0  # against the road


def test_crossing_keeps_the_branch() -> None:
    # two straights crossing at the origin, joined into a loop (an X of a figure 8)
    a = [[-20.0 + i, 0.0] for i in range(41)]            # east along y = 0
    b = [[20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]        # up and around
    c = [[0.0, 20.0 - i] for i in range(41)]             # south along x = 0 through the origin
    d = [[0.0, -20.0], [-20.0, -20.0], [-20.0, 0.0]]
    road = RoadMap.from_polyline(np.array(a + b[1:] + c[1:] + d[1:-1]), closed=True)
    s_east, _ = nearest_arc_length_m(road, [0.0, 0.05], near_s_m=18.0)
    assert s_east == pytest.approx(20.0, abs=1e-6)
    s_south, _ = nearest_arc_length_m(road, [0.05, 0.0], near_s_m=s_east + 80.0)
    assert road.heading_at_rad(s_south) % (2 * math.pi) == pytest.approx(1.5 * math.pi)


def test_map_input_is_checked() -> None:
    with pytest.raises(ValueError, match="points_w_m"):
        RoadMap.from_polyline([[0.0, 0.0], [0.0, 0.0]], closed=False)
    with pytest.raises(ValueError, match="road_map_w_m"):
        MissionConfig(road_map_w_m=((0.0, 0.0), (math.nan, 1.0)))
    with pytest.raises(ValueError, match="road_map_w_m"):
        MissionConfig(road_map_w_m=((0.0, 0.0),))
    cfg = MissionConfig.from_mapping({"map": {"road_map_w_m": [[0, 0], [3, 4]],
                                              "road_map_closed": False}})
    road = cfg.road_map()
    assert road is not None and road.length_m == pytest.approx(5.0)


def test_turn_transition_matches_constant_turn_and_cv() -> None:
    x = np.array([1.0, -2.0, 3.0, 1.5])
    for w in (0.3, -0.4):
        p, v = predict_constant_turn(x[:2], x[2:], w, 0.7)
        assert turn_transition(0.7, w) @ x == pytest.approx(np.concatenate([p, v]))
    cv = np.eye(4)
    cv[0, 2] = cv[1, 3] = 0.7
    assert np.array_equal(turn_transition(0.7, 0.0), cv)


def test_coordinated_turn_filter_tracks_a_circle_without_lag() -> None:
    """A deck on an 18 m circle at 7 m/s, measured at 30 Hz: with the road's turn rate the
    filter's velocity follows the turn; the constant-velocity filter lags behind it."""
    speed, w = 7.0, 7.0 / R_M
    cfg = EstimatorConfig(prior_speed_mps=speed, prior_direction_rad=0.0)
    ct, cv = DeckVelocityEstimator(cfg), DeckVelocityEstimator(cfg)
    rng = np.random.default_rng(3)
    err_ct, err_cv = [], []
    for k in range(90):
        t = k / 30.0
        a = w * t
        z = np.array([R_M * math.sin(a), -R_M * math.cos(a)]) + rng.normal(0.0, 0.03, 2)
        ct.update(z, t, w)
        cv.update(z, t)
        v_true = speed * np.array([math.cos(a), math.sin(a)])
        if k >= 45:
            err_ct.append(float(np.hypot(*(ct.velocity_w_mps - v_true))))
            err_cv.append(float(np.hypot(*(cv.velocity_w_mps - v_true))))
    assert max(err_ct) < 0.25
    assert np.mean(err_cv) > 3.0 * np.mean(err_ct)
    # the recovered turn: the filter's course advances at the road's rate
    course = math.atan2(ct.velocity_w_mps[1], ct.velocity_w_mps[0])
    assert course == pytest.approx(w * 89 / 30.0, abs=0.03)


def test_blind_and_touchdown_feed_the_road_velocity_on_a_straight_and_cap_the_correction() -> None:
    """On a straight the blind final and touchdown feed forward the deck's speed in the road's
    direction (``deck_road_velocity_w_mps``: no velocity across the road carried blind); in a
    curve the servo's feed-forward, the deck's filtered velocity carried along the road
    (``deck_velocity_ff_w_mps``: the road's direction at the deck's GPS-shifted place is off
    by e / R there); their correction toward the deck centre is at most
    ``touchdown_max_correction_mps`` (it is slip at contact)."""
    from dataclasses import dataclass, field, replace

    from deckland.control.guidance import blind_final_command, touchdown_command

    @dataclass(frozen=True)
    class Belief:
        position_w_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 2.5]))
        yaw_rad: float = 0.0
        deck_velocity_w_mps: np.ndarray = field(default_factory=lambda: np.array([4.0, 0.3]))
        deck_relative_w_m: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.6]))
        deck_relative_lagged_w_m: np.ndarray | None = None
        deck_relative_velocity_w_mps: np.ndarray = field(default_factory=lambda: np.zeros(2))
        height_above_deck_m: float = 0.5
        servo_features: None = None
        lost_s: float = 0.0
        deck_road_velocity_w_mps: np.ndarray | None = None
        deck_velocity_ff_w_mps: np.ndarray | None = None
        landing_curve_change_per_m: float = 0.0
        landing_curvature_per_m: float = 0.0

    params = replace(MissionConfig().guidance_params(), touchdown_position_gain_per_s=1.0,
                     touchdown_max_correction_mps=0.25)
    assert params.curve_hold_per_m == 0.02
    b = Belief()
    # no road velocity: the filter's velocity, correction 1/s x 0.6 m capped at 0.25 m/s
    np.testing.assert_allclose(touchdown_command(b, params)[:2], [4.0, 0.3 + 0.25], atol=1e-12)
    road = replace(b, deck_road_velocity_w_mps=np.array([4.05, 0.0]),
                   deck_velocity_ff_w_mps=np.array([3.9, 0.5]))
    np.testing.assert_allclose(touchdown_command(road, params)[:2], [4.05, 0.25], atol=1e-12)
    uncapped = replace(params, touchdown_max_correction_mps=math.inf)
    np.testing.assert_allclose(touchdown_command(road, uncapped)[:2], [4.05, 0.6], atol=1e-12)
    blind = blind_final_command(road, replace(params, blind_position_gain_per_s=1.0))
    np.testing.assert_allclose(blind[:2], [4.05, 0.25], atol=1e-12)
    # in the figure 8's curves (1 / 18 m): the velocity carried along the road
    curve = replace(road, landing_curvature_per_m=1.0 / 18.0)
    np.testing.assert_allclose(touchdown_command(curve, params)[:2], [3.9, 0.75], atol=1e-12)
    blind = blind_final_command(curve, replace(params, blind_position_gain_per_s=1.0))
    np.testing.assert_allclose(blind[:2], [3.9, 0.75], atol=1e-12)


def test_trial_hands_the_figure_8_map_to_the_mission() -> None:
    """The composition root gives the mission the figure 8's centreline (on the map's own
    points the road's heading is the track's), and no map with ``use_road_map=False``."""
    from dataclasses import replace

    from deckland.eval.trial import build_setup
    from deckland.sim.config import load_sim_config
    from deckland.sim.world import Track

    setup = build_setup(load_sim_config())
    road = setup.mission.road_map()
    assert road is not None and road.closed
    track = Track()
    assert road.length_m == pytest.approx(track.length_m, rel=1e-3)
    for s in (10.0, 60.0, 120.0, 200.0):
        p, h = track.point_at(s)
        s_map, lat = nearest_arc_length_m(road, p, near_s_m=s)
        assert abs(lat) < 0.01
        assert math.remainder(road.heading_at_rad(s_map) - h, 2 * math.pi) == pytest.approx(
            0.0, abs=0.03)
        assert road.curvature_at_per_m(s_map) == pytest.approx(track.curvature_at(s), abs=2e-3)
    bare = build_setup(load_sim_config(), replace(MissionConfig(), use_road_map=False))
    assert bare.mission.road_map() is None


def test_a_track_off_the_map_or_against_it_does_not_fit() -> None:
    """A map of another road must not steer the prediction: the deck fits the circle only
    within 5 m of its centreline and, when moving, within 60 deg of its direction."""
    road = circle_map()
    s, lat = nearest_arc_length_m(road, np.array([0.0, -R_M + 1.0]))  # heading east there
    assert lat == pytest.approx(1.0, abs=1e-3)
    assert road_fits_track(road, s, lat, np.array([6.0, 0.0]))
    assert road_fits_track(road, s, lat, np.array([0.3, -0.4]))  # too slow to tell
    # 59 and 61 degrees off the road's direction
    for deg, fits in ((59.0, True), (61.0, False), (180.0, False)):
        a = math.radians(deg)
        assert road_fits_track(road, s, lat, 6.0 * np.array([math.cos(a), math.sin(a)])) is fits
    s_far, lat_far = nearest_arc_length_m(road, np.array([0.0, -R_M - 5.5]))
    assert abs(lat_far) == pytest.approx(5.5, abs=1e-3)
    assert not road_fits_track(road, s_far, lat_far, np.array([6.0, 0.0]))
    assert not road_fits_track(road, s, math.nan, np.array([6.0, 0.0]))
    assert not road_fits_track(road, s, lat, np.array([math.inf, 0.0]))


def straight_then_arc_map(closed: bool = False) -> RoadMap:
    """30 m east along y = 0, then a left arc of radius R_M for a quarter turn (1 m points)."""
    straight = np.column_stack([np.arange(0.0, 30.0, 1.0), np.zeros(30)])
    n = round(0.5 * math.pi * R_M)
    th = np.linspace(0.0, 0.5 * math.pi, n + 1)
    arc = np.column_stack([30.0 + R_M * np.sin(th), R_M - R_M * np.cos(th)])
    return RoadMap.from_polyline(np.vstack([straight, arc]), closed=closed)


def test_curvature_spread_is_zero_on_a_straight_or_an_arc_and_1_over_r_across_its_entry() -> None:
    road = straight_then_arc_map()
    assert curvature_spread_per_m(road, 2.0, 25.0) == pytest.approx(0.0, abs=1e-12)
    # inside the arc the 1 m chords turn by 2 asin(1 / 2R) / 1 m: the same at every vertex
    assert curvature_spread_per_m(road, 33.0, 55.0) == pytest.approx(0.0, abs=1e-3)
    # across the entry at s = 30 m: the whole 1 / R (the joint itself turns half a chord)
    for lo, hi in ((25.0, 35.0), (29.5, 30.5), (20.0, 50.0)):
        assert curvature_spread_per_m(road, lo, hi) == pytest.approx(1.0 / R_M, rel=2e-3)
    # a window ending on the last straight segment does not see it (29 m to 30 m is straight)
    assert curvature_spread_per_m(road, 10.0, 28.4) == pytest.approx(0.0, abs=1e-12)
    # beyond an open road's ends the window is clipped, not wrapped
    assert curvature_spread_per_m(road, -20.0, 5.0) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="s_hi_m"):
        curvature_spread_per_m(road, 10.0, 5.0)
    with pytest.raises(ValueError, match="s_lo_m"):
        curvature_spread_per_m(road, math.nan, 5.0)


def test_curvature_spread_wraps_a_loop() -> None:
    """On a loop the window runs on past the join, over as many laps as it covers; a circle
    has the same curvature everywhere, the figure 8 changes it at each of its four joints."""
    circle = circle_map()
    length = circle.length_m
    assert curvature_spread_per_m(circle, length - 5.0, length + 5.0) == pytest.approx(
        0.0, abs=1e-6)
    assert curvature_spread_per_m(circle, -3.0 * length, 2.0 * length) == pytest.approx(
        0.0, abs=1e-6)
    from deckland.eval.trial import build_setup
    from deckland.sim.config import load_sim_config
    from deckland.sim.world import SegmentKind, Track

    track = Track.from_config(load_sim_config().world)
    road = build_setup(load_sim_config()).mission.road_map()
    assert road is not None
    joints = [seg.s0_m for seg in track.segments[1:]]
    kinds = [seg.kind for seg in track.segments]
    assert kinds[1] is SegmentKind.ARC and kinds[2] is SegmentKind.STRAIGHT
    for s0 in joints:
        assert curvature_spread_per_m(road, s0 - 2.0, s0 + 2.0) == pytest.approx(
            1.0 / R_M, rel=0.02)
        # the same joint a lap later
        assert curvature_spread_per_m(road, s0 + road.length_m - 2.0,
                                      s0 + road.length_m + 2.0) == pytest.approx(1.0 / R_M,
                                                                                 rel=0.02)
    mid_straight = 0.5 * (joints[1] + joints[2])
    assert curvature_spread_per_m(road, mid_straight - 5.0, mid_straight + 5.0) < 1e-3
    # across the loop's join (the end of the last straight into the first): no change
    assert curvature_spread_per_m(road, road.length_m - 5.0, road.length_m + 5.0) < 1e-3


def test_deck_track_sees_the_curve_its_landing_would_cross() -> None:
    """The deck's track on the map: the curvature change over its next ``ahead_s`` at its
    speed, ``margin_m`` either side. Deck at 6 m/s east on the straight of
    :func:`straight_then_arc_map`, 1.2 s landing: from 10 m the window [7, 20.2] m is
    straight; from 20 m, [17, 30.2] m reaches the arc's entry; a 3 m margin shifts it."""
    from deckland.mission.deck_track import DeckTrack

    pts = straight_then_arc_map().points_w_m
    cfg = MissionConfig(road_map_w_m=tuple((float(x), float(y)) for x, y in pts),
                        road_map_closed=False)
    for x0, margin, crosses in ((10.0, 3.0, False), (20.0, 3.0, True), (20.0, 0.5, False),
                                (28.0, 0.5, True)):
        track = DeckTrack(cfg)
        assert track.road_curvature_bounds_per_m(0.0, 1.2, margin) == (0.0, 0.0)  # no track
        for k in range(10):
            t = 0.1 * k
            track.fuse(np.array([x0 - 6.0 * (0.9 - t), 0.0, 1.5]), t, reanchor=False)
        k_min, k_max = track.road_curvature_bounds_per_m(0.9, 1.2, margin)
        got = k_max - k_min
        if crosses:
            assert got == pytest.approx(1.0 / R_M, rel=0.01)
            assert k_min == pytest.approx(0.0, abs=1e-9)  # the straight, then the left arc
        else:
            assert got == pytest.approx(0.0, abs=1e-9) and k_max == pytest.approx(0.0, abs=1e-9)
    # without a map: 0
    bare = DeckTrack(MissionConfig())
    bare.fuse(np.array([0.0, 0.0, 1.5]), 0.0, reanchor=False)
    assert bare.road_curvature_bounds_per_m(0.1, 1.2, 3.0) == (0.0, 0.0)


def test_feed_forward_leads_the_deck_on_the_map_by_the_response_time_and_the_extra_lead() -> None:
    """On the 18 m circle, the servo's feed-forward is the deck's velocity on the map
    ``velocity_response_tau_s + feed_forward_lead_s`` after the tick: each 0.15 s of extra lead
    turns it by ``0.15 v / R`` further into the curve (a turning set-point lags by the whole
    chain's mean delay: latency, attitude, velocity loop)."""
    from deckland.mission.deck_track import DeckTrack

    pts = circle_map().points_w_m
    speed = 6.0
    got = {}
    for lead in (0.0, 0.15):
        cfg = MissionConfig(road_map_w_m=tuple((float(x), float(y)) for x, y in pts),
                            road_map_closed=True, feed_forward_lead_s=lead)
        track = DeckTrack(cfg)
        for k in range(20):
            a = speed * 0.1 * k / R_M
            track.fuse(np.array([R_M * math.sin(a), -R_M * math.cos(a), 1.5]), 0.1 * k,
                       reanchor=False)
        ff = track.velocity_ff_w(1.9)
        now = track.velocity_now_w(1.9)
        assert ff is not None
        got[lead] = math.atan2(ff[1], ff[0]) - math.atan2(now[1], now[0])
        v = float(np.hypot(*now))
        assert got[lead] == pytest.approx((cfg.velocity_response_tau_s + lead) * v / R_M,
                                          rel=0.02)
    assert got[0.15] - got[0.0] == pytest.approx(0.15 * speed / R_M, rel=0.05)
    with pytest.raises(ValueError, match="feed_forward_lead_s"):
        MissionConfig(feed_forward_lead_s=-0.1)
