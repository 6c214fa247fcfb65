"""``deckland fly --connect``: the composition root of a companion flight.

Builds the link (with signing), waits for the autopilot, opens the camera, builds the same
:class:`~deckland.mission.controller.MissionController` as simulated trials do (behind
:class:`~deckland.mission.controller.MissionPilot`) from the mission TOML and its ``[site]``,
runs :class:`~deckland.adapters.mavlink.session.FlightSession` and turns its records into the
per-tick DataFrame and the ``--json`` summary. No ground truth exists here: truth-derived keys
are None.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from deckland.adapters.mavlink.dialect import Dialect
from deckland.adapters.mavlink.link import MavlinkLink, load_signing_key
from deckland.adapters.mavlink.session import FlightSession, SessionConfig, SessionResult
from deckland.adapters.site import SiteConfig, load_fly_config
from deckland.adapters.video.calibration import load_calibration
from deckland.adapters.video.capture import VideoSource
from deckland.adapters.video.undistort import UndistortingTracker, ideal_camera
from deckland.messages import DeckDetection
from deckland.mission.config import MissionConfig
from deckland.mission.controller import DeckTrackerLike, MissionController, MissionPilot
from deckland.mission.recording import RecordingTracker
from deckland.sim.velocity_response import RESPONSE_FIGURES, VelocityResponse
from deckland.vision import DeckTracker

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConnectOptions:
    """Options of ``deckland fly --connect``.

    Attributes:
        url: pymavlink connection string of the autopilot.
        camera: Video source (device index, file, URL, GStreamer pipeline), or None.
        calibration: Camera calibration file overriding the site's camera.
        mission: Mission TOML (with its ``[site]``), or None for the defaults.
        arm_and_takeoff: Let deckland arm and take off.
        signing_key: MAVLink 2 signing key file, or None.
        source_system: Our MAVLink system id.
        duration_s: Stop after this long, s (None: until landed or released).
        heartbeat_timeout_s: How long to wait for the autopilot's HEARTBEAT, s.
    """

    url: str
    camera: str | None = None
    calibration: Path | None = None
    mission: Path | None = None
    arm_and_takeoff: bool = False
    signing_key: Path | None = None
    source_system: int = 1
    duration_s: float | None = None
    heartbeat_timeout_s: float = 10.0


@dataclass
class ConnectedFlight:
    """Everything a companion flight produced."""

    result: SessionResult
    mission_config: MissionConfig
    site: SiteConfig
    detections: list[DeckDetection]
    mission_state: str
    tries: int
    t0_s: float

    def to_dataframe(self) -> pd.DataFrame:
        """One row per tick: observations, commands, set-points, mission telemetry."""
        return pd.DataFrame.from_records(self.result.records)

    def first_detection_t_s(self) -> float | None:
        """Exposure time of the first deck detection, s from the session start."""
        if not self.detections:
            return None
        t = float(self.detections[0].t_s) - self.t0_s
        return t if math.isfinite(t) else None

    def summary(self) -> dict[str, Any]:
        """The ``deckland fly --json`` object (truth-derived keys None)."""
        r = self.result
        first = self.first_detection_t_s()
        landed = r.outcome.value == "landed"
        ttl = (
            r.touchdown_t_s - first
            if landed and first is not None and r.touchdown_t_s is not None else None
        )
        return {
            "outcome": r.outcome.value,
            "time_to_land_s": ttl,
            "touchdown_offset_m": None,
            "touchdown_rel_speed_mps": None,
            "first_detection_t_s": first,
            "tries": self.tries,
            "sim_time_s": None,
            "wall_time_s": r.wall_time_s,
            "seed": None,
            "truck_speed_mps": None,
            "release_reason": r.reason.value,
            "mission_state": self.mission_state,
        }


def build_mission(
    mission_cfg: MissionConfig, site: SiteConfig
) -> tuple[MissionPilot, RecordingTracker]:
    """The mission as simulated trials build it, with undistorted detections."""
    inner: DeckTrackerLike = DeckTracker()
    if site.camera.has_distortion:
        inner = UndistortingTracker(inner, site.camera)
    tracker = RecordingTracker(inner)
    mission = MissionController(mission_cfg, ideal_camera(site.camera), site.b_t_c_m, tracker)
    return MissionPilot(mission), tracker


def with_dialect_response(mission_cfg: MissionConfig, dialect: Dialect) -> MissionConfig:
    """The mission told the velocity-step response of ``dialect``'s default tuning.

    The figures are those the simulated vehicle's presets reproduce (issue 9: PX4 SIH and
    ArduPilot copter SITL answering a 2 m/s step from hover), used by the mission to
    pre-compensate its commands (:mod:`deckland.control.response`); the servo's depth-scheduled
    gains are scaled down by the mission for the slower response (``guidance_params``), as in
    simulated trials with the same preset.
    """
    preset = VelocityResponse.PX4 if dialect.is_px4 else VelocityResponse.ARDUPILOT
    fig = RESPONSE_FIGURES[preset]
    return dataclasses.replace(
        mission_cfg,
        velocity_response_tau_s=fig.rise_time_s,
        velocity_response_gain=fig.steady_gain,
    )


def fly_connected(opts: ConnectOptions) -> ConnectedFlight:
    """Fly one companion mission; see :class:`ConnectOptions`.

    Raises:
        MavlinkConnectionError: If the link cannot be opened or no autopilot answers.
        VideoSourceError: If the camera cannot be opened.
        ValueError: On a bad option or configuration file (naming it).
    """
    mission_cfg, site = load_fly_config(opts.mission)
    if opts.calibration is not None:
        site = dataclasses.replace(site, camera=load_calibration(opts.calibration))
    key = load_signing_key(opts.signing_key) if opts.signing_key is not None else None
    t0 = time.monotonic()

    def clock() -> float:
        return time.monotonic() - t0

    link = MavlinkLink(opts.url, source_system=opts.source_system, signing_key=key, clock=clock)
    camera: VideoSource | None = None
    try:
        lock, initial = link.wait_for_autopilot(opts.heartbeat_timeout_s)
        if site.autopilot_response == "auto":
            mission_cfg = with_dialect_response(mission_cfg, lock.dialect)
            _LOG.info("velocity response of the %s default tuning: tau %.2f s, gain %.2f",
                      lock.dialect.autopilot.value, mission_cfg.velocity_response_tau_s,
                      mission_cfg.velocity_response_gain)
        pilot, tracker = build_mission(mission_cfg, site)
        if opts.camera is not None:
            camera = VideoSource(opts.camera, clock)
        session = FlightSession(
            link, lock, pilot, camera=camera,
            config=SessionConfig(
                control_hz=site.control_hz, duration_s=opts.duration_s,
                arm_and_takeoff=opts.arm_and_takeoff, takeoff_height_m=site.hover_height_m,
            ),
            telemetry=site.telemetry_config(), initial=initial, clock=clock,
        )
        result = session.run()
    finally:
        if camera is not None:
            camera.close()
        link.close()
    _LOG.info("link counters: %s", result.link_counters)
    _LOG.info("telemetry counters: %s", result.telemetry_counters)
    return ConnectedFlight(
        result=result, mission_config=mission_cfg, site=site, detections=tracker.detections,
        mission_state=pilot.mission.state.value, tries=int(pilot.mission.tries), t0_s=0.0,
    )
