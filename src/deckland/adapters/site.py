"""What the mission must know of a real flight's site, in the autopilot's frames: ``[site]``.

The ``[site]`` table of the mission TOML gives the hover point and the road direction in the
autopilot's LOCAL_NED frame, the hover height, the deck, the sensor mounting (body FRD), the
camera calibration and the vehicle's limits. Its defaults describe the simulated vehicle's
default site (``deckland sim-vehicle`` with no options: the scenario ``eval.trial.build_setup(
load_sim_config())`` composes), so flying it needs no file; a unit test holds them equal.

Keys (degrees and km/h only here, converted once):

========================  ======================================================================
``hover_north_m``         hover point, LOCAL_NED north, m
``hover_east_m``          hover point, LOCAL_NED east, m
``road_course_deg``       direction of travel at the hover point, clockwise from north, deg
``hover_height_m``        hover height above the ground (LOCAL_NED origin level), m
``deck_height_m``         deck surface above the road, m
``deck_circle_diameter_m``  outer circle of the deck's pattern, m
``laser_tilt_deg``        roll of the side lasers from the down laser, deg
``laser_position_frd_m``  laser origin in body FRD, m
``laser_sensor_ids``      DISTANCE_SENSOR ids of the down, left and right lasers
``laser_mapping``         ``"id"`` or ``"orientation"``
``camera_position_frd_m`` camera optical centre in body FRD, m
``calibration``           calibration file (ROS camera_info YAML / OpenCV), relative to the TOML
``camera_*``              or inline intrinsics: ``width_px``, ``height_px``, ``fx_px``, ``fy_px``,
                          ``cx_px``, ``cy_px`` (OpenCV convention), ``distortion`` (5 numbers)
``road_map_ne_m``          the road's centreline, ``[[north, east], ...]`` LOCAL_NED m in the
                          direction of travel (the known track map; ``[]``: none)
``road_map_closed``       whether that road is a loop (the figure 8)
``max_horizontal_speed_mps``, ``max_vertical_speed_mps``, ``max_yaw_rate_deg_s``: vehicle limits
``control_hz``            mission control rate (set-points are streamed at it, >= 10 Hz)
``autopilot_response``    ``"auto"`` (default): the mission is told the velocity-step response of
                          the recognised autopilot's default tuning (PX4 or ArduPilot SITL,
                          issue 9's figures); ``"mission"``: keep the mission TOML's
                          ``[response]`` values (for a vehicle tuned otherwise)
========================  ======================================================================
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deckland._validate import finite_float, positive_float
from deckland.adapters.mavlink.telemetry import LaserMapping, TelemetryConfig
from deckland.adapters.video.calibration import load_calibration
from deckland.camera import OPENCV_TO_CAMERA_PX, PinholeCamera
from deckland.frames import frd_to_flu, yaw_enu_from_ned
from deckland.mission.config import MissionConfig

#: Mission keys the site sets: giving them elsewhere in the TOML is an error.
SITE_OWNED_MISSION_KEYS = (
    "hover_point_w_m", "road_direction_rad", "hover_height_m", "ground_height_w_m",
    "deck_height_m", "deck_circle_diameter_m", "laser_tilt_rad", "laser_mount_z_m",
    "max_horizontal_speed_mps", "max_vertical_speed_mps", "max_yaw_rate_radps",
    "road_map_w_m", "road_map_closed",
)


@functools.lru_cache(maxsize=1)
def default_road_map_ne_m() -> tuple[tuple[float, float], ...]:
    """The simulated vehicle's default site's road (its figure 8), LOCAL_NED ``(north, east)``."""
    from deckland.sim.config import load_sim_config
    from deckland.sim.knowledge import road_map_points, static_knowledge

    pts = road_map_points(static_knowledge(load_sim_config()).track)
    return tuple((y, x) for x, y in pts)  # ENU (east, north) -> NED (north, east)


#: Values of ``[site] autopilot_response``.
AUTOPILOT_RESPONSE_CHOICES = ("auto", "mission")


@dataclass(frozen=True)
class SiteConfig:
    """The ``[site]`` table (defaults: the simulated vehicle's default site).

    Attributes are as in the module docstring; angles are stored in radians.
    """

    hover_north_m: float = -10.405880899790658
    hover_east_m: float = 9.177124344467707
    road_course_rad: float = math.radians(-41.409622109270856)
    hover_height_m: float = 5.0
    deck_height_m: float = 1.5
    deck_circle_diameter_m: float = 1.0
    laser_tilt_rad: float = math.radians(30.0)
    laser_position_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.10)
    laser_sensor_ids: tuple[int, int, int] = (0, 1, 2)
    laser_mapping: LaserMapping = LaserMapping.ID
    camera_position_frd_m: tuple[float, float, float] = (0.10, 0.0, 0.12)
    camera: PinholeCamera = field(
        default_factory=lambda: PinholeCamera.from_diagonal_fov(640, 360, 94.0)
    )
    max_horizontal_speed_mps: float = 17.0
    max_vertical_speed_mps: float = 4.0
    max_yaw_rate_radps: float = math.radians(150.0)
    control_hz: float = 30.0
    autopilot_response: str = "auto"
    road_map_ne_m: tuple[tuple[float, float], ...] = field(default_factory=default_road_map_ne_m)
    road_map_closed: bool = True

    def __post_init__(self) -> None:
        for name in ("hover_north_m", "hover_east_m", "road_course_rad"):
            finite_float(getattr(self, name), f"site.{name}")
        for name in ("hover_height_m", "deck_height_m", "deck_circle_diameter_m",
                     "max_horizontal_speed_mps", "max_vertical_speed_mps",
                     "max_yaw_rate_radps"):
            positive_float(getattr(self, name), f"site.{name}")
        tilt = finite_float(self.laser_tilt_rad, "site.laser_tilt_rad")
        if not 0.0 <= tilt < math.pi / 2:
            raise ValueError(f"site.laser_tilt_deg: must be in [0, 90), got {math.degrees(tilt)}")
        for name in ("laser_position_frd_m", "camera_position_frd_m"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or len(v) != 3:
                raise ValueError(f"site.{name}: expected [x, y, z], got {v!r}")
            for i, x in enumerate(v):
                finite_float(x, f"site.{name}[{i}]")
        hz = positive_float(self.control_hz, "site.control_hz")
        if not 10.0 <= hz <= 200.0:
            raise ValueError(f"site.control_hz: must be in [10, 200] Hz, got {hz}")
        if not isinstance(self.road_map_ne_m, tuple):
            raise TypeError(f"site.road_map_ne_m: expected [[north, east], ...], got "
                            f"{self.road_map_ne_m!r}")
        for i, pt in enumerate(self.road_map_ne_m):
            if not isinstance(pt, tuple) or len(pt) != 2:
                raise ValueError(f"site.road_map_ne_m[{i}]: expected [north, east], got {pt!r}")
            finite_float(pt[0], f"site.road_map_ne_m[{i}][0]")
            finite_float(pt[1], f"site.road_map_ne_m[{i}][1]")
        self.telemetry_config()  # checks the laser ids
        if self.autopilot_response not in AUTOPILOT_RESPONSE_CHOICES:
            raise ValueError(
                f"site.autopilot_response: expected one of {', '.join(AUTOPILOT_RESPONSE_CHOICES)}"
                f", got {self.autopilot_response!r}"
            )

    def telemetry_config(self) -> TelemetryConfig:
        """The telemetry decoder's laser mapping."""
        return TelemetryConfig(laser_sensor_ids=self.laser_sensor_ids,
                               laser_mapping=self.laser_mapping)

    @property
    def b_t_c_m(self) -> tuple[float, float, float]:
        """Camera optical centre in deckland's body frame (FLU), metres."""
        v = frd_to_flu(self.camera_position_frd_m)
        return float(v[0]), float(v[1]), float(v[2])

    def mission_config(self, base: MissionConfig | None = None) -> MissionConfig:
        """``base`` with the site's map, deck, mounting and limits (in ENU/FLU)."""
        b = base if base is not None else MissionConfig()
        laser_flu = frd_to_flu(self.laser_position_frd_m)
        return dataclasses.replace(
            b,
            hover_point_w_m=(float(self.hover_east_m), float(self.hover_north_m)),
            road_direction_rad=yaw_enu_from_ned(self.road_course_rad),
            hover_height_m=float(self.hover_height_m),
            ground_height_w_m=0.0,
            deck_height_m=float(self.deck_height_m),
            deck_circle_diameter_m=float(self.deck_circle_diameter_m),
            laser_tilt_rad=float(self.laser_tilt_rad),
            laser_mount_z_m=float(laser_flu[2]),
            max_horizontal_speed_mps=float(self.max_horizontal_speed_mps),
            max_vertical_speed_mps=float(self.max_vertical_speed_mps),
            max_yaw_rate_radps=float(self.max_yaw_rate_radps),
            road_map_w_m=tuple((float(e), float(n)) for n, e in self.road_map_ne_m),
            road_map_closed=bool(self.road_map_closed),
        )

    @classmethod
    def from_mapping(cls, table: dict[str, Any], base_dir: Path | None = None,
                     source: str = "[site]") -> SiteConfig:
        """Build from a TOML ``[site]`` table.

        Raises:
            ValueError: On an unknown key or a bad value, naming it.
            TypeError: On a value of the wrong type, naming it.
        """
        kw: dict[str, Any] = {}
        cam: dict[str, Any] = {}
        for key, value in table.items():
            label = f"{source}: {key}"
            if key == "road_course_deg":
                kw["road_course_rad"] = math.radians(_num(value, label))
            elif key == "laser_tilt_deg":
                kw["laser_tilt_rad"] = math.radians(_num(value, label))
            elif key == "max_yaw_rate_deg_s":
                kw["max_yaw_rate_radps"] = math.radians(_num(value, label))
            elif key in ("laser_position_frd_m", "camera_position_frd_m"):
                if not isinstance(value, list) or len(value) != 3:
                    raise TypeError(f"{label}: expected [x, y, z], got {value!r}")
                kw[key] = tuple(_num(v, label) for v in value)
            elif key == "laser_sensor_ids":
                if not isinstance(value, list) or len(value) != 3 or not all(
                    isinstance(v, int) and not isinstance(v, bool) for v in value
                ):
                    raise TypeError(f"{label}: expected three integer ids, got {value!r}")
                kw[key] = tuple(value)
            elif key == "laser_mapping":
                try:
                    kw[key] = LaserMapping(value)
                except ValueError as exc:
                    raise ValueError(f"{label}: expected 'id' or 'orientation', got {value!r}"
                                     ) from exc
            elif key == "calibration":
                if not isinstance(value, str):
                    raise TypeError(f"{label}: expected a file name, got {value!r}")
                p = Path(value)
                if base_dir is not None and not p.is_absolute():
                    p = base_dir / p
                kw["camera"] = load_calibration(p)
            elif key == "road_map_ne_m":
                if not isinstance(value, list) or not all(
                    isinstance(v, list) and len(v) == 2 for v in value
                ):
                    raise TypeError(f"{label}: expected [[north, east], ...], got {value!r}")
                kw[key] = tuple((_num(v[0], label), _num(v[1], label)) for v in value)
            elif key == "road_map_closed":
                if not isinstance(value, bool):
                    raise TypeError(f"{label}: expected true/false, got {value!r}")
                kw[key] = value
            elif key == "autopilot_response":
                if not isinstance(value, str):
                    raise TypeError(f"{label}: expected 'auto' or 'mission', got {value!r}")
                kw[key] = value
            elif key.startswith("camera_"):
                cam[key[len("camera_"):]] = value
            elif key in ("hover_north_m", "hover_east_m", "hover_height_m", "deck_height_m",
                         "deck_circle_diameter_m", "max_horizontal_speed_mps",
                         "max_vertical_speed_mps", "control_hz"):
                kw[key] = _num(value, label)
            else:
                raise ValueError(f"{label}: unknown key (see deckland.adapters.site)")
        if cam:
            if "camera" in kw:
                raise ValueError(f"{source}: give either calibration or camera_* keys, not both")
            kw["camera"] = _inline_camera(cam, source)
        return cls(**kw)


def _num(value: Any, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{label}: expected a number, got {value!r}")
    return float(value)


def _inline_camera(cam: dict[str, Any], source: str) -> PinholeCamera:
    known = {"width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "distortion"}
    unknown = set(cam) - known
    if unknown:
        raise ValueError(f"{source}: unknown keys {sorted('camera_' + k for k in unknown)}")
    missing = known - {"distortion"} - set(cam)
    if missing:
        raise ValueError(f"{source}: inline camera needs {sorted('camera_' + k for k in missing)}")
    dist = cam.get("distortion", [0.0] * 5)
    if not isinstance(dist, list) or len(dist) != 5:
        raise TypeError(f"{source}: camera_distortion: expected 5 numbers, got {dist!r}")
    for k in ("width_px", "height_px"):
        if isinstance(cam[k], bool) or not isinstance(cam[k], int):
            raise TypeError(f"{source}: camera_{k}: expected an integer, got {cam[k]!r}")
    try:
        return PinholeCamera(
            cam["width_px"], cam["height_px"], _num(cam["fx_px"], "camera_fx_px"),
            _num(cam["fy_px"], "camera_fy_px"),
            _num(cam["cx_px"], "camera_cx_px") + OPENCV_TO_CAMERA_PX,
            _num(cam["cy_px"], "camera_cy_px") + OPENCV_TO_CAMERA_PX,
            tuple(_num(d, "camera_distortion") for d in dist),  # type: ignore[arg-type]
        )
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from exc


def load_fly_config(path: str | Path | None) -> tuple[MissionConfig, SiteConfig]:
    """The mission and site of ``deckland fly --connect --mission FILE`` (defaults if None).

    Raises:
        ValueError: On invalid TOML, an unknown key, or a site-owned key set outside ``[site]``.
        OSError: If the file cannot be read.
    """
    if path is None:
        site = SiteConfig()
        return site.mission_config(), site
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: invalid TOML: {exc}") from exc
    site_table = data.pop("site", {})
    if not isinstance(site_table, dict):
        raise ValueError(f"{p}: [site] must be a table")
    flat = {k for v in data.values() if isinstance(v, dict) for k in v} | {
        k for k, v in data.items() if not isinstance(v, dict)
    }
    owned = {k for k in flat if k in SITE_OWNED_MISSION_KEYS or (
        k.endswith(("_deg", "_degps", "_kmh")) and _base(k) in SITE_OWNED_MISSION_KEYS)}
    if owned:
        raise ValueError(
            f"{p}: {sorted(owned)} describe the site: set them in [site] (its keys are in "
            "deckland.adapters.site)"
        )
    base = MissionConfig.from_mapping(data, str(p))
    site = SiteConfig.from_mapping(site_table, p.parent, f"{p} [site]")
    return site.mission_config(base), site


def _base(key: str) -> str:
    for suf, rep in (("_degps", "_radps"), ("_deg", "_rad"), ("_kmh", "_mps")):
        if key.endswith(suf):
            return key[: -len(suf)] + rep
    return key
