"""The down lidar's spot on the deck's plane: analytic geometry of the tilted body's beam."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.control.deck_geometry import down_lidar_spot_deck_m


def test_level_body_the_spot_is_below_the_uav() -> None:
    # the deck 0.3 m ahead (east) and 0.2 m to the north of the UAV, heading east
    spot = down_lidar_spot_deck_m(1.0, 0.0, 0.0, 0.4, np.array([0.3, 0.2]), 0.0)
    assert spot == pytest.approx([-0.3, -0.2], abs=1e-12)
    # the deck heading north: along = north, left = west
    spot = down_lidar_spot_deck_m(1.0, 0.0, 0.0, 0.4, np.array([0.3, 0.2, 0.0]), math.pi / 2)
    assert spot == pytest.approx([-0.2, 0.3], abs=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_a_tilted_beam_swings_by_range_times_the_tilt(yaw: float) -> None:
    """Nose down by theta, the beam swings back by r sin(theta) cos(phi); rolled by phi
    (right side down) it swings left by r sin(phi): ZYX Euler angles, FLU body."""
    r, roll, pitch = 1.3, math.radians(8.0), math.radians(17.0)
    # the deck heading with the UAV's yaw, centred below it
    spot = down_lidar_spot_deck_m(r, roll, pitch, yaw, np.zeros(2), yaw)
    assert spot == pytest.approx([-r * math.sin(pitch) * math.cos(roll), r * math.sin(roll)],
                                 abs=1e-12)


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="range_m"):
        down_lidar_spot_deck_m(math.nan, 0.0, 0.0, 0.0, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="deck_relative_w_m"):
        down_lidar_spot_deck_m(1.0, 0.0, 0.0, 0.0, np.zeros(4), 0.0)
    with pytest.raises(ValueError, match="deck_relative_w_m"):
        down_lidar_spot_deck_m(1.0, 0.0, 0.0, 0.0, np.array([0.0, math.inf]), 0.0)
