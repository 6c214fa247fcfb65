"""Position-based follow-then-descend: the peer method the IBVS mission is compared against.

After Tzoumanikas et al. (2018) and Bähnemann et al. (2017): the deck's 3-D position is
computed from its ellipse, the known circle size and the camera's attitude
(:func:`deckland.control.circle_pose.circle_center_from_ellipse`), a constant-velocity Kalman
filter tracks the vehicle's motion, and a velocity tracker with the vehicle's velocity as
feed-forward holds the UAV over the deck; it descends only while it is aligned.

Everything but the SERVO law is the IBVS mission's (hover, trigger, catch-up, blind final,
lidar touchdown, abort and retry), so the comparison isolates the servoing method on the same
detector, simulator and seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, non_negative_float, positive_float
from deckland.camera import PinholeCamera
from deckland.control import guidance
from deckland.control.circle_pose import circle_center_from_ellipse
from deckland.control.deck_geometry import CameraPose
from deckland.control.tracker import heading_from_world
from deckland.frames import wrap_angle
from deckland.messages import DeckDetection
from deckland.mission.belief import Belief
from deckland.mission.config import MissionConfig
from deckland.mission.controller import DeckTrackerLike, MissionController

__all__ = ["PbvsConfig", "PbvsMissionController"]


@dataclass(frozen=True)
class PbvsConfig:
    """Gains of the follow-then-descend law.

    Attributes:
        position_gain_per_s: Horizontal position gain toward the deck, 1/s.
        align_radius_m: Horizontal error below which the UAV descends, at the deck ...
        align_radius_slope: ... growing by this per metre of height above the deck.
        descent_speed_mps: Descent speed while aligned, m/s.
        target_height_m: Height above the deck the descent aims at (the lidar then lands), m.
        yaw_gain_per_s: Gain aligning the heading with the road direction, 1/s.
    """

    position_gain_per_s: float = 1.2
    align_radius_m: float = 0.25
    align_radius_slope: float = 0.3
    descent_speed_mps: float = 1.0
    target_height_m: float = 0.4
    yaw_gain_per_s: float = 1.0

    def __post_init__(self) -> None:
        positive_float(self.position_gain_per_s, "position_gain_per_s")
        positive_float(self.align_radius_m, "align_radius_m")
        non_negative_float(self.align_radius_slope, "align_radius_slope")
        positive_float(self.descent_speed_mps, "descent_speed_mps")
        non_negative_float(self.target_height_m, "target_height_m")
        non_negative_float(self.yaw_gain_per_s, "yaw_gain_per_s")


class PbvsMissionController(MissionController):
    """The mission with a position-based SERVO law (same constructor, plus ``pbvs``)."""

    def __init__(
        self,
        config: MissionConfig,
        camera: PinholeCamera,
        b_t_c_m: object,
        tracker: DeckTrackerLike,
        pbvs: PbvsConfig | None = None,
    ) -> None:
        self.pbvs = pbvs if pbvs is not None else PbvsConfig()
        self._deck_height_est_m = math.nan
        super().__init__(config, camera, b_t_c_m, tracker)

    def reset(self) -> None:
        """Start over (also forgets the measured height above the deck)."""
        super().reset()
        self._deck_height_est_m = math.nan

    def _deck_position_w(self, det: DeckDetection, pose: CameraPose) -> FloatArray | None:
        """Deck centre from the circle's size and the attitude (no altitude needed)."""
        rel = circle_center_from_ellipse(
            self.camera, pose.w_R_c, det.center_px, det.axes_px, det.angle_deg,
            self.config.deck_circle_diameter_m / 2.0,
        )
        if rel is None or not np.all(np.isfinite(rel)):
            return None
        deck_w: FloatArray = pose.w_t_c_m + rel
        self._deck_height_est_m = float(pose.w_t_c_m[2] - deck_w[2])
        return deck_w

    def _servo_command(self, b: Belief) -> FloatArray:
        """``[vx, vy, vz, yaw_rate]`` in the heading frame: follow, descend when aligned."""
        ff = guidance.feed_forward(b)
        rel = b.deck_relative_w_m
        if b.odometry is None or rel is None:
            return ff
        g = self.pbvs
        yaw = b.yaw_rad
        v_w = np.zeros(3)
        v_w[:2] = b.deck_velocity_w_mps + g.position_gain_per_s * rel
        h_deck = b.height_above_deck_m
        height = h_deck if math.isfinite(h_deck) else self._deck_height_est_m
        if math.isfinite(height):
            aligned = float(np.hypot(*rel)) < g.align_radius_m + g.align_radius_slope * height
            if aligned and height > g.target_height_m:
                v_w[2] = -g.descent_speed_mps
        out = np.zeros(4)
        out[:3] = heading_from_world(v_w, yaw)
        out[3] = g.yaw_gain_per_s * wrap_angle(self.config.yaw_target_rad - yaw)
        return out
