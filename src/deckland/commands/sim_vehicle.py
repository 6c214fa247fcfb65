"""``deckland sim-vehicle``: the embedded simulator served as a MAVLink vehicle and IP camera."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path
from types import FrameType

from deckland.eval.scenarios import family_names, sample_scenario
from deckland.eval.trial import TrialSetup, build_setup
from deckland.sim.config import load_sim_config

DEFAULT_MAVLINK = "tcpin:127.0.0.1:5760"
DEFAULT_CAMERA = "http://127.0.0.1:8554/camera.mjpg"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sim-vehicle`` subcommand."""
    p = sub.add_parser(
        "sim-vehicle",
        help="run the simulator as a MAVLink vehicle (PX4 or ArduPilot) with an MJPEG camera",
        description=(
            "Serve the embedded world as a MAVLink autopilot (PX4 or ArduPilot behaviour) and "
            "its camera as an MJPEG stream over HTTP, on the wall clock. The scenario is the "
            "one `deckland fly --family NAME --seed N` flies. Ground truth goes to --out."
        ),
    )
    p.add_argument("--dialect", choices=["px4", "ardupilot"], default="px4",
                   help="autopilot to behave like (default px4)")
    p.add_argument("--mavlink", default=DEFAULT_MAVLINK,
                   help=f"pymavlink connection string to serve (default {DEFAULT_MAVLINK})")
    p.add_argument("--camera-url", default=DEFAULT_CAMERA,
                   help=f"MJPEG URL to serve, or 'none' (default {DEFAULT_CAMERA})")
    p.add_argument("--external-autopilot", metavar="URL",
                   help="take the vehicle's state from this PX4/ArduPilot SITL and provide only "
                        "the world (proxy between --mavlink and it)")
    p.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    p.add_argument("--family", help="scenario family (as deckland fly --family)")
    p.add_argument("--speed-kmh", type=float, help="vehicle speed, km/h (default 15)")
    p.add_argument("--config", type=Path, help="simulator scenario TOML")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="world seconds per wall second (default 1)")
    p.add_argument("--start", choices=["ground", "hovering"], default="ground",
                   help="landed and disarmed, or hovering in position hold (default ground)")
    p.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (32 bytes or hex)")
    p.add_argument("--require-signing", action="store_true",
                   help="drop unsigned messages (needs --signing-key)")
    p.add_argument("--duration-s", type=float, help="end the flight after this world time, s")
    p.add_argument("--no-truck", action="store_true",
                   help="a world without the truck (e.g. standing in for an external autopilot)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--out", type=Path, help="folder for the truth log (log.parquet)")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    if not (math.isfinite(args.speedup) and 0.0 < args.speedup <= 100.0):
        raise ValueError(f"--speedup: must be in (0, 100], got {args.speedup}")
    if args.duration_s is not None and not (math.isfinite(args.duration_s)
                                            and args.duration_s > 0):
        raise ValueError(f"--duration-s: must be a positive number, got {args.duration_s}")
    if args.family is not None and args.family not in family_names():
        raise ValueError(f"--family: must be one of {family_names()}, got {args.family!r}")
    if args.speed_kmh is not None and not (math.isfinite(args.speed_kmh)
                                           and 0.0 <= args.speed_kmh <= 50.0):
        raise ValueError(f"--speed-kmh: must be in [0, 50], got {args.speed_kmh}")
    if args.require_signing and args.signing_key is None:
        raise ValueError("--require-signing: needs --signing-key")
    if ":" not in args.mavlink and not args.mavlink.startswith("/dev/"):
        raise ValueError(f"--mavlink: not a pymavlink connection string: {args.mavlink!r}")


def vehicle_setup(family: str | None, seed: int, speed_kmh: float | None,
                  config: Path | None, velocity_response: str | None) -> TrialSetup:
    """The scenario exactly as ``deckland fly [--family F] --seed N [--speed-kmh V]`` builds it.

    Args:
        family: Scenario family (None: the default scenario).
        seed: Trial seed.
        speed_kmh: Vehicle speed override, km/h.
        config: Simulator TOML.
        velocity_response: The dialect's ``multirotor.velocity_response`` preset (None: keep).
    """
    overrides: dict[str, object] = {}
    if family is not None:
        overrides.update(sample_scenario(family, seed).sim_overrides())
    if speed_kmh is not None:
        overrides["truck__speed_mps"] = speed_kmh / 3.6
    if velocity_response is not None:
        overrides["multirotor__velocity_response"] = velocity_response
    return build_setup(load_sim_config(config, **overrides))


def run(args: argparse.Namespace) -> int:
    """Serve the vehicle until the flight ends; print the truth summary."""
    from deckland.adapters.mavlink.link import load_signing_key
    from deckland.adapters.sim_vehicle.dialect import dialect_spec
    from deckland.adapters.sim_vehicle.session import SessionOptions, run_session

    _check(args)
    spec = dialect_spec(args.dialect)
    response = spec.velocity_response if args.external_autopilot is None else None
    setup = vehicle_setup(args.family, args.seed, args.speed_kmh, args.config, response)
    key = load_signing_key(args.signing_key) if args.signing_key is not None else None
    camera = None if str(args.camera_url).lower() == "none" else str(args.camera_url)
    opts = SessionOptions(
        spec=spec, mavlink_url=args.mavlink, camera_url=camera,
        external_autopilot_url=args.external_autopilot, start=args.start,
        speedup=float(args.speedup), duration_s=args.duration_s, signing_key=key,
        require_signing=bool(args.require_signing), out=args.out, truck=not args.no_truck,
    )

    stop_requests: list[int] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop_requests.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        t0 = time.perf_counter()
        summary, report = run_session(setup, args.seed, opts, lambda: bool(stop_requests))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if not args.json:
        print(f"sim-vehicle: {summary['outcome']} after {summary['sim_time_s']:.1f} s world time "
              f"({time.perf_counter() - t0:.1f} s wall); ignored/dropped: {report['counters']}")
    else:
        sys.stdout.write(json.dumps(summary) + "\n")
    return 0
