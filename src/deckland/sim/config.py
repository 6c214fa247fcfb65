"""Simulator parameters: a frozen dataclass tree with MBZIRC 2017 / paper defaults, read from TOML.

Every default is documented with its source in ``configs/mbzirc2017.toml``. Angles are radians
in the dataclasses; in TOML any key ``<name>_deg`` is read as ``<name>_rad`` converted once
(DESIGN: degrees only at the edges). Validation errors name the field as ``section.field``.

Build one with :func:`load_sim_config` (file and/or keyword overrides) or with the dataclass
constructors and :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from deckland._validate import finite_float, non_negative_float, positive_float
from deckland.camera import PinholeCamera
from deckland.sim.deck import DeckGeometry
from deckland.sim.velocity_response import VelocityResponse, parse_velocity_response


def _pos(obj: Any, name: str) -> None:
    positive_float(getattr(obj, name), f"{obj.SECTION}.{name}")


def _nonneg(obj: Any, name: str) -> None:
    non_negative_float(getattr(obj, name), f"{obj.SECTION}.{name}")


def _fin(obj: Any, name: str) -> None:
    finite_float(getattr(obj, name), f"{obj.SECTION}.{name}")


def _prob(obj: Any, name: str) -> None:
    v = finite_float(getattr(obj, name), f"{obj.SECTION}.{name}")
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{obj.SECTION}.{name}: must be in [0, 1], got {v}")


def _vec(obj: Any, name: str, n: int) -> None:
    v = getattr(obj, name)
    if len(v) != n:
        raise ValueError(f"{obj.SECTION}.{name}: expected {n} values, got {len(v)}")
    for i, x in enumerate(v):
        finite_float(x, f"{obj.SECTION}.{name}[{i}]")


class TrackKind(Enum):
    """Which road the world holds."""

    FIGURE8 = "figure8"  # the MBZIRC 2017 arena's figure 8 (closed loop)
    HIGHWAY = "highway"  # an open road: straights joined by gentle curves (sim/highway.py)


#: Default bound on the vehicle's lateral acceleration in curves, m/s^2 (a comfortable driver).
DEFAULT_MAX_LATERAL_ACCEL_MPS2 = 3.0


@dataclass(frozen=True)
class WorldConfig:
    """Arena and road (MBZIRC 2017 Challenge 1: 90 x 60 m arena, figure-8 track).

    The road centreline is two circles of radius ``track_radius_m`` centred at
    ``(+-track_center_offset_m, 0)`` joined by two straights crossing at the origin.

    With ``track_kind = "highway"`` the road is instead an endless highway (see
    :mod:`deckland.sim.highway`): a pattern of four straights and four curves of radius
    ``highway_curve_radius_m`` turning ``highway_curve_angle_rad`` each (left, right, right,
    left), repeated along east every ``~4 * (highway_straight_m + arc)`` metres; the arena
    fields are then unused.
    """

    SECTION: typing.ClassVar[str] = "world"
    arena_x_m: float = 90.0
    arena_y_m: float = 60.0
    road_width_m: float = 3.0
    track_radius_m: float = 18.0
    track_center_offset_m: float = 24.0
    ground_px_per_m: float = 40.0
    ground_margin_m: float = 15.0
    distractor_count: int = 40
    lane_lines: bool = True
    texture_seed: int = 0
    track_kind: TrackKind = TrackKind.FIGURE8
    highway_curve_radius_m: float = 300.0
    highway_curve_angle_rad: float = math.radians(12.0)
    highway_straight_m: float = 50.0

    def __post_init__(self) -> None:
        if not isinstance(self.track_kind, TrackKind):
            raise TypeError(f"world.track_kind: expected TrackKind, got {self.track_kind!r}")
        for n in ("arena_x_m", "arena_y_m", "road_width_m", "track_radius_m",
                  "track_center_offset_m", "ground_px_per_m", "highway_straight_m"):
            _pos(self, n)
        _nonneg(self, "ground_margin_m")
        r = finite_float(self.highway_curve_radius_m, "world.highway_curve_radius_m")
        if r < 300.0:
            raise ValueError(f"world.highway_curve_radius_m: must be >= 300 m, got {r}")
        a = finite_float(self.highway_curve_angle_rad, "world.highway_curve_angle_rad")
        if not 0.0 < a <= math.radians(45.0):
            raise ValueError(
                f"world.highway_curve_angle_rad: must be in (0, 45] deg, got {math.degrees(a)}"
            )
        if self.track_center_offset_m <= self.track_radius_m:
            raise ValueError(
                "world.track_center_offset_m: must exceed track_radius_m for the straights to "
                f"cross, got {self.track_center_offset_m}"
            )
        if isinstance(self.distractor_count, bool) or self.distractor_count < 0:
            raise ValueError(f"world.distractor_count: must be >= 0, got {self.distractor_count}")
        if isinstance(self.texture_seed, bool) or self.texture_seed < 0:
            raise ValueError(f"world.texture_seed: must be >= 0, got {self.texture_seed}")
        half_w = 0.5 * self.road_width_m
        fig8 = self.track_kind is TrackKind.FIGURE8
        lobe_x = self.track_center_offset_m + self.track_radius_m + half_w
        if fig8 and (lobe_x > 0.5 * self.arena_x_m
                     or self.track_radius_m + half_w > 0.5 * self.arena_y_m):
            raise ValueError("world.track_radius_m: the road does not fit inside the arena")

    @property
    def min_curve_radius_m(self) -> float:
        """Radius of the road's tightest curve, metres."""
        if self.track_kind is TrackKind.HIGHWAY:
            return self.highway_curve_radius_m
        return self.track_radius_m


