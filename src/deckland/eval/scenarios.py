"""Scenario families sampled from a seed: the conditions one trial is flown in.

A :class:`Scenario` holds the sampled physical conditions (vehicle speed, wind, sun, glare,
noise, latency, distractors); :meth:`Scenario.sim_overrides` turns it into keyword overrides of
:func:`deckland.sim.config.load_sim_config`. Sampling is a pure function of ``(family, seed)``.

Families (ranges are uniform unless stated; ``FAMILIES`` holds the numbers):

* ``indoor``: the paper's indoor trials (19 at 5-10 km/h, 17 landed): 5-10 km/h, no wind, no
  sun (diffuse light: no shadows, no glare), small exposure changes, low noise.
* ``outdoor``: the paper's MBZIRC-style outdoor trials (22 at 15 km/h, 19 landed; the three
  failures were sun reflections that hid the pattern): 15 km/h with a human driver's few-percent
  speed variation, sun anywhere 20-80 deg above the horizon, exposure 0.8-1.2, a specular glare
  in 20 % of trials, light wind (0-4 m/s steady, gusts 0-1 m/s), command latency 20-80 ms.
* ``stress``: beyond the paper: 15-25 km/h on the figure 8 (its 18 m curves allow at most
  ``sqrt(3 m/s^2 * 18 m)`` = 7.35 m/s = 26.5 km/h at the default lateral-acceleration bound;
  the driver's speed variation is capped there), wind 0-8 m/s with 0.5-2.5 m/s gusts, strong
  glare in half of the trials, exposure 0.6-1.4, latency 50-150 ms, noisier lasers and images,
  more distractor markings, a driver varying speed by 5-10 %.
* ``highway``: beyond the paper: the endless highway (:mod:`deckland.sim.highway`: straights
  joined by 300 m curves) at 30-60 km/h in traffic (a seeded profile accelerating and braking at
  0.5 m/s^2 between speeds drawn in 30-60 km/h; the start speed drawn there too); sun, glare,
  wind, latency and noise as ``outdoor``; distractor markings at the outdoor density along the
  longer road. The mission is told nothing of the vehicle's speed (no prior).
* ``faults``: an ``outdoor`` trial (the same conditions as ``outdoor`` for the same seed) plus
  one fault injected in the simulator's sensors or actuators (:mod:`deckland.sim.faults`):
  trial ``i`` of a campaign gets the ``i mod 18``-th fault of :class:`FaultName` (equal counts),
  a single trial flown by seed alone the ``seed mod 18``-th; the fault's start, duration and
  parameters are sampled from ``(seed, fault)``, so a campaign trial is replayed by its seed and
  fault name (:func:`sample_fault_for`).

A campaign can fix the vehicle's speed for any family (:func:`fixed_speed_overrides`,
``deckland campaign --speed-kmh``); :func:`family_speed_limit_kmh` is what the family's road
allows.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from deckland.sim.faults import FaultName, FaultSpec, parse_fault_name, sample_fault

#: Salt that separates scenario sampling from the trial's simulation streams.
_SCENARIO_SALT = 0x5CE7A210
#: Salt of a fault's sampling (its start, duration, parameters), apart from the scenario's.
_FAULT_SALT = 0xFA0175
#: The family whose trials carry an injected fault.
FAULT_FAMILY = "faults"


@dataclass(frozen=True)
class FamilySpec:
    """Sampling ranges of one family; each ``(low, high)`` is sampled uniformly."""

    description: str
    truck_speed_kmh: tuple[float, float]
    speed_variation_frac: tuple[float, float]
    wind_speed_mps: tuple[float, float]
    gust_sigma_mps: tuple[float, float]
    sun_elevation_deg: tuple[float, float]
    ambient_fraction: tuple[float, float]
    exposure: tuple[float, float]
    glare_probability: float
    glare_strength: tuple[float, float]
    image_noise_sigma: tuple[float, float]
    laser_noise_sigma_m: tuple[float, float]
    laser_dropout_probability: tuple[float, float]
    command_latency_s: tuple[float, float]
    distractor_count: tuple[int, int]
    track_kind: str = "figure8"
    traffic_accel_mps2: float = 0.0
    traffic_speed_kmh: tuple[float, float] = (0.0, 0.0)


#: The highway family's road and ground (equal to ``configs/highway.toml``'s ``[world]``).
HIGHWAY_WORLD: dict[str, Any] = {
    "world__track_kind": "highway",
    "world__road_width_m": 7.0,
    "world__ground_px_per_m": 30.0,
    "world__ground_margin_m": 35.0,
    "world__highway_curve_radius_m": 300.0,
    "world__highway_curve_angle_rad": math.radians(12.0),
    "world__highway_straight_m": 50.0,
}

FAMILIES: dict[str, FamilySpec] = {
    "indoor": FamilySpec(
        description="5-10 km/h, no wind, diffuse light (no sun, shadows or glare)",
        truck_speed_kmh=(5.0, 10.0),
        speed_variation_frac=(0.0, 0.03),
        wind_speed_mps=(0.0, 0.0),
        gust_sigma_mps=(0.0, 0.0),
        sun_elevation_deg=(90.0, 90.0),
        ambient_fraction=(1.0, 1.0),
        exposure=(0.9, 1.1),
        glare_probability=0.0,
        glare_strength=(0.0, 0.0),
        image_noise_sigma=(1.0, 2.0),
        laser_noise_sigma_m=(0.02, 0.05),
        laser_dropout_probability=(0.0, 0.02),
        command_latency_s=(0.02, 0.06),
        distractor_count=(10, 30),
    ),
    "outdoor": FamilySpec(
        description="15 km/h, sun 20-80 deg, glare in 20% of trials, light wind",
        truck_speed_kmh=(15.0, 15.0),
        speed_variation_frac=(0.02, 0.05),
        wind_speed_mps=(0.0, 4.0),
        gust_sigma_mps=(0.0, 1.0),
        sun_elevation_deg=(20.0, 80.0),
        ambient_fraction=(0.4, 0.7),
        exposure=(0.8, 1.2),
        glare_probability=0.2,
        glare_strength=(80.0, 200.0),
        image_noise_sigma=(1.5, 3.0),
        laser_noise_sigma_m=(0.03, 0.06),
        laser_dropout_probability=(0.01, 0.04),
        command_latency_s=(0.02, 0.08),
        distractor_count=(20, 50),
    ),
    "stress": FamilySpec(
        description="15-25 km/h on the figure 8, wind to 8 m/s with gusts, strong glare, long "
        "latency",
        truck_speed_kmh=(15.0, 25.0),
        speed_variation_frac=(0.05, 0.10),
        wind_speed_mps=(0.0, 8.0),
        gust_sigma_mps=(0.5, 2.5),
        sun_elevation_deg=(15.0, 85.0),
        ambient_fraction=(0.3, 0.7),
        exposure=(0.6, 1.4),
        glare_probability=0.5,
        glare_strength=(150.0, 255.0),
        image_noise_sigma=(2.0, 5.0),
        laser_noise_sigma_m=(0.05, 0.10),
        laser_dropout_probability=(0.02, 0.08),
        command_latency_s=(0.05, 0.15),
        distractor_count=(40, 80),
    ),
}


# The highway: outdoor's light, wind, noise and latency; its own road, speeds and markings.
FAMILIES["highway"] = dataclasses.replace(
    FAMILIES["outdoor"],
    description="endless highway (300 m curves), 30-60 km/h in traffic (+-0.5 m/s^2), "
    "outdoor light and wind, no speed prior",
    truck_speed_kmh=(30.0, 60.0),
    speed_variation_frac=(0.0, 0.02),
    distractor_count=(40, 95),
    track_kind="highway",
    traffic_accel_mps2=0.5,
    traffic_speed_kmh=(30.0, 60.0),
)
FAMILIES[FAULT_FAMILY] = dataclasses.replace(
    FAMILIES["outdoor"],
    description="outdoor plus one injected sensor/actuator fault per trial (round-robin)",
)


def fault_for_trial(trial: int) -> FaultName:
    """The fault of campaign trial ``trial`` (round-robin over :class:`FaultName`)."""
    order = list(FaultName)
    return order[int(trial) % len(order)]


def sample_fault_for(family: str, seed: int, *, trial: int | None = None,
                     fault: str | FaultName | None = None) -> FaultSpec | None:
    """The fault a trial of ``family`` flies with (None outside the ``faults`` family).

    Args:
        family: Scenario family.
        seed: Trial seed (>= 0).
        trial: Campaign trial index: picks the fault round-robin (:func:`fault_for_trial`);
            without it the fault is the ``seed mod 18``-th.
        fault: A fixed fault name instead (``--fault``).

    Raises:
        ValueError: On an unknown fault name, or a fault asked for outside the faults family.
    """
    if family != FAULT_FAMILY:
        if fault is not None:
            raise ValueError(
                f"fault: only the {FAULT_FAMILY!r} family injects faults, got family {family!r}")
        return None
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    if fault is not None:
        name = parse_fault_name(fault)
    elif trial is not None:
        name = fault_for_trial(trial)
    else:
        name = list(FaultName)[seed % len(FaultName)]
    index = list(FaultName).index(name)
    rng = np.random.default_rng(np.random.SeedSequence([seed, _FAULT_SALT, index]))
    return sample_fault(name, rng)


@dataclass(frozen=True)
class Scenario:
    """One trial's sampled conditions (SI units; angles in radians)."""

    family: str
    truck_speed_mps: float
    speed_variation_frac: float
    wind_speed_mps: float
    wind_direction_rad: float
    gust_sigma_mps: float
    sun_elevation_rad: float
    sun_azimuth_rad: float
    ambient_fraction: float
    exposure: float
    glare: bool
    glare_strength: float
    image_noise_sigma: float
    laser_noise_sigma_m: float
    laser_dropout_probability: float
    command_latency_s: float
    distractor_count: int
    track_kind: str = "figure8"
    traffic_accel_mps2: float = 0.0
    traffic_min_speed_mps: float = 0.0
    traffic_max_speed_mps: float = 0.0

    def sim_overrides(self) -> dict[str, Any]:
        """Keyword overrides for :func:`deckland.sim.config.load_sim_config`."""
        out = self._common_overrides()
        if self.track_kind == "highway":
            out.update(HIGHWAY_WORLD)
        if self.traffic_accel_mps2 > 0.0:
            out["truck__traffic_accel_mps2"] = self.traffic_accel_mps2
            out["truck__traffic_min_speed_mps"] = self.traffic_min_speed_mps
            out["truck__traffic_max_speed_mps"] = self.traffic_max_speed_mps
        return out

    def _common_overrides(self) -> dict[str, Any]:
        return {
            "truck__speed_mps": self.truck_speed_mps,
            "truck__speed_variation_frac": self.speed_variation_frac,
            "wind__steady_speed_mps": self.wind_speed_mps,
            "wind__direction_rad": self.wind_direction_rad,
            "wind__gust_sigma_mps": self.gust_sigma_mps,
            "imaging__sun_elevation_rad": self.sun_elevation_rad,
            "imaging__sun_azimuth_rad": self.sun_azimuth_rad,
            "imaging__ambient_fraction": self.ambient_fraction,
            "imaging__exposure": self.exposure,
            "imaging__glare_probability": 1.0 if self.glare else 0.0,
            "imaging__glare_strength": self.glare_strength,
            "imaging__noise_sigma": self.image_noise_sigma,
            "lasers__noise_sigma_m": self.laser_noise_sigma_m,
            "lasers__dropout_probability": self.laser_dropout_probability,
            "multirotor__command_latency_s": self.command_latency_s,
            "world__distractor_count": self.distractor_count,
        }

    def as_row(self) -> dict[str, Any]:
        """Flat columns for the results table (``scn_`` prefix)."""
        return {f"scn_{k}": v for k, v in asdict(self).items()}


