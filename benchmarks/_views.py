"""The renderer benchmarks' camera views: poses relative to the moving truck.

Shared by ``sim_render.py`` (speed), ``render_ab.py`` (speed against a baseline renderer) and
``render_exactness.py`` (pixels and detections before/after a renderer change).
"""

from __future__ import annotations

import math

import numpy as np

from deckland.messages import GimbalAngles
from deckland.sim.config import SimConfig
from deckland.sim.render import camera_pose_w
from deckland.sim.truck import Truck, TruckState
from deckland.sim.world import Track

#: name: (UAV offset in the truck frame (x forward, y left, z up) m, yaw offset rad,
#: gimbal pitch deg). The deck's top is 1.5 m up: "servo close" has the camera 1.0 m above it
#: (the deck fills the frame), "servo, 2 m" 2.0 m (about half the frame).
VIEWS: dict[str, tuple[tuple[float, float, float], float, float]] = {
    "hover, no truck in view": ((40.0, 0.0, 6.0), 0.0, 90.0),
    "hover, truck below": ((0.0, 0.0, 6.0), 0.0, 90.0),
    "catch-up behind, 45 deg": ((-6.0, 0.0, 4.0), 0.0, 45.0),
    "servo close, 1 m above the deck": ((-0.6, 0.0, 2.5), 0.0, 80.0),
    "servo, 2 m above the deck": ((-0.8, 0.0, 3.5), 0.0, 80.0),
    "low oblique, 20 deg": ((-10.0, -3.0, 3.0), 0.3, 20.0),
}

#: One more view for pixel checks: 0.5 m above the deck, nearly straight down.
VERY_CLOSE_VIEW: dict[str, tuple[tuple[float, float, float], float, float]] = {
    "servo, 0.5 m above the deck": ((-0.4, 0.1, 2.0), 0.0, 88.0),
}


def view_pose(
    state: TruckState,
    view: tuple[tuple[float, float, float], float, float],
    b_t_c_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Camera pose of one view of the truck in ``state``.

    Returns:
        ``(w_R_c, w_t_c, uav_position_w_m, uav_yaw_rad)`` (ENU, metres, radians).
    """
    off, dyaw, pitch_deg = view
    c, s = math.cos(state.heading_rad), math.sin(state.heading_rad)
    p = state.position_w_m + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
    yaw = state.heading_rad + dyaw
    w_R_c, w_t_c = camera_pose_w(p, np.eye(3), yaw,
                                 GimbalAngles(0.0, math.radians(pitch_deg), 0.0), b_t_c_m)
    return w_R_c, w_t_c, p, yaw


def view_poses(
    config: SimConfig, view: tuple[tuple[float, float, float], float, float], n: int
) -> list[tuple[TruckState, np.ndarray, np.ndarray, np.ndarray, float]]:
    """``n`` frames of one view of the default truck driving at 30 frames/s (seed 1).

    Returns:
        Per frame ``(truck_state, w_R_c, w_t_c, uav_position_w_m, uav_yaw_rad)``.
    """
    truck = Truck(config.truck, Track.from_config(config.world), np.random.default_rng(1))
    b_t_c = np.array(config.camera.b_t_c_m)
    poses = []
    for _ in range(n):
        truck.step(1.0 / 30.0)
        st = truck.state
        poses.append((st, *view_pose(st, view, b_t_c)))
    return poses