def curve_speed_limit_mps(world: WorldConfig, max_lateral_accel_mps2: float) -> float:
    """Highest speed the road's tightest curve allows: ``v_max = sqrt(a_lat * R_min)``, m/s.

    Args:
        world: The road.
        max_lateral_accel_mps2: Bound on the vehicle's lateral acceleration, m/s^2 (> 0).
    """
    a = positive_float(max_lateral_accel_mps2, "truck.max_lateral_accel_mps2")
    return math.sqrt(a * world.min_curve_radius_m)


#: Highest configurable vehicle speed, m/s (120 km/h; a road's curves usually allow less).
MAX_TRUCK_SPEED_MPS = 120.0 / 3.6


@dataclass(frozen=True)
class TruckConfig:
    """The vehicle carrying the deck, following the road centreline.

    Body: a chassis box, a lower cab in front and the deck plate on top (highest point).

    Speed: ``speed_mps`` with a driver's slow relative variation (``speed_variation_frac``),
    never above the curve limit ``sqrt(max_lateral_accel_mps2 * R_min)`` of the road
    (:func:`curve_speed_limit_mps`; a configured speed above it is refused by
    :class:`SimConfig`). With ``traffic_accel_mps2 > 0`` the nominal speed follows a seeded
    traffic profile instead: new target speeds drawn in ``[traffic_min_speed_mps,
    traffic_max_speed_mps]`` about every ``traffic_hold_s`` seconds, reached by accelerating or
    braking at ``traffic_accel_mps2``.

    Lateral wander: the driver's intended offset from the centreline is an Ornstein-Uhlenbeck
    process (``lateral_wander_m`` standard deviation, ``lateral_wander_tau_s``); the truck
    follows it as a first-order lag of ``lateral_response_tau_s``, so that its lateral
    velocity is the derivative of its lateral position (about 0.08 m/s standard deviation at
    the defaults) and its lateral acceleration stays that of a steered vehicle.
    """

    SECTION: typing.ClassVar[str] = "truck"
    speed_mps: float = 15.0 / 3.6
    speed_variation_frac: float = 0.03
    speed_variation_tau_s: float = 8.0
    lateral_wander_m: float = 0.15
    lateral_wander_tau_s: float = 6.0
    lateral_response_tau_s: float = 0.5
    start_s_m: float = 0.0
    length_m: float = 3.6
    width_m: float = 1.5
    chassis_bottom_m: float = 0.35
    chassis_top_m: float = 1.0
    cab_length_m: float = 1.3
    cab_top_m: float = 1.35
    deck_center_x_m: float = -0.4
    deck_thickness_m: float = 0.05
    deck: DeckGeometry = field(default_factory=DeckGeometry)
    max_lateral_accel_mps2: float = DEFAULT_MAX_LATERAL_ACCEL_MPS2
    traffic_accel_mps2: float = 0.0
    traffic_min_speed_mps: float = 0.0
    traffic_max_speed_mps: float = 0.0
    traffic_hold_s: float = 6.0

    def __post_init__(self) -> None:
        _nonneg(self, "speed_mps")
        _pos(self, "max_lateral_accel_mps2")
        _nonneg(self, "traffic_accel_mps2")
        _nonneg(self, "traffic_min_speed_mps")
        _nonneg(self, "traffic_max_speed_mps")
        _pos(self, "traffic_hold_s")
        if self.traffic_accel_mps2 > 0.0 and not (
                self.traffic_min_speed_mps <= self.speed_mps <= self.traffic_max_speed_mps):
            raise ValueError(
                "truck.traffic_min_speed_mps: with traffic_accel_mps2 > 0 need "
                "traffic_min_speed_mps <= speed_mps <= traffic_max_speed_mps, got "
                f"{self.traffic_min_speed_mps}, {self.speed_mps}, {self.traffic_max_speed_mps}"
            )
        _nonneg(self, "speed_variation_frac")
        _pos(self, "speed_variation_tau_s")
        _nonneg(self, "lateral_wander_m")
        _pos(self, "lateral_wander_tau_s")
        _pos(self, "lateral_response_tau_s")
        _nonneg(self, "start_s_m")
        for n in ("length_m", "width_m", "chassis_top_m", "cab_length_m", "cab_top_m",
                  "deck_thickness_m"):
            _pos(self, n)
        _nonneg(self, "chassis_bottom_m")
        _fin(self, "deck_center_x_m")
        if self.speed_mps > MAX_TRUCK_SPEED_MPS + 1e-9:
            raise ValueError(
                f"truck.speed_mps: at most {MAX_TRUCK_SPEED_MPS * 3.6:.0f} km/h "
                f"({MAX_TRUCK_SPEED_MPS:.1f} m/s), got {self.speed_mps}"
            )
        if self.chassis_bottom_m >= self.chassis_top_m:
            raise ValueError("truck.chassis_bottom_m: must be below chassis_top_m")
        if self.cab_top_m >= self.deck.height_m - self.deck_thickness_m:
            raise ValueError("truck.cab_top_m: the cab must stay below the deck plate")
        if self.cab_length_m >= self.length_m:
            raise ValueError("truck.cab_length_m: must be shorter than length_m")


