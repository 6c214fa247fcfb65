"""Path tracker: fly to a point and along straight lines, in heading-frame velocity commands.

Keipour et al. (Sensors 2022, Section 3.2) fly to the hover point and along the road with a
Hoffmann-type tracker. For a holonomic multirotor commanded in velocity, Hoffmann's (Stanley's)
steering law becomes a velocity direction: flying at speed ``v`` along a line with signed
cross-track error ``e`` (left of the line positive), the velocity makes the angle
``-atan(k_ct * e / v)`` with the line, so ``de/dt = -v sin(atan(k_ct e / v)) ~ -k_ct e``:
exponential convergence for small errors and a bounded approach angle (at most 90 deg) for
large ones. Going to a point uses a speed proportional to the distance, capped at the cruise
speed. Heights and yaw are proportional loops. Everything is ENU until the final rotation to the
heading frame ``H``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, positive_float
from deckland.frames import wrap_angle

__all__ = [
    "TrackerGains",
    "cross_track_error_m",
    "goto_velocity_w",
    "heading_from_world",
    "line_velocity_w",
    "track_command",
    "yaw_rate_command",
]


@dataclass(frozen=True)
class TrackerGains:
    """Gains of the path tracker.

    Attributes:
        cruise_speed_mps: Speed cap when flying to a point, m/s.
        position_gain_per_s: Horizontal speed per metre of distance to a point, 1/s.
        cross_track_gain_per_s: Hoffmann gain ``k_ct`` along lines, 1/s.
        min_line_speed_mps: Speed used in the steering angle when the along-line speed is
            smaller (keeps the law defined at hover), m/s.
        vertical_gain_per_s: Vertical speed per metre of height error, 1/s.
        yaw_gain_per_s: Yaw rate per radian of heading error, 1/s.
    """

    cruise_speed_mps: float = 6.0
    position_gain_per_s: float = 0.8
    cross_track_gain_per_s: float = 1.0
    min_line_speed_mps: float = 1.0
    vertical_gain_per_s: float = 1.0
    yaw_gain_per_s: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "cruise_speed_mps",
            "position_gain_per_s",
            "cross_track_gain_per_s",
            "min_line_speed_mps",
            "vertical_gain_per_s",
            "yaw_gain_per_s",
        ):
            positive_float(getattr(self, name), name)


def heading_from_world(v_w: FloatArray, yaw_rad: float) -> FloatArray:
    """Rotate an ENU vector (3,) into the heading frame of a UAV with yaw ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * v_w[0] + s * v_w[1], -s * v_w[0] + c * v_w[1], v_w[2]])


def cross_track_error_m(
    position_w_m: FloatArray, line_point_w_m: FloatArray, line_direction_rad: float
) -> float:
    """Signed horizontal distance from a line, metres (positive = left of the direction)."""
    d = np.array([math.cos(line_direction_rad), math.sin(line_direction_rad)])
    r = np.asarray(position_w_m, dtype=np.float64)[:2] - np.asarray(line_point_w_m)[:2]
    return float(d[0] * r[1] - d[1] * r[0])


def goto_velocity_w(
    position_w_m: FloatArray, target_w_m: FloatArray, gains: TrackerGains
) -> FloatArray:
    """ENU velocity (3,) toward a target point: proportional, capped at the cruise speed."""
    err = np.asarray(target_w_m, dtype=np.float64) - np.asarray(position_w_m, dtype=np.float64)
    dist = math.hypot(err[0], err[1])
    out = np.zeros(3)
    if dist > 1e-9:
        speed = min(gains.cruise_speed_mps, gains.position_gain_per_s * dist)
        out[:2] = err[:2] * (speed / dist)
    out[2] = gains.vertical_gain_per_s * err[2]
    return out


def line_velocity_w(
    position_w_m: FloatArray,
    line_point_w_m: FloatArray,
    line_direction_rad: float,
    speed_mps: float,
    height_w_m: float,
    gains: TrackerGains,
) -> FloatArray:
    """ENU velocity (3,) along a straight line at ``speed_mps`` with Hoffmann steering.

    Args:
        position_w_m: (3,) UAV position in ENU, metres.
        line_point_w_m: (2,) or (3,) a point of the line in ENU, metres.
        line_direction_rad: Direction of travel along the line (ENU yaw), radians.
        speed_mps: Speed along the line, m/s (>= 0).
        height_w_m: Height to hold, ENU z, metres.
        gains: Tracker gains.
    """
    e = cross_track_error_m(position_w_m, line_point_w_m, line_direction_rad)
    v_ref = max(speed_mps, gains.min_line_speed_mps)
    angle = -math.atan(gains.cross_track_gain_per_s * e / v_ref)
    d = np.array([math.cos(line_direction_rad), math.sin(line_direction_rad)])
    n = np.array([-d[1], d[0]])
    out = np.zeros(3)
    out[:2] = v_ref * (math.cos(angle) * d + math.sin(angle) * n)
    if speed_mps < v_ref:  # slow along the line: keep the cross-track correction only
        out[:2] = speed_mps * d + v_ref * math.sin(angle) * n
    out[2] = gains.vertical_gain_per_s * (height_w_m - float(position_w_m[2]))
    return out


def yaw_rate_command(yaw_rad: float, yaw_target_rad: float, gains: TrackerGains) -> float:
    """Proportional yaw rate toward a target heading along the shorter way, rad/s."""
    return gains.yaw_gain_per_s * wrap_angle(yaw_target_rad - yaw_rad)


def track_command(
    velocity_w_mps: FloatArray, yaw_rad: float, yaw_target_rad: float, gains: TrackerGains
) -> FloatArray:
    """(4,) heading-frame command ``[vx, vy, vz, yaw_rate]`` from an ENU velocity and a heading."""
    v_h = heading_from_world(velocity_w_mps, yaw_rad)
    return np.array([v_h[0], v_h[1], v_h[2], yaw_rate_command(yaw_rad, yaw_target_rad, gains)])
