"""Deck detector on simulator frames with the UAV's own shadow on the deck.

The renderer (:class:`deckland.sim.render.Renderer`) draws the UAV's shadow on the deck when
the sun is high behind it; its exact label of the outer circle
(:meth:`~deckland.sim.render.Renderer.deck_outer_ellipse_px`, pixel centres at ``i + 0.5``) is
the oracle. The UAV is placed so that its shadow falls ``shadow_offset_m`` from the deck
centre, looking at the deck centre: the shadow covers parts of the ring, the disk and the
white square, as in the closed-loop failures of the ``outdoor`` campaign.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.eval.detector_eval import EllipseGuess, EllipseLabel, LabelKind, matches
from deckland.frames import rotation_from_rpy
from deckland.messages import GimbalAngles
from deckland.sim.config import load_sim_config
from deckland.sim.render import Renderer, camera_pose_w, sun_direction_w
from deckland.sim.truck import TruckState
from deckland.vision import DeckDetector


def shadow_frame(
    seed: int,
    sun_elevation_deg: float,
    sun_azimuth_deg: float,
    ambient: float,
    height_above_deck_m: float,
    shadow_offset_m: float,
    shadow_bearing_rad: float,
    aim_offset_m: float = 0.0,
    aim_bearing_rad: float = 0.0,
) -> tuple[np.ndarray, tuple[tuple[float, float], tuple[float, float], float]]:
    """A rendered frame and the exact outer ellipse (OpenCV convention: centres at ``i``).

    The camera looks at the point ``aim_offset_m`` from the deck centre (bearing
    ``aim_bearing_rad``): close to the deck, an offset aim cuts the deck by the image border.
    """
    cfg = load_sim_config(
        imaging__sun_elevation_deg=sun_elevation_deg,
        imaging__sun_azimuth_deg=sun_azimuth_deg,
        imaging__ambient_fraction=ambient,
    )
    r = Renderer(cfg, np.random.default_rng(seed))
    truck = TruckState(0.0, 0.0, np.array([10.0, 5.0, 0.0]), 0.3, np.zeros(3), 0.0, 0.0)
    deck_w = truck.to_world(np.array([cfg.truck.deck_center_x_m, 0.0, cfg.truck.deck.height_m]))
    sun_w = sun_direction_w(math.radians(sun_elevation_deg), math.radians(sun_azimuth_deg))
    shadow_w = deck_w + shadow_offset_m * np.array(
        [math.cos(shadow_bearing_rad), math.sin(shadow_bearing_rad), 0.0]
    )
    uav_w = shadow_w + (height_above_deck_m / sun_w[2]) * sun_w  # shadow lands on shadow_w
    aim_w = deck_w + aim_offset_m * np.array(
        [math.cos(aim_bearing_rad), math.sin(aim_bearing_rad), 0.0]
    )
    d = aim_w - uav_w
    yaw = math.atan2(d[1], d[0])
    gimbal = GimbalAngles(0.0, math.atan2(-d[2], math.hypot(d[0], d[1])), 0.0)
    w_R_b = rotation_from_rpy(0.0, 0.0, yaw)
    img = r.render_view(uav_w, w_R_b, yaw, gimbal, truck)
    w_R_c, w_t_c = camera_pose_w(uav_w, w_R_b, yaw, gimbal, np.asarray(cfg.camera.b_t_c_m))
    lab = r.deck_outer_ellipse_px(w_R_c, w_t_c, truck)
    assert lab is not None
    (cx, cy), (ax, ay), ang = lab
    return img, ((float(cx) - 0.5, float(cy) - 0.5), (float(ax), float(ay)), ang)


# Poses where the detector before the shadow-tolerant pattern check returned None.
CASES = [
    (0, 70.4, 342.2, 0.36, 3.89, 0.23, 1.96),
    (2, 64.9, 283.8, 0.42, 2.80, 0.22, 0.84),
    (15, 75.7, 64.3, 0.46, 1.81, 0.23, 1.65),
    (18, 84.9, 87.6, 0.40, 1.96, 0.42, 1.62),
]


@pytest.mark.parametrize("case", CASES)
def test_detects_deck_under_the_uav_shadow(case: tuple[float, ...]) -> None:
    seed, elev, az, amb, hgt, off, bearing = case
    img, (centre, axes, angle) = shadow_frame(int(seed), elev, az, amb, hgt, off, bearing)
    det = DeckDetector().detect(img)
    assert det is not None
    label = EllipseLabel("f", LabelKind.ELLIPSE, centre, axes, angle)
    guess = EllipseGuess(tuple(det.center_px), tuple(det.axes_px), det.angle_deg)
    assert matches(label, guess), (centre, axes, det.center_px, det.axes_px)
    # Tighter than the dataset rule: the ring's outer edge, not a shadow bulge.
    assert math.hypot(det.center_px[0] - centre[0], det.center_px[1] - centre[1]) <= 1.0
    np.testing.assert_allclose(sorted(det.axes_px), sorted(axes), rtol=0.02)


# Close to the deck (1.1-1.5 m above it), the deck cut by the image border and the shadow on
# the ring: the cross is not measurable, the shadowed ring and disk still are. These failed
# while the shadow-tolerant check required the cross.
CUT_CASES = [
    (1, 78.36, 40.92, 0.46, 1.41, 0.38, 2.71, 0.59, 4.64),
    (6, 81.24, 141.81, 0.49, 1.12, 0.29, 4.39, 0.38, 5.47),
    (27, 82.35, 144.41, 0.41, 1.31, 0.25, 4.14, 0.5, 3.06),
]


@pytest.mark.parametrize("case", CUT_CASES)
def test_detects_border_cut_deck_under_the_uav_shadow(case: tuple[float, ...]) -> None:
    seed, elev, az, amb, hgt, off, bearing, aim, aim_bearing = case
    img, (centre, axes, angle) = shadow_frame(
        int(seed), elev, az, amb, hgt, off, bearing, aim, aim_bearing
    )
    det = DeckDetector().detect(img)
    assert det is not None
    label = EllipseLabel("f", LabelKind.ELLIPSE, centre, axes, angle)
    guess = EllipseGuess(tuple(det.center_px), tuple(det.axes_px), det.angle_deg)
    assert matches(label, guess), (centre, axes, det.center_px, det.axes_px)