class GimbalMode(Enum):
    """How the camera is mounted."""

    STABILISED = "stabilised"  # 3-axis gimbal: pitch commanded, roll/yaw stabilised
    FIXED = "fixed"  # rigidly mounted at ``fixed_pitch_rad`` (the paper's Gazebo setup)


@dataclass(frozen=True)
class MultirotorConfig:
    """DJI Matrice 100 class vehicle flown in SDK velocity mode (paper Table 1).

    ``velocity_response`` selects how the velocity set-point is shaped before the loop:
    ``m100`` (default, none), ``px4`` or ``ardupilot`` (see :mod:`deckland.sim.velocity_response`).
    """

    SECTION: typing.ClassVar[str] = "multirotor"
    mass_kg: float = 2.4
    max_horizontal_speed_mps: float = 17.0
    max_vertical_speed_mps: float = 4.0
    max_tilt_rad: float = math.radians(35.0)
    max_yaw_rate_radps: float = math.radians(150.0)
    max_vertical_accel_mps2: float = 4.0
    max_jerk_mps3: float = 30.0
    velocity_gain_per_s: float = 2.5
    disturbance_observer_bandwidth_per_s: float = 1.0
    attitude_tau_s: float = 0.08
    yaw_tau_s: float = 0.15
    drag_quadratic_per_m: float = 0.015
    drag_linear_per_s: float = 0.05
    command_latency_s: float = 0.04
    initial_position_w_m: tuple[float, float, float] = (0.0, 0.0, 6.0)
    initial_yaw_rad: float = 0.0
    leg_half_span_m: float = 0.22
    leg_depth_m: float = 0.25
    body_radius_m: float = 0.5
    velocity_response: VelocityResponse = VelocityResponse.M100

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity_response", parse_velocity_response(
            self.velocity_response, "multirotor.velocity_response"))
        for n in ("mass_kg", "max_horizontal_speed_mps", "max_vertical_speed_mps",
                  "max_yaw_rate_radps", "max_vertical_accel_mps2", "max_jerk_mps3",
                  "velocity_gain_per_s", "attitude_tau_s", "yaw_tau_s", "leg_half_span_m",
                  "leg_depth_m", "body_radius_m"):
            _pos(self, n)
        for n in ("disturbance_observer_bandwidth_per_s", "drag_quadratic_per_m",
                  "drag_linear_per_s", "command_latency_s"):
            _nonneg(self, n)
        v = finite_float(self.max_tilt_rad, "multirotor.max_tilt_rad")
        if not 0.0 < v < math.radians(80.0):
            raise ValueError(f"multirotor.max_tilt_rad: must be in (0, 80) deg, got {v}")
        _vec(self, "initial_position_w_m", 3)
        _fin(self, "initial_yaw_rad")


