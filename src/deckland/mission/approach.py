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

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from deckland._validate import FloatArray, below, positive_float, positive_int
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

_LOG = logging.getLogger(__name__)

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
        max_rms_m: Largest fit residual RMS of an estimate near the hover point, m; farther up
            the road it grows by ``rms_per_m`` per metre of range (the lowest row of a far
            vehicle moves in steps of a metre or more).
        rms_per_m: Growth of that bound with the range, m per m.
        min_speed_mps: Slowest approach speed accepted (a parked object is no vehicle), m/s.
        max_speed_mps: Fastest approach speed accepted, m/s.
    """

    corridor_half_width_m: float = 5.0
    min_range_m: float = 8.0
    max_range_m: float = 60.0
    window_s: float = 1.0
    min_samples: int = 15
    min_span_s: float = 0.6
    gate_m: float = 3.0
    max_rms_m: float = 0.8
    rms_per_m: float = 0.02
    min_speed_mps: float = 4.0
    max_speed_mps: float = 30.0

    def __post_init__(self) -> None:
        for n in ("corridor_half_width_m", "min_range_m", "max_range_m", "window_s",
                  "min_span_s", "gate_m", "max_rms_m", "min_speed_mps", "max_speed_mps",
                  "rms_per_m"):
            positive_float(getattr(self, n), n)
        positive_int(self.min_samples, "min_samples")
        if self.min_samples < 3:
            raise ValueError(f"min_samples: must be >= 3, got {self.min_samples}")
        below(self, "min_range_m", "max_range_m")
        below(self, "min_speed_mps", "max_speed_mps")
        below(self, "min_span_s", "window_s")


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
        out: FloatArray = self.speed_mps * np.array(
            [math.cos(road_direction_rad), math.sin(road_direction_rad)]
        )
        return out


class VehicleApproachTracker:
    """Line fit of the approaching vehicle's front along the road.

    Until a track is confirmed, every candidate point starts or continues a tentative track
    (nearest-neighbour association within the vehicle's fastest motion); the first tentative
    track whose line fit is consistent (enough points, small residual, an approach speed within
    bounds) is confirmed, and from then on only it is followed (gated on its prediction).
    Stationary clutter (a marking, the background's transient after the hover settled) makes
    tracks that never move and is never confirmed.

    Args:
        config: Parameters (defaults if None).
    """

    #: Most tentative tracks kept at once.
    MAX_TENTATIVE = 8

    def __init__(self, config: ApproachConfig | None = None) -> None:
        self.config = config if config is not None else ApproachConfig()
        self._buf: deque[tuple[float, float, float]] = deque()
        self._tentative: list[deque[tuple[float, float, float]]] = []
        self._fit: ApproachEstimate | None = None

    def reset(self) -> None:
        """Forget the track."""
        self._buf.clear()
        self._tentative.clear()
        self._fit = None

    @property
    def estimate(self) -> ApproachEstimate | None:
        """The newest consistent estimate of the confirmed track (None before one)."""
        return self._fit

    def update(self, t_s: float, points_rc: list[tuple[float, float]]) -> ApproachEstimate | None:
        """Add one frame's candidate points (road coordinates ``(along, left)``).

        Points outside the corridor (or not upstream within range) are ignored. With a
        confirmed track, the point nearest its prediction within ``gate_m`` extends it; before,
        the points feed the tentative tracks. Returns the estimate after the frame.
        """
        cfg = self.config
        t = float(t_s)
        if not math.isfinite(t):
            return self._fit
        cands = [
            (a, c) for a, c in points_rc
            if math.isfinite(a) and math.isfinite(c) and abs(c) <= cfg.corridor_half_width_m
            and -cfg.max_range_m <= a <= -cfg.min_range_m
        ]
        if self._fit is not None:
            if self._buf and t <= self._buf[-1][0]:
                return self._fit
            self._trim(self._buf, t)
            f = self._fit
            pred = f.along_m + f.speed_mps * (t - f.t_s)
            if cands:
                a, c = min(cands, key=lambda p: abs(p[0] - pred))
                if abs(a - pred) <= cfg.gate_m:
                    self._buf.append((t, a, c))
                    fit = _line_fit(self._buf, cfg)
                    if fit is not None:
                        self._fit = fit
            if not self._buf:  # lost for a whole window: start over
                self._fit = None
            return self._fit
        self._associate(t, cands)
        best = None
        for trk in self._tentative:
            fit = _line_fit(trk, cfg)
            # of the consistent tracks, the nearest: the vehicle's front (a smear of its
            # earlier positions trails behind it)
            if fit is not None and (best is None or fit.along_m > best[1].along_m):
                best = (trk, fit)
        if best is not None:
            self._buf = best[0]
            self._fit = best[1]
            self._tentative.clear()
        return self._fit

    def _trim(self, buf: deque[tuple[float, float, float]], t: float) -> None:
        while buf and buf[0][0] < t - self.config.window_s:
            buf.popleft()

    def _associate(self, t: float, cands: list[tuple[float, float]]) -> None:
        cfg = self.config
        alive = []
        for trk in self._tentative:
            self._trim(trk, t)
            if trk and trk[-1][0] < t:
                alive.append(trk)
        self._tentative = alive
        free = list(cands)
        for trk in self._tentative:
            if not free:
                break
            t_last, a_last, _ = trk[-1]
            reach = cfg.gate_m + cfg.max_speed_mps * (t - t_last)
            pred = a_last
            if len(trk) >= 2 and trk[-1][0] > trk[0][0]:  # a rough speed: predict with it
                pred = a_last + (a_last - trk[0][1]) / (t_last - trk[0][0]) * (t - t_last)
                reach = cfg.gate_m + 0.3 * cfg.max_speed_mps * (t - t_last)
            j = min(range(len(free)), key=lambda i: abs(free[i][0] - pred))
            if abs(free[j][0] - pred) <= reach:
                a, c = free.pop(j)
                trk.append((t, a, c))
        for a, c in free:
            if len(self._tentative) >= self.MAX_TENTATIVE:
                break
            self._tentative.append(deque([(t, a, c)]))


def _line_fit(
    buf: deque[tuple[float, float, float]], cfg: ApproachConfig
) -> ApproachEstimate | None:
    """The line fit of a track's points, or None if it is not a consistent approach."""
    if len(buf) < cfg.min_samples:
        return None
    arr = np.array(buf)
    t_now = float(arr[-1, 0])
    tau = arr[:, 0] - t_now
    if float(-tau[0]) < cfg.min_span_s:
        return None
    # Theil-Sen: the median of the pairwise slopes (a wrong blob now and then, a smear that
    # merges with the vehicle for a few frames, do not move it)
    i, j = np.triu_indices(len(tau), k=1)
    dt = tau[j] - tau[i]
    ok = dt > 1e-6
    speed = float(np.median((arr[j, 1] - arr[i, 1])[ok] / dt[ok]))
    along_now = float(np.median(arr[:, 1] - speed * tau))
    resid = arr[:, 1] - (along_now + speed * tau)
    rms = float(np.sqrt(np.mean(resid * resid)))
    bound = cfg.max_rms_m + cfg.rms_per_m * abs(float(np.mean(arr[:, 1])))
    if rms > bound or not cfg.min_speed_mps <= speed <= cfg.max_speed_mps:
        return None
    return ApproachEstimate(t_now, along_now, float(np.mean(arr[:, 2])), speed, rms, len(buf))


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
        est = self.tracker.update(t_s, points)
        if _LOG.isEnabledFor(logging.DEBUG):
            _LOG.debug("road watch t=%.3f blobs=%s points=%s est=%s", t_s,
                       [(round(b.bottom_px[0]), round(b.bottom_px[1]), int(b.area_px))
                        for b in blobs[:4]],
                       [(round(a, 1), round(c, 1)) for a, c in points[:4]], est)
        return est
