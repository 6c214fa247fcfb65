"""The approaching vehicle far up the road: its track from the camera's moving blobs.

Facing the traffic from the hover point, the camera sees the vehicle coming long before its
deck pattern can be detected (:mod:`deckland.vision.motion`). Each blob's lowest point (where
the vehicle's front meets the road) is cast onto the road plane; points in a corridor along
the road, upstream of the hover point, are tracked: a line fitted to their along-road distance
over a short window gives the vehicle's speed (the mission is told nothing of it) and where its
deck will be (``front_to_deck_m`` behind the front). That is the moving start's trigger and the
deck's first estimate, until the deck itself is detected.

Road coordinates: ``a`` along the road direction ``d`` from the hover point (negative
upstream: the vehicle approaches with ``da/dt > 0``), ``c`` to the left of it. ENU metres,
seconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, positive_float, positive_int
from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import CameraPose, back_project_to_plane
from deckland.vision.motion import MotionParams, MovingObjectDetector

__all__ = [
    "ApproachConfig",
    "ApproachEstimate",
    "RoadWatch",
    "VehicleApproachTracker",
    "road_coordinates",
]

#: Height above the road at which a blob's lowest point is cast (a vehicle's front bumper and
#: its shadow's edge lie between the road and ~0.4 m), metres.
FRONT_POINT_HEIGHT_M = 0.2


def road_coordinates(
    point_w_m: FloatArray, origin_w_m: FloatArray, road_direction_rad: float
) -> tuple[float, float]:
    """``(along, left)`` of a point relative to ``origin`` on a road of direction ``yaw``, m."""
    d = np.array([math.cos(road_direction_rad), math.sin(road_direction_rad)])
    r = np.asarray(point_w_m, dtype=np.float64)[:2] - np.asarray(origin_w_m, dtype=np.float64)[:2]
    return float(r @ d), float(-r[0] * d[1] + r[1] * d[0])


@dataclass(frozen=True)
class ApproachConfig:
    """Parameters of the approach track.

    Attributes:
        corridor_half_width_m: Points farther than this from the road line are ignored, m.
        min_range_m: Points nearer the hover point than this (along the road) are ignored, m.
        max_range_m: Points farther upstream than this are ignored, m.
        window_s: Length of the fitted window, seconds.
        min_samples: Points needed for an estimate.
        min_span_s: Time span needed for an estimate, seconds.
        gate_m: A point farther than this from the track's prediction is not the vehicle, m.
        max_rms_m: Largest fit residual RMS of an estimate, m.
        min_speed_mps: Slowest approach speed accepted (a parked object is no vehicle), m/s.
        max_speed_mps: Fastest approach speed accepted, m/s.
    """

    corridor_half_width_m: float = 5.0
    min_range_m: float = 4.0
    max_range_m: float = 60.0
    window_s: float = 1.0
    min_samples: int = 6
    min_span_s: float = 0.25
    gate_m: float = 3.0
    max_rms_m: float = 0.8
    min_speed_mps: float = 2.0
    max_speed_mps: float = 30.0

    def __post_init__(self) -> None:
        for n in ("corridor_half_width_m", "min_range_m", "max_range_m", "window_s",
                  "min_span_s", "gate_m", "max_rms_m", "min_speed_mps", "max_speed_mps"):
            positive_float(getattr(self, n), n)
        positive_int(self.min_samples, "min_samples")
        if self.min_samples < 3:
            raise ValueError(f"min_samples: must be >= 3, got {self.min_samples}")
        if self.min_range_m >= self.max_range_m:
            raise ValueError(
                f"min_range_m: must be below max_range_m ({self.max_range_m}), got "
                f"{self.min_range_m}"
            )
        if self.min_speed_mps >= self.max_speed_mps:
            raise ValueError(
                f"min_speed_mps: must be below max_speed_mps ({self.max_speed_mps}), got "
                f"{self.min_speed_mps}"
            )
        if self.min_span_s >= self.window_s:
            raise ValueError(
                f"min_span_s: must be below window_s ({self.window_s}), got {self.min_span_s}"
            )


@dataclass(frozen=True)
class ApproachEstimate:
    """The approaching vehicle's front at time ``t_s`` (ENU).

    Attributes:
        t_s: Time of the newest point, seconds.
        along_m: Along-road position of the front relative to the hover point (negative:
            upstream), metres.
        left_m: Mean lateral offset, metres.
        speed_mps: Approach speed along the road, m/s.
        rms_m: Residual RMS of the fit, metres.
        samples: Points in the fit.
    """

    t_s: float
    along_m: float
    left_m: float
    speed_mps: float
    rms_m: float
    samples: int

    def front_w_m(self, origin_w_m: FloatArray, road_direction_rad: float) -> FloatArray:
        """(2,) ENU position of the vehicle's front."""
        d = np.array([math.cos(road_direction_rad), math.sin(road_direction_rad)])
        n = np.array([-d[1], d[0]])
        out: FloatArray = np.asarray(origin_w_m, dtype=np.float64)[:2] + self.along_m * d + (
            self.left_m * n
        )
        return out

    def velocity_w_mps(self, road_direction_rad: float) -> FloatArray:
        """(2,) ENU velocity (along the road at :attr:`speed_mps`)."""
        return self.speed_mps * np.array(
            [math.cos(road_direction_rad), math.sin(road_direction_rad)]
        )