def family_names() -> list[str]:
    """The known family names."""
    return sorted(FAMILIES)


def sample_scenario(family: str, seed: int) -> Scenario:
    """Sample a scenario of ``family`` from ``seed`` (deterministic).

    Raises:
        ValueError: If the family is unknown or the seed negative.
    """
    spec = FAMILIES.get(family)
    if spec is None:
        raise ValueError(f"family: unknown family {family!r} (known: {', '.join(family_names())})")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, _SCENARIO_SALT]))

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])

    glare = bool(rng.random() < spec.glare_probability)
    lo, hi = spec.distractor_count
    return Scenario(
        family=family,
        truck_speed_mps=u(spec.truck_speed_kmh) / 3.6,
        speed_variation_frac=u(spec.speed_variation_frac),
        wind_speed_mps=u(spec.wind_speed_mps),
        wind_direction_rad=float(rng.uniform(-math.pi, math.pi)),
        gust_sigma_mps=u(spec.gust_sigma_mps),
        sun_elevation_rad=math.radians(u(spec.sun_elevation_deg)),
        sun_azimuth_rad=float(rng.uniform(-math.pi, math.pi)),
        ambient_fraction=u(spec.ambient_fraction),
        exposure=u(spec.exposure),
        glare=glare,
        glare_strength=u(spec.glare_strength) if glare else 0.0,
        image_noise_sigma=u(spec.image_noise_sigma),
        laser_noise_sigma_m=u(spec.laser_noise_sigma_m),
        laser_dropout_probability=u(spec.laser_dropout_probability),
        command_latency_s=u(spec.command_latency_s),
        distractor_count=int(rng.integers(lo, hi + 1)),
        track_kind=spec.track_kind,
        traffic_accel_mps2=spec.traffic_accel_mps2,
        traffic_min_speed_mps=spec.traffic_speed_kmh[0] / 3.6,
        traffic_max_speed_mps=spec.traffic_speed_kmh[1] / 3.6,
    )


