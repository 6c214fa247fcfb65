"""The belief's height estimator: the down lidar over the deck or the road, and its streaks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.messages import DeckDetection, GimbalAngles, Odometry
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


def test_spot_off_the_deck_carries_the_last_lidar_height() -> None:
    """The UAV tilted beside the deck, the down beam reaches the truck's lower parts (a range
    0.4 m too long): the height is the lidar's last one over the deck, carried by the
    odometry's vertical velocity, not the long range; after ``lidar_hold_s`` the odometry's."""
    h = estimator()
    z0 = CFG.deck_plane_z_w_m + 1.2  # the GPS's height: 0.1 m above the lidar's
    h.sense(ranges(1.1), odom_at(z0, t_s=0.0), 0.0)
    h.update(odom_at(z0, t_s=0.0), 0.0)
    assert h.lidar_over_deck and h.height_above_deck_m == pytest.approx(1.1)
    vz = -0.5
    for k in range(1, 7):  # 0.3 s descending at 0.5 m/s, the spot off the deck
        t = 0.05 * k
        odom = Odometry(t, np.array([0.0, 0.0, z0 + vz * t]), np.array([0.0, 0.0, vz]),
                        0.0, 0.3, 0.0)
        h.sense(ranges(1.1 + vz * t + 0.4), odom, t, spot_off_deck=True)
        h.update(odom, t)
        assert not h.lidar_over_deck and not h.height_from_odometry
        assert h.height_above_deck_m == pytest.approx(1.1 + vz * t, abs=1e-12)
    assert h.landing_streak == 0
    # the detections' back-projection height: the carried lidar's (body = lidar + mount)
    det_z = h.exposure_body_z_w_m(None, None, odom, np.array([0.0, 0.0, z0]), 0.0,  # type: ignore[arg-type]
                                  0.3)
    assert det_z == pytest.approx(CFG.deck_plane_z_w_m + 1.1 - 0.15 - CFG.laser_mount_z_m)
    # longer than lidar_hold_s off the deck: the odometry's, corrected by the lidar's bias
    # (0 here: the GPS agreed with the lidar), as the lidar's height (the lidar 0.1 m below)
    t = 0.3 + CFG.lidar_hold_s + 0.05
    odom = Odometry(t, np.array([0.0, 0.0, z0 - 0.15]), np.zeros(3), 0.0, 0.3, 0.0)
    h.sense(ranges(1.35), odom, t, spot_off_deck=True)
    h.update(odom, t)
    assert h.height_above_deck_m == pytest.approx(1.2 - 0.15 + CFG.laser_mount_z_m)
    assert h.height_from_odometry  # (what SERVO's low descent does not trust)
    # back on the deck (level again): the lidar's
    odom = Odometry(t + 0.05, np.array([0.0, 0.0, z0 - 0.15]), np.zeros(3), 0.0, 0.0, 0.0)
    h.sense(ranges(0.9), odom, t + 0.05)
    h.update(odom, t + 0.05)
    assert h.lidar_over_deck and h.height_above_deck_m == pytest.approx(0.9)
    assert not h.height_from_odometry


def test_a_spurious_short_return_is_not_held() -> None:
    """A spurious return 1.7 m below the lidar while the odometry puts the deck 3.4 m below
    (well above the road: it passes for the deck) is not kept as the lidar's last height: the
    spot then off the deck, the height is the odometry's, not 1.7 m carried for a second."""
    h = estimator()
    z = CFG.deck_plane_z_w_m + 3.4
    h.sense(ranges(1.7), odom_at(z, t_s=0.0), 0.0)
    h.update(odom_at(z, t_s=0.0), 0.0)
    assert h.lidar_over_deck  # the reading itself is taken for the deck, for this tick
    h.sense(ranges(4.9), odom_at(z, t_s=0.05), 0.05, spot_off_deck=True)
    h.update(odom_at(z, t_s=0.05), 0.05)
    assert h.height_above_deck_m == pytest.approx(3.4)


def test_a_drifting_gps_height_does_not_take_over_from_the_lidar() -> None:
    """Over the deck, the odometry's height drifts 0.1 m/s upward (0.9 m in 9 s, past the
    0.6 m tolerance) while the lidar reads the true 1.0 m: the lidar's measured bias follows
    the drift, so the detections stay back-projected from the lidar's height, and a spike
    (0.3 m) is still no landing height."""
    h = estimator()
    true_z = CFG.deck_plane_z_w_m + 1.0 - CFG.laser_mount_z_m  # the body over a 1.0 m range
    for k in range(270):
        t = k / 30.0
        odom = odom_at(true_z + 0.1 * t, t_s=t)
        h.sense(ranges(1.0), odom, t)
        h.update(odom, t)
        det = DeckDetection(t, np.full(2, 320.0), np.full(2, 300.0), 0.0, 0.9, np.zeros((5, 2)))
        z = h.exposure_body_z_w_m(det, GimbalAngles(0.0, 1.5, 0.0), odom, odom.position_w_m,
                                  0.0, t)
        assert z == pytest.approx(true_z), t
    assert h.landing_streak == 0
    for k in range(270, 273):  # three spikes in a row: inconsistent with the corrected height
        t = k / 30.0
        odom = odom_at(true_z + 0.1 * t, t_s=t)
        h.sense(ranges(0.3), odom, t)
        h.update(odom, t)
    assert h.landing_streak == 0