@dataclass(frozen=True)
class GimbalConfig:
    """Camera gimbal (DJI Zenmuse X3 class) or a fixed mount."""

    SECTION: typing.ClassVar[str] = "gimbal"
    mode: GimbalMode = GimbalMode.STABILISED
    fixed_pitch_rad: float = math.radians(45.0)
    max_pitch_rate_radps: float = math.radians(120.0)
    min_pitch_rad: float = math.radians(-30.0)
    max_pitch_rad: float = math.radians(90.0)
    initial_pitch_rad: float = math.radians(90.0)
    angle_noise_rad: float = math.radians(0.1)

    def __post_init__(self) -> None:
        if not isinstance(self.mode, GimbalMode):
            raise TypeError(f"gimbal.mode: expected GimbalMode, got {self.mode!r}")
        _fin(self, "fixed_pitch_rad")
        _pos(self, "max_pitch_rate_radps")
        _fin(self, "min_pitch_rad")
        _fin(self, "max_pitch_rad")
        _nonneg(self, "angle_noise_rad")
        if not self.min_pitch_rad <= self.initial_pitch_rad <= self.max_pitch_rad:
            raise ValueError("gimbal.initial_pitch_rad: must lie in [min_pitch_rad, max_pitch_rad]")


def _default_camera() -> PinholeCamera:
    return PinholeCamera.from_diagonal_fov(640, 360, 94.0)


@dataclass(frozen=True)
class CameraConfig:
    """Camera intrinsics, mount and timing.

    Attributes:
        camera: Pinhole intrinsics (default 640 x 360, 94 deg diagonal: Zenmuse X3).
        b_t_c_m: Optical centre in the body frame (FLU), metres (below and ahead of the centre).
        rate_hz: Frame rate.
        latency_s: Delay from exposure to delivery to the controller.
    """

    SECTION: typing.ClassVar[str] = "camera"
    camera: PinholeCamera = field(default_factory=_default_camera)
    b_t_c_m: tuple[float, float, float] = (0.10, 0.0, -0.12)
    rate_hz: float = 30.0
    latency_s: float = 0.05

    def __post_init__(self) -> None:
        _vec(self, "b_t_c_m", 3)
        _pos(self, "rate_hz")
        _nonneg(self, "latency_s")


@dataclass(frozen=True)
class LaserConfig:
    """Three LightWare SF30-class point lasers: down, rolled left, rolled right (paper 3.2)."""

    SECTION: typing.ClassVar[str] = "lasers"
    rate_hz: float = 30.0
    latency_s: float = 0.01
    tilt_rad: float = math.radians(30.0)
    b_t_l_m: tuple[float, float, float] = (0.0, 0.0, -0.10)
    max_range_m: float = 50.0
    min_range_m: float = 0.2
    noise_sigma_m: float = 0.05
    dropout_probability: float = 0.02
    spurious_probability: float = 0.005

    def __post_init__(self) -> None:
        _pos(self, "rate_hz")
        _nonneg(self, "latency_s")
        _fin(self, "tilt_rad")
        _vec(self, "b_t_l_m", 3)
        _pos(self, "max_range_m")
        _nonneg(self, "min_range_m")
        _nonneg(self, "noise_sigma_m")
        _prob(self, "dropout_probability")
        _prob(self, "spurious_probability")


