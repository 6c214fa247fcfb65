"""Laser ray casts vs analytic distances, odometry statistics, contact rules (constructed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.frames import rot_x, rot_z, rotation_from_rpy
from deckland.sim.config import (
    ContactConfig,
    LaserConfig,
    MultirotorConfig,
    OdometryConfig,
    TruckConfig,
)
from deckland.sim.contact import ContactChecker, ContactOutcome, CrashCause
from deckland.sim.sensors import Lasers, OdometrySensor
from deckland.sim.truck import TruckState, deck_center_w, ray_cast, truck_boxes

TRUCK = TruckConfig()
BOXES = truck_boxes(TRUCK)


def truck_at(x: float, y: float, heading: float, v: float = 0.0) -> TruckState:
    vel = np.array([v * math.cos(heading), v * math.sin(heading), 0.0])
    return TruckState(0.0, 0.0, np.array([x, y, 0.0]), heading, vel, 0.0, v)


def clean_lasers(**kw: float) -> Lasers:
    cfg = LaserConfig(noise_sigma_m=0.0, dropout_probability=0.0, spurious_probability=0.0,
                      **kw)  # type: ignore[arg-type]
    return Lasers(cfg, BOXES, np.random.default_rng(0))


def test_lasers_over_flat_ground_level_and_rolled() -> None:
    las = clean_lasers()
    h = 6.0
    z0 = h - 0.10  # laser origin 0.1 m below the body centre
    r = las.measure(np.array([1.0, 2.0, h]), np.eye(3), None)
    c30 = math.cos(math.radians(30.0))
    np.testing.assert_allclose(r, [z0, z0 / c30, z0 / c30], rtol=1e-12)
    # rolled +30 deg about x: the right laser points straight down, the left one 60 deg off
    R = rotation_from_rpy(math.radians(30.0), 0.0, 0.7)
    o_z = h + (R @ np.array([0.0, 0.0, -0.10]))[2]
    r = las.measure(np.array([0.0, 0.0, h]), R, None)
    np.testing.assert_allclose(r, [o_z / c30, o_z / math.cos(math.radians(60.0)), o_z],
                               rtol=1e-12)


def test_lasers_see_the_deck_and_the_truck_side() -> None:
    las = clean_lasers()
    st = truck_at(10.0, -4.0, 2.0)
    deck = deck_center_w(st, TRUCK)
    r, hits = las.true_ranges(deck + np.array([0.0, 0.0, 4.0]), rot_z(2.0), st)
    assert hits[0] == "deck"
    assert r[0] == pytest.approx(4.0 - 0.10)
    # a horizontal ray from behind hits the chassis's rear face
    origin = st.to_world(np.array([-6.0, 0.0, 0.6]))
    d = rot_z(2.0) @ np.array([1.0, 0.0, 0.0])
    rng, what = ray_cast(origin, d, st, BOXES)
    assert what == "chassis"
    assert rng == pytest.approx(6.0 - 0.5 * TRUCK.length_m)
    # side laser across the road: UAV beside the truck at the deck's height + 3 m
    side = st.to_world(np.array([TRUCK.deck_center_x_m, -3.0 * math.tan(math.radians(30.0)),
                                 TRUCK.deck.height_m + 3.0 + 0.10]))
    r, hits = las.true_ranges(side, rot_z(2.0), st)
    assert hits[1] == "deck"  # the left laser looks across onto the deck centre
    assert r[1] == pytest.approx(3.0 / math.cos(math.radians(30.0)), rel=1e-9)
    # out of range -> NaN
    far = clean_lasers(max_range_m=5.0)
    assert np.isnan(far.measure(np.array([0.0, 0.0, 20.0]), np.eye(3), None)).all()


def test_laser_noise_dropouts_and_spurious_returns() -> None:
    cfg = LaserConfig(noise_sigma_m=0.05, dropout_probability=0.2, spurious_probability=0.05)
    las = Lasers(cfg, BOXES, np.random.default_rng(3))
    rs = np.array([las.measure(np.array([0.0, 0.0, 8.1]), np.eye(3), None) for _ in range(4000)])
    down = rs[:, 0]
    assert np.mean(np.isnan(down)) == pytest.approx(0.2, abs=0.025)
    valid = down[~np.isnan(down)]
    good = valid[np.abs(valid - 8.0) < 0.3]
    assert good.std() == pytest.approx(0.05, rel=0.1)
    assert good.mean() == pytest.approx(8.0, abs=0.005)
    spurious = valid[np.abs(valid - 8.0) >= 0.3]
    assert len(spurious) / len(rs) == pytest.approx(0.05 * 0.8, abs=0.012)
    assert spurious.max() < 8.0  # spurious returns come from something nearer


def test_odometry_drifts_metre_level_and_is_not_truth() -> None:
    cfg = OdometryConfig()
    errs, verrs = [], []
    for seed in range(60):
        odo = OdometrySensor(cfg, np.random.default_rng(seed))
        for k in range(50):
            o = odo.measure(k * 0.02, np.array([1.0, 2.0, 5.0]), np.array([3.0, 0.0, 0.0]),
                            np.eye(3))
        errs.append(o.position_w_m[:2] - [1.0, 2.0])
        verrs.append(o.velocity_w_mps - [3.0, 0.0, 0.0])
    e = np.array(errs)
    assert e.std() == pytest.approx(math.hypot(cfg.position_drift_sigma_m,
                                               cfg.position_noise_sigma_m), rel=0.25)
    assert np.array(verrs).std() == pytest.approx(cfg.velocity_noise_sigma_mps, rel=0.3)


def checker() -> ContactChecker:
    return ContactChecker(ContactConfig(), MultirotorConfig(), TRUCK, BOXES)


def above_deck(st: TruckState, dx: float, dy: float, dz: float) -> np.ndarray:
    return st.to_world(np.array([TRUCK.deck_center_x_m + dx, dy,
                                 TRUCK.deck.height_m + MultirotorConfig().leg_depth_m + dz]))


def test_contact_rules_on_constructed_cases() -> None:
    ch = checker()
    st = truck_at(5.0, 5.0, 0.4, v=4.0)
    R = rot_z(0.4)
    v_truck = st.velocity_w_mps
    down = np.array([0.0, 0.0, -1.0])
    # flying 0.3 m above the deck: nothing
    assert ch.check(above_deck(st, 0.0, 0.0, 0.3), v_truck + down, R, st) is None
    # feet on the deck, 1 m/s down relative, moving with the truck: landed
    ev = ch.check(above_deck(st, 0.1, -0.2, -0.01), v_truck + down, R, st)
    assert ev is not None and ev.outcome is ContactOutcome.LANDED
    assert ev.offset_m == pytest.approx(math.hypot(0.1, 0.2), abs=1e-9)
    assert ev.rel_vertical_speed_mps == pytest.approx(1.0)
    assert ev.rel_horizontal_speed_mps == pytest.approx(0.0, abs=1e-9)
    # too fast vertically / horizontally relative to the deck
    ev = ch.check(above_deck(st, 0.0, 0.0, -0.01), v_truck + 3.0 * down, R, st)
    assert ev is not None and ev.cause is CrashCause.HARD_TOUCHDOWN
    ev = ch.check(above_deck(st, 0.0, 0.0, -0.01), down, R, st)  # hovering: truck at 4 m/s
    assert ev is not None and ev.outcome is ContactOutcome.CRASHED
    assert ev.cause is CrashCause.HARD_TOUCHDOWN
    assert ev.rel_horizontal_speed_mps == pytest.approx(4.0)
    # one pair of legs beyond the deck's edge
    ev = ch.check(above_deck(st, 0.0, 0.7, -0.01), v_truck + down, R, st)
    assert ev is not None and ev.cause is CrashCause.DECK_EDGE
    # gentle touchdown on the ground away from the truck
    far = np.array([20.0, 20.0, MultirotorConfig().leg_depth_m - 0.01])
    ev = ch.check(far, 0.5 * down, np.eye(3), st)
    assert ev is not None and ev.outcome is ContactOutcome.LANDED_OFF_DECK
    ev = ch.check(far, 3.0 * down, np.eye(3), st)
    assert ev is not None and ev.cause is CrashCause.GROUND_IMPACT
    # flying into the cab from the front at cab height
    cab = st.to_world(np.array([0.5 * TRUCK.length_m + 0.3, 0.0, 1.2]))
    ev = ch.check(cab, v_truck, R, st)
    assert ev is not None and ev.cause is CrashCause.TRUCK_BODY
    # tilted body: the lower feet touch first
    tilt = R @ rot_x(math.radians(20.0))
    ev = ch.check(above_deck(st, 0.0, 0.0, 0.05), v_truck + down, tilt, st)
    assert ev is not None and ev.outcome is ContactOutcome.LANDED
