"""Close to the deck, detections are back-projected from the down lidar's height (issue 11)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_mission_controller import Rig

from deckland.control.deck_geometry import lidar_body_z_w_m


def test_lidar_body_height_is_deck_plus_range_minus_mount_carried_by_vz() -> None:
    # the lidar 0.10 m below the body sees the deck 0.60 m below it: body 0.70 m above the
    # deck at z 1.5; 0.05 s later at -1 m/s, 0.05 m lower
    assert lidar_body_z_w_m(1.5, 0.6, -0.10, 0.0, 0.0) == pytest.approx(2.2, abs=1e-12)
    assert lidar_body_z_w_m(1.5, 0.6, -0.10, -1.0, 0.05) == pytest.approx(2.15, abs=1e-12)
    assert math.isnan(lidar_body_z_w_m(1.5, math.nan, -0.10, 0.0, 0.0))
    assert math.isnan(lidar_body_z_w_m(1.5, 0.6, -0.10, 0.0, math.inf))


def _measured_offset(lidar_backprojection: bool) -> np.ndarray:
    """The deck's offset the belief measures 1.0 m above it with the GPS height 0.45 m high."""
    rig = Rig(lidar_backprojection=lidar_backprojection)
    rig.to_servo()
    deck = np.array([0.4, 0.3, -1.0])  # the deck 1.0 m below the body, 0.5 m off
    rig.p = np.array([rig.p[0], rig.p[1], 2.5])  # deck plane at z 1.5
    rig.gps_error = np.array([0.0, 0.0, 0.45])  # drifted while over the deck
    down = 1.0 - 0.10  # the lidar is 0.10 m below the body origin
    rig.ranges = np.array([down, 6.0, 6.0])
    rig.tick(deck_rel=deck, n=40)
    b = rig.mc.belief.estimate()
    assert b.deck_relative_w_m is not None
    return np.asarray(b.deck_relative_w_m)


def test_the_lidar_height_measures_the_offset_the_gps_height_scales() -> None:
    # Oracle: the true offset (0.4, 0.3) m. The camera (0.12 m below the body) is 0.88 m above
    # the deck; from the GPS height it would be 1.33 m: every offset scaled by 1.51.
    np.testing.assert_allclose(_measured_offset(True), [0.4, 0.3], atol=0.02)
    off = _measured_offset(False)
    assert float(np.hypot(*off)) > 0.5 * 1.3  # the GPS height's scale, for contrast