def fixed_speed_overrides(speed_kmh: float) -> dict[str, Any]:
    """Overrides that fix the vehicle's nominal speed (and switch any traffic profile off).

    Raises:
        ValueError: If the speed is not finite or negative (the message names it).
    """
    v = float(speed_kmh)
    if not math.isfinite(v) or v < 0.0:
        raise ValueError(f"speed_kmh: must be a finite speed >= 0 km/h, got {speed_kmh!r}")
    return {"truck__speed_mps": v / 3.6, "truck__traffic_accel_mps2": 0.0}


def family_speed_limit_kmh(family: str) -> float:
    """The highest vehicle speed the family's road allows, km/h.

    That of its tightest curve at the default lateral-acceleration bound.

    Raises:
        ValueError: If the family is unknown.
    """
    from deckland.sim.config import (
        DEFAULT_MAX_LATERAL_ACCEL_MPS2,
        curve_speed_limit_mps,
        load_sim_config,
    )

    spec = FAMILIES.get(family)
    if spec is None:
        raise ValueError(f"family: unknown family {family!r} (known: {', '.join(family_names())})")
    world = load_sim_config(**(HIGHWAY_WORLD if spec.track_kind == "highway" else {})).world
    return 3.6 * curve_speed_limit_mps(world, DEFAULT_MAX_LATERAL_ACCEL_MPS2)
