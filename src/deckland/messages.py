"""Types that cross package boundaries (sim, mission, adapters) without importing each other.

Frames and units follow DESIGN.md and :mod:`deckland.frames`: world ENU, body FLU, velocity
commands in the level yaw-aligned heading frame ``H``, camera optical frame, SI units.
Everything here is data only: sensor readings, commands and detections. Ground truth never
appears in these types.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from deckland._validate import FloatArray, as_float_array, finite_float
from deckland.camera import OPENCV_TO_CAMERA_PX

#: Order of the three point lasers in :attr:`Observation.laser_ranges_m`.
LASER_NAMES: tuple[str, str, str] = ("down", "left", "right")


@dataclass(frozen=True)
class Odometry:
    """What a commercial flight controller reports from GPS, IMU and barometer (never truth).

    Attributes:
        t_s: Time stamp of the estimate, seconds.
        position_w_m: (3,) position in the world ENU frame, metres (GPS: drifts).
        velocity_w_mps: (3,) velocity in ENU, m/s.
        roll_rad: Body roll (Z-Y-X Euler), radians.
        pitch_rad: Body pitch (positive nose down in FLU), radians.
        yaw_rad: Body yaw in ENU (0 = east, counter-clockwise), radians.
        height_baro_m: Barometric height above the take-off point, metres.
    """

    t_s: float
    position_w_m: FloatArray
    velocity_w_mps: FloatArray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    height_baro_m: float = math.nan


@dataclass(frozen=True)
class GimbalAngles:
    """Camera mount angles relative to the heading frame ``H`` (Z-Y-X, positive pitch down).

    A 3-axis stabilised gimbal reports roll ~ 0, yaw ~ 0 and the commanded pitch; a fixed camera
    reports the body's roll and pitch plus the mount angle.
    """

    roll_rad: float = 0.0
    pitch_rad: float = math.pi / 2.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class CameraFrame:
    """One grayscale image and when it was exposed.

    Attributes:
        image: (H, W) uint8 grayscale image.
        t_s: Exposure time stamp, seconds (earlier than the observation time by the latency).
        gimbal: Gimbal angles at the exposure time.
        seq: Frame counter.
    """

    image: np.ndarray
    t_s: float
    gimbal: GimbalAngles
    seq: int = 0


@dataclass(frozen=True)
class Observation:
    """Everything a controller may read at one control tick: sensor data only.

    Attributes:
        t_s: Controller clock, seconds.
        odometry: Latest flight-controller estimate, or None if none has arrived.
        laser_ranges_m: (3,) latest ranges of the down, left and right lasers (see
            :data:`LASER_NAMES`), metres; NaN where a laser returned nothing.
        laser_t_s: Time stamp of those ranges, seconds (NaN if none yet).
        frame: The newest camera frame if one arrived since the last tick, else None.
        gimbal: Latest gimbal angles (relative to the heading frame).
    """

    t_s: float
    odometry: Odometry | None
    laser_ranges_m: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    laser_t_s: float = math.nan
    frame: CameraFrame | None = None
    gimbal: GimbalAngles = field(default_factory=GimbalAngles)


@dataclass(frozen=True)
class VelocityCommand:
    """Velocity set-point in the heading frame ``H`` (FLU, level, yaw-aligned).

    Attributes:
        vx_mps: Forward velocity, m/s.
        vy_mps: Leftward velocity, m/s.
        vz_mps: Upward velocity, m/s.
        yaw_rate_radps: Yaw rate about the world's up axis (counter-clockwise), rad/s.
        motors_off: True once the vehicle has touched down and the motors must stop.
    """

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    motors_off: bool = False

    def __post_init__(self) -> None:
        for name in ("vx_mps", "vy_mps", "vz_mps", "yaw_rate_radps"):
            finite_float(getattr(self, name), name)

    @classmethod
    def from_array(cls, v: object, motors_off: bool = False) -> VelocityCommand:
        """Build from ``[vx, vy, vz, yaw_rate]``; raises ``ValueError`` on NaN or bad shape."""
        a = as_float_array(v, "v", (4,))
        return cls(float(a[0]), float(a[1]), float(a[2]), float(a[3]), motors_off)

    def as_array(self) -> FloatArray:
        """``[vx, vy, vz, yaw_rate]`` as a float array."""
        return np.array([self.vx_mps, self.vy_mps, self.vz_mps, self.yaw_rate_radps])


@dataclass(frozen=True)
class GimbalCommand:
    """Gimbal set-point: pitch relative to the heading frame (positive looks down), radians."""

    pitch_rad: float = math.pi / 2.0

    def __post_init__(self) -> None:
        finite_float(self.pitch_rad, "pitch_rad")


@dataclass(frozen=True)
class Command:
    """What a controller returns to the plant each control tick."""

    velocity: VelocityCommand = field(default_factory=VelocityCommand)
    gimbal: GimbalCommand = field(default_factory=GimbalCommand)


@dataclass(frozen=True)
class DeckDetection:
    """The deck's outer circle found in one image.

    Pixel coordinates follow OpenCV (pixel centres at integer coordinates, as ``cv2.fitEllipse``
    and the dataset labels); add :data:`deckland.camera.OPENCV_TO_CAMERA_PX` before using
    :class:`deckland.camera.PinholeCamera` (see :meth:`in_camera_pixels`).

    Attributes:
        t_s: Exposure time of the image, seconds.
        center_px: (2,) ellipse centre, pixels.
        axes_px: (2,) full axis lengths ``(width, height)`` in OpenCV RotatedRect convention.
        angle_deg: RotatedRect angle, degrees.
        confidence: Score in [0, 1].
        features_px: (5, 2) the IBVS point features in pixels: the centre, then the four corners
            of the circumscribing axis-aligned rectangle (see :mod:`deckland.vision.features`).
        gimbal: Gimbal angles at the exposure time, if known.
        verified: True when the whole deck pattern was seen and checked (white square, ring of
            the right width, white disk, cross); False when the deck was too small or too cut
            by the image border for all of it to be seen (the detector then also caps the
            confidence, see :mod:`deckland.vision.pattern`). Detections made without a pattern
            check (tests, replayed logs) default to True.
        arc_fit: True when the tracker fitted the ring to its visible arc at close range
            (:mod:`deckland.vision.ring_arc`: the ring cut by the image border, its last shape
            moved and scaled onto its edge), whether the contour search found it or not.
    """

    t_s: float
    center_px: FloatArray
    axes_px: FloatArray
    angle_deg: float
    confidence: float
    features_px: FloatArray
    gimbal: GimbalAngles | None = None
    verified: bool = True
    arc_fit: bool = False

    def __post_init__(self) -> None:
        as_float_array(self.center_px, "center_px", (2,))
        as_float_array(self.axes_px, "axes_px", (2,))
        as_float_array(self.features_px, "features_px", (5, 2))
        finite_float(self.angle_deg, "angle_deg")
        finite_float(self.confidence, "confidence")
        if not isinstance(self.verified, bool | np.bool_):
            raise TypeError(f"verified: expected a bool, got {type(self.verified).__name__}")
        if not isinstance(self.arc_fit, bool | np.bool_):
            raise TypeError(f"arc_fit: expected a bool, got {type(self.arc_fit).__name__}")

    def in_camera_pixels(self) -> DeckDetection:
        """This detection in :mod:`deckland.camera`'s pixel convention (shifted by +0.5 px)."""
        return dataclasses.replace(
            self,
            center_px=np.asarray(self.center_px, dtype=np.float64) + OPENCV_TO_CAMERA_PX,
            features_px=np.asarray(self.features_px, dtype=np.float64) + OPENCV_TO_CAMERA_PX,
        )
