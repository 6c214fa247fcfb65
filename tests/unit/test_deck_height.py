"""The belief's height estimator: the down lidar over the deck or the road, and its streaks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.messages import Odometry
from deckland.mission.config import MissionConfig
from deckland.mission.deck_height import DeckHeightEstimator

CFG = MissionConfig()


def odom_at(z_m: float, t_s: float = 0.0, roll_rad: float = 0.0) -> Odometry:
    return Odometry(t_s, np.array([0.0, 0.0, z_m]), np.zeros(3), roll_rad, 0.0, 0.0)


def estimator() -> DeckHeightEstimator:
    return DeckHeightEstimator(CFG, PinholeCamera(), np.array([0.1, 0.0, -0.1]))


def ranges(down_m: float) -> np.ndarray:
    return np.array([down_m, math.nan, math.nan])


def tick(h: DeckHeightEstimator, odom: Odometry | None, down_m: float, laser_t_s: float,
         clock_s: float = 0.0) -> None:
    h.sense(ranges(down_m), odom, laser_t_s)
    h.update(odom, clock_s)


def test_over_the_deck_the_lidar_gives_the_height() -> None:
    h = estimator()
    odom = odom_at(CFG.deck_plane_z_w_m + 2.0)  # 2 m above the deck by the GPS
    tick(h, odom, 1.8, 0.0)  # a return 1.8 m below: the deck (1.5 m above the road)
    over_deck = h.lidar_over_deck
    assert over_deck
    assert h.height_above_deck_m == pytest.approx(1.8)
    # the road below (3.5 m): not over the deck, the odometry's height above the deck plane
    tick(h, odom, 3.5, 0.1)
    over_road = h.lidar_over_deck
    assert not over_road
    assert h.height_above_deck_m == pytest.approx(2.0)
    # no return: the odometry's too; neither without odometry
    tick(h, odom, math.nan, 0.2)
    assert h.height_above_deck_m == pytest.approx(2.0)
    tick(h, None, math.nan, 0.3)
    assert math.isnan(h.height_above_deck_m)


def test_the_down_range_is_made_vertical_by_the_attitude() -> None:
    h = estimator()
    roll = math.radians(20.0)
    tick(h, odom_at(CFG.deck_plane_z_w_m + 1.0, roll_rad=roll), 1.0 / math.cos(roll), 0.0)
    assert h.down_m == pytest.approx(1.0)
    assert h.height_above_deck_m == pytest.approx(1.0)


def test_landing_streak_counts_new_consistent_readings_only() -> None:
    h = estimator()
    z = CFG.deck_plane_z_w_m + 0.5
    low = CFG.lidar_landing_height_m - 0.1
    for k in range(3):
        tick(h, odom_at(z), low, 0.1 * k)
    assert h.landing_streak == 3
    tick(h, odom_at(z), low, 0.2)  # the same reading again (no new stamp): not counted
    assert h.landing_streak == 3
    tick(h, odom_at(z), math.nan, 0.3)  # a dropout is neutral
    assert h.landing_streak == 3
    # a reading the odometry's height contradicts (it says 3 m above the deck): restarts
    tick(h, odom_at(CFG.deck_plane_z_w_m + 0.5 + CFG.lidar_height_tolerance_m + 2.0), low, 0.4)
    assert h.landing_streak == 0
    tick(h, odom_at(z), low, 0.5)
    assert h.landing_streak == 1
    tick(h, odom_at(z), CFG.lidar_landing_height_m + 0.2, 0.6)  # above the landing height
    assert h.landing_streak == 0


def test_far_streak_counts_readings_beyond_the_abort_range() -> None:
    h = estimator()
    z = CFG.deck_plane_z_w_m + 3.0
    far = CFG.touchdown_abort_range_m + 0.5
    for k in range(4):
        tick(h, odom_at(z), far, 0.1 * k)
    assert h.far_streak == 4
    tick(h, odom_at(z), CFG.touchdown_abort_range_m - 0.5, 0.4)
    assert h.far_streak == 0
    h.reset()
    assert (h.far_streak, h.landing_streak) == (0, 0) and math.isnan(h.height_above_deck_m)