class VehicleApproachTracker:
    """Line fit of the approaching vehicle's front along the road.

    Args:
        config: Parameters (defaults if None).
    """

    def __init__(self, config: ApproachConfig | None = None) -> None:
        self.config = config if config is not None else ApproachConfig()
        self._buf: deque[tuple[float, float, float]] = deque()
        self._fit: ApproachEstimate | None = None

    def reset(self) -> None:
        """Forget the track."""
        self._buf.clear()
        self._fit = None

    @property
    def estimate(self) -> ApproachEstimate | None:
        """The newest consistent estimate (None before one)."""
        return self._fit

    def _predict_along(self, t_s: float) -> float | None:
        f = self._fit
        if f is not None:
            return f.along_m + f.speed_mps * (t_s - f.t_s)
        if self._buf:
            return self._buf[-1][1]
        return None

    def update(self, t_s: float, points_rc: list[tuple[float, float]]) -> ApproachEstimate | None:
        """Add one frame's candidate points (road coordinates ``(along, left)``).

        The candidate in the corridor nearest the track's prediction (within ``gate_m``, or
        within the vehicle's fastest motion since the last point while the track is young) is
        taken; with no track, the one nearest the hover point. A frame without a candidate adds
        nothing. Returns the estimate after the frame (None while there is none).
        """
        cfg = self.config
        t = float(t_s)
        if not math.isfinite(t) or (self._buf and t <= self._buf[-1][0]):
            return self._fit
        while self._buf and self._buf[0][0] < t - cfg.window_s:
            self._buf.popleft()
        if not self._buf:
            self._fit = None
        cands = [
            (a, c) for a, c in points_rc
            if math.isfinite(a) and math.isfinite(c) and abs(c) <= cfg.corridor_half_width_m
            and -cfg.max_range_m <= a <= -cfg.min_range_m
        ]
        if not cands:
            return self._fit
        pred = self._predict_along(t)
        if pred is None:
            a, c = max(cands, key=lambda p: p[0])
        else:
            a, c = min(cands, key=lambda p: abs(p[0] - pred))
            gate = cfg.gate_m
            if self._fit is None and self._buf:
                gate += cfg.max_speed_mps * (t - self._buf[-1][0])
            if abs(a - pred) > gate:
                if self._fit is None:  # a young track that does not continue: start over
                    self._buf.clear()
                    self._buf.append((t, a, c))
                return self._fit
        self._buf.append((t, a, c))
        self._fit = self._line_fit()
        return self._fit

    def _line_fit(self) -> ApproachEstimate | None:
        cfg = self.config
        if len(self._buf) < cfg.min_samples:
            return None
        arr = np.array(self._buf)
        t_now = float(arr[-1, 0])
        tau = arr[:, 0] - t_now
        if float(-tau[0]) < cfg.min_span_s:
            return None
        A = np.column_stack([np.ones_like(tau), tau])
        coef, *_ = np.linalg.lstsq(A, arr[:, 1], rcond=None)
        resid = arr[:, 1] - A @ coef
        rms = float(np.sqrt(np.mean(resid * resid)))
        speed = float(coef[1])
        if rms > cfg.max_rms_m or not cfg.min_speed_mps <= speed <= cfg.max_speed_mps:
            return None
        return ApproachEstimate(t_now, float(coef[0]), float(np.mean(arr[:, 2])), speed, rms,
                                len(self._buf))


class RoadWatch:
    """Moving blobs of the hovering camera, cast onto the road and tracked.

    Args:
        camera: The camera's intrinsics.
        ground_z_w_m: ENU z of the road, metres.
        origin_w_m: (2,) road coordinates' origin (the hover point), ENU metres.
        road_direction_rad: The vehicle's direction of travel (ENU yaw), radians.
        config: Track parameters.
        motion: Background-difference parameters.
    """

    def __init__(
        self,
        camera: PinholeCamera,
        ground_z_w_m: float,
        origin_w_m: tuple[float, float],
        road_direction_rad: float,
        config: ApproachConfig | None = None,
        motion: MotionParams | None = None,
    ) -> None:
        self.camera = camera
        self.plane_z_w_m = float(ground_z_w_m) + FRONT_POINT_HEIGHT_M
        self.origin_w_m: FloatArray = np.asarray(origin_w_m, dtype=np.float64)
        self.road_direction_rad = float(road_direction_rad)
        self.detector = MovingObjectDetector(motion)
        self.tracker = VehicleApproachTracker(config)

    def reset(self) -> None:
        """Forget the background and the track (the camera has moved)."""
        self.detector.reset()
        self.tracker.reset()

    @property
    def estimate(self) -> ApproachEstimate | None:
        """The newest estimate of the vehicle's front (None before one)."""
        return self.tracker.estimate

    def update(self, image: np.ndarray, t_s: float, pose: CameraPose) -> ApproachEstimate | None:
        """One frame: its blobs' lowest points on the road, into the track.

        Args:
            image: (H, W) uint8 frame.
            t_s: Its exposure time, seconds.
            pose: The camera's pose in ENU at the exposure.
        """
        blobs = self.detector.update(image, t_s)
        points: list[tuple[float, float]] = []
        for blob in blobs:
            px = np.array(blob.bottom_px) + 0.5  # OpenCV pixel centres -> the camera model's
            hit = back_project_to_plane(self.camera, px, pose, self.plane_z_w_m)
            if hit is not None:
                points.append(road_coordinates(hit[:2], self.origin_w_m,
                                               self.road_direction_rad))
        if not self.detector.ready:
            return self.tracker.estimate
        return self.tracker.update(t_s, points)