@dataclass(frozen=True)
class OdometryConfig:
    """Flight-controller state estimate (GPS + IMU + barometer)."""

    SECTION: typing.ClassVar[str] = "odometry"
    rate_hz: float = 50.0
    latency_s: float = 0.02
    position_drift_sigma_m: float = 1.0
    position_drift_tau_s: float = 120.0
    position_noise_sigma_m: float = 0.1
    velocity_noise_sigma_mps: float = 0.05
    attitude_noise_sigma_rad: float = math.radians(0.3)
    yaw_bias_sigma_rad: float = math.radians(2.0)
    baro_noise_sigma_m: float = 0.1

    def __post_init__(self) -> None:
        _pos(self, "rate_hz")
        _pos(self, "position_drift_tau_s")
        for n in ("latency_s", "position_drift_sigma_m", "position_noise_sigma_m",
                  "velocity_noise_sigma_mps", "attitude_noise_sigma_rad", "yaw_bias_sigma_rad",
                  "baro_noise_sigma_m"):
            _nonneg(self, n)


@dataclass(frozen=True)
class WindConfig:
    """Steady wind plus Dryden-type gusts (first-order shaped noise per axis)."""

    SECTION: typing.ClassVar[str] = "wind"
    steady_speed_mps: float = 0.0
    direction_rad: float = 0.0
    gust_sigma_mps: float = 0.0
    gust_length_scale_m: float = 50.0
    gust_vertical_fraction: float = 0.3

    def __post_init__(self) -> None:
        _nonneg(self, "steady_speed_mps")
        _fin(self, "direction_rad")
        _nonneg(self, "gust_sigma_mps")
        _pos(self, "gust_length_scale_m")
        _nonneg(self, "gust_vertical_fraction")


@dataclass(frozen=True)
class ImagingConfig:
    """Light and camera effects.

    Attributes:
        sun_elevation_rad: Sun elevation above the horizon.
        sun_azimuth_rad: Sun azimuth in ENU (0 = east, counter-clockwise).
        ambient_fraction: Light in shadow relative to full sun (shadow darkness).
        exposure: Gain on the scene brightness (1 = nominal).
        exposure_variation_frac: Slow random variation of the exposure (auto-exposure hunting).
        glare_probability: Chance that a trial has a specular glare on the deck.
        glare_strength: Peak grey-level increase of the glare (255 washes the pattern out).
        glare_radius_m: 1-sigma radius of the glare spot on the deck, metres.
        noise_sigma: Sensor noise standard deviation, grey levels.
        vignetting: Brightness loss at the image corners (0 = none).
        motion_blur: Whether to blur by the camera's motion during the exposure.
        exposure_time_s: Exposure time for the motion blur.
    """

    SECTION: typing.ClassVar[str] = "imaging"
    sun_elevation_rad: float = math.radians(55.0)
    sun_azimuth_rad: float = math.radians(135.0)
    ambient_fraction: float = 0.55
    exposure: float = 1.0
    exposure_variation_frac: float = 0.03
    glare_probability: float = 0.0
    glare_strength: float = 180.0
    glare_radius_m: float = 0.25
    noise_sigma: float = 2.0
    vignetting: float = 0.25
    motion_blur: bool = True
    exposure_time_s: float = 0.008

    def __post_init__(self) -> None:
        v = finite_float(self.sun_elevation_rad, "imaging.sun_elevation_rad")
        if not 0.0 < v <= math.pi / 2.0:
            raise ValueError(f"imaging.sun_elevation_rad: must be in (0, 90] deg, got {v}")
        _fin(self, "sun_azimuth_rad")
        _prob(self, "ambient_fraction")
        _pos(self, "exposure")
        _nonneg(self, "exposure_variation_frac")
        _prob(self, "glare_probability")
        _nonneg(self, "glare_strength")
        _pos(self, "glare_radius_m")
        _nonneg(self, "noise_sigma")
        _prob(self, "vignetting")
        _nonneg(self, "exposure_time_s")


