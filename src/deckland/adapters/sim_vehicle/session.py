"""One run of ``deckland sim-vehicle``: build the world, open the servers, fly, write the log.

:func:`run_session` is the composition root of the simulated vehicle: the scenario's world, the
autopilot core of the dialect (or an external SITL autopilot behind a proxy), the MAVLink link,
the MJPEG camera server; it returns the truth summary (the ``deckland fly --json`` keys) and a
report of what was ignored or dropped.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deckland.adapters.sim_vehicle.autopilot import Autopilot
from deckland.adapters.sim_vehicle.dialect import DialectSpec, FlightMode
from deckland.adapters.sim_vehicle.link import MavlinkLink
from deckland.adapters.sim_vehicle.mjpeg import MjpegServer
from deckland.adapters.sim_vehicle.server import ClockOptions, SimVehicleServer
from deckland.adapters.sim_vehicle.world import StartMode, VehicleWorld
from deckland.eval.trial import TrialSetup

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SessionOptions:
    """Everything ``deckland sim-vehicle`` was asked for (validated by the command).

    Attributes:
        spec: Dialect behaviour.
        mavlink_url: Connection string served to the companion.
        camera_url: MJPEG URL (None: no camera, nothing rendered).
        external_autopilot_url: SITL autopilot to take the vehicle's state from (None: own).
        start: ``ground`` or ``hovering``.
        speedup: World seconds per wall second.
        duration_s: World time limit, seconds (None: none).
        signing_key: MAVLink 2 signing key (None: no signing).
        require_signing: Drop unsigned messages.
        out: Folder for the truth log (None: not written).
        truck: False: a world without the truck (a stand-in autopilot in tests).
    """

    spec: DialectSpec
    mavlink_url: str
    camera_url: str | None
    external_autopilot_url: str | None
    start: str
    speedup: float
    duration_s: float | None
    signing_key: bytes | None
    require_signing: bool
    out: Path | None
    truck: bool = True


def make_autopilot(spec: DialectSpec, world_start: StartMode) -> Autopilot:
    """The autopilot core for a start mode (hovering: armed, in position hold)."""
    if world_start is StartMode.HOVERING:
        return Autopilot(spec, armed=True, mode=FlightMode.HOLD)
    return Autopilot(spec, mode=FlightMode.HOLD if spec.dialect.value == "px4"
                     else FlightMode.MANUAL)


def run_session(setup: TrialSetup, seed: int, opts: SessionOptions,
                should_stop: Callable[[], bool]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Fly one session; returns ``(summary, report)``.

    Raises:
        ValueError: If a server cannot be opened (naming the option).
    """
    start = StartMode(opts.start)
    cpu0 = time.process_time()
    camera = MjpegServer(opts.camera_url) if opts.camera_url is not None else None
    link: MavlinkLink | None = None
    try:
        link = MavlinkLink(opts.mavlink_url, signing_key=opts.signing_key,
                           require_signing=opts.require_signing)
        sink = camera.publish if camera is not None else None
        wanted = (lambda: camera.hub.clients > 0) if camera is not None else None
        if opts.external_autopilot_url is not None:
            from deckland.adapters.sim_vehicle.proxy import ExternalAutopilotProxy

            world = VehicleWorld(setup, seed, None, start=StartMode.GROUND, frame_sink=sink,
                                 frame_wanted=wanted, truck_present=opts.truck)
            if camera is not None:
                camera.start()
            proxy = ExternalAutopilotProxy(world, link, opts.external_autopilot_url,
                                           ClockOptions(opts.speedup, opts.duration_s))
            try:
                proxy.run(should_stop)
            finally:
                proxy.close()
            wall, report = proxy.wall_time_s, proxy.extra_report()
        else:
            ap = make_autopilot(opts.spec, start)
            world = VehicleWorld(setup, seed, ap, start=start, frame_sink=sink,
                                 frame_wanted=wanted, truck_present=opts.truck)
            if start is StartMode.HOVERING:
                ap.hold_here(world.estimated_state())
            if camera is not None:
                camera.start()
            server = SimVehicleServer(world, ap, link,
                                      ClockOptions(opts.speedup, opts.duration_s))
            server.run(should_stop)
            wall, report = server.wall_time_s, server.extra_report()
    finally:
        if link is not None:
            link.close()
        if camera is not None:
            camera.close()
    summary = world.summary(wall)
    report["frames_rendered"] = world.frames_rendered
    report["cpu_s"] = time.process_time() - cpu0  # all threads (loop, camera server)
    report["cpu_fraction_of_core"] = report["cpu_s"] / wall if wall > 0 else math.nan
    report["end"] = world.end.value if world.end is not None else None
    if opts.out is not None:
        opts.out.mkdir(parents=True, exist_ok=True)
        world.to_dataframe().to_parquet(opts.out / "log.parquet")
        (opts.out / "summary.json").write_text(json.dumps(
            {"summary": summary, "report": _jsonable(report)}, indent=1))
    return summary, report


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