@dataclass(frozen=True)
class ContactConfig:
    """Touchdown rules (magnets hold below these relative speeds)."""

    SECTION: typing.ClassVar[str] = "contact"
    max_vertical_speed_mps: float = 2.5
    max_horizontal_speed_mps: float = 1.5
    max_ground_speed_mps: float = 1.0

    def __post_init__(self) -> None:
        for n in ("max_vertical_speed_mps", "max_horizontal_speed_mps", "max_ground_speed_mps"):
            _pos(self, n)


@dataclass(frozen=True)
class SimConfig:
    """Everything a simulated trial needs.

    Attributes:
        physics_hz: Fixed physics rate (200-500 Hz).
        control_hz: Controller call rate; ``physics_hz / control_hz`` must be an integer, and so
            must ``physics_hz / rate_hz`` of every sensor.
    """

    SECTION: typing.ClassVar[str] = "sim"
    physics_hz: float = 300.0
    control_hz: float = 30.0
    world: WorldConfig = field(default_factory=WorldConfig)
    truck: TruckConfig = field(default_factory=TruckConfig)
    multirotor: MultirotorConfig = field(default_factory=MultirotorConfig)
    gimbal: GimbalConfig = field(default_factory=GimbalConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    lasers: LaserConfig = field(default_factory=LaserConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)

    def __post_init__(self) -> None:
        _pos(self, "physics_hz")
        _pos(self, "control_hz")
        self._check_curve_speed()
        if not 100.0 <= self.physics_hz <= 1000.0:
            raise ValueError(f"sim.physics_hz: must be in [100, 1000] Hz, got {self.physics_hz}")
        for name, rate in (
            ("sim.control_hz", self.control_hz),
            ("camera.rate_hz", self.camera.rate_hz),
            ("lasers.rate_hz", self.lasers.rate_hz),
            ("odometry.rate_hz", self.odometry.rate_hz),
        ):
            ratio = self.physics_hz / rate
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ValueError(
                    f"{name}: physics_hz / {name.split('.')[-1]} must be an integer >= 1, "
                    f"got {self.physics_hz} / {rate} = {ratio:.6g}"
                )

    def _check_curve_speed(self) -> None:
        """Refuse a configured speed above what the road's curves allow (named, with the limit)."""
        tr = self.truck
        limit = curve_speed_limit_mps(self.world, tr.max_lateral_accel_mps2)
        speeds = [("truck.speed_mps", tr.speed_mps)]
        if tr.traffic_accel_mps2 > 0.0:
            speeds.append(("truck.traffic_max_speed_mps", tr.traffic_max_speed_mps))
        for name, v in speeds:
            if v > limit + 1e-9:
                raise ValueError(
                    f"{name}: {v * 3.6:.1f} km/h ({v:.2f} m/s) exceeds the {limit * 3.6:.1f} km/h "
                    f"({limit:.2f} m/s) the road's tightest curve allows: v_max = sqrt(a_lat * "
                    f"R_min) with truck.max_lateral_accel_mps2 = {tr.max_lateral_accel_mps2:g} "
                    f"m/s^2 and R_min = {self.world.min_curve_radius_m:g} m "
                    f"({self.world.track_kind.value})"
                )

    @property
    def physics_dt_s(self) -> float:
        """Physics step, seconds."""
        return 1.0 / self.physics_hz

    def steps_per(self, rate_hz: float) -> int:
        """Physics steps per period of a process running at ``rate_hz``."""
        return round(self.physics_hz / rate_hz)


# ---------------------------------------------------------------------------------------------
# TOML loading


def _convert(value: Any, hint: Any, name: str) -> Any:
    """Convert a TOML value to the dataclass field type ``hint``."""
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TypeError(f"{name}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"{name}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise TypeError(f"{name}: expected true/false, got {value!r}")
        return value
    if isinstance(hint, type) and issubclass(hint, Enum):
        if isinstance(value, hint):
            return value
        try:
            return hint(value)
        except ValueError as exc:
            allowed = ", ".join(repr(m.value) for m in hint)
            raise ValueError(f"{name}: expected one of {allowed}, got {value!r}") from exc
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise TypeError(f"{name}: expected a list, got {value!r}")
        return tuple(float(v) for v in value)
    if origin in (types.UnionType, typing.Union):
        return value
    return value


def _build(cls: type[Any], table: dict[str, Any], prefix: str) -> Any:
    """Build dataclass ``cls`` from a (possibly partial) TOML table."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        fname = key
        for deg_suffix, rad_suffix in (("_deg", "_rad"), ("_degps", "_radps")):
            if key.endswith(deg_suffix) and key[: -len(deg_suffix)] + rad_suffix in names:
                fname = key[: -len(deg_suffix)] + rad_suffix
        if fname != key:
            if isinstance(value, list):
                value = [math.radians(float(v)) for v in value]
            elif isinstance(value, int | float) and not isinstance(value, bool):
                value = math.radians(float(value))
            else:
                raise TypeError(f"{prefix}{key}: expected a number, got {value!r}")
        if fname not in names:
            raise ValueError(f"{prefix}{key}: unknown field (known: {', '.join(sorted(names))})")
        hint = hints[fname]
        if fname == "camera" and cls is CameraConfig:
            kwargs[fname] = value if isinstance(value, PinholeCamera) else _camera_from(value)
        elif dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[fname] = _build(hint, value, f"{prefix}{key}.")  # type: ignore[arg-type]
        else:
            kwargs[fname] = _convert(value, hint, f"{prefix}{key}")
    return cls(**kwargs)


def _camera_from(table: Any) -> PinholeCamera:
    if not isinstance(table, dict):
        raise TypeError(f"camera.camera: expected a table, got {table!r}")
    t = dict(table)
    width = int(t.pop("width_px", 640))
    height = int(t.pop("height_px", 360))
    if "diagonal_fov_deg" in t:
        fov = float(t.pop("diagonal_fov_deg"))
        if t:
            raise ValueError(
                f"camera.camera: give either diagonal_fov_deg or fx/fy/cx/cy, got {sorted(t)}"
            )
        return PinholeCamera.from_diagonal_fov(width, height, fov)
    dist = tuple(float(v) for v in t.pop("distortion", (0.0,) * 5))
    cam = PinholeCamera(
        width, height, float(t.pop("fx_px")), float(t.pop("fy_px")),
        float(t.pop("cx_px", width / 2.0)), float(t.pop("cy_px", height / 2.0)),
        dist,  # type: ignore[arg-type]
    )
    if t:
        raise ValueError(f"camera.camera: unknown keys {sorted(t)}")
    return cam


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def load_sim_config(path: str | Path | None = None, **overrides: Any) -> SimConfig:
    """Read a :class:`SimConfig` from TOML, then apply keyword overrides.

    Args:
        path: TOML file (tables ``[world]``, ``[truck]``, ``[truck.deck]``, ``[multirotor]``,
            ``[gimbal]``, ``[camera]``, ``[camera.camera]``, ``[lasers]``, ``[odometry]``,
            ``[wind]``, ``[imaging]``, ``[contact]`` and top-level ``physics_hz``,
            ``control_hz``); missing keys keep the defaults. None: defaults only.
        **overrides: ``section__field=value`` (e.g. ``truck__speed_mps=8.0``,
            ``truck__deck__side_m=1.5``, ``wind__direction_deg=90``) or ``section={...}``
            tables, or top-level ``physics_hz=...``.

    Returns:
        The validated configuration.

    Raises:
        ValueError: On an unknown key or an invalid value (the message names the field).
        TypeError: On a value of the wrong type.
        FileNotFoundError: If ``path`` does not exist.
    """
    table: dict[str, Any] = {}
    if path is not None:
        with Path(path).open("rb") as fh:
            table = tomllib.load(fh)
    extra: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = key.split("__")
        node = extra
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    table = _merge(table, extra)
    return typing.cast(SimConfig, _build(SimConfig, table, ""))
