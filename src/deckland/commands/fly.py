"""``deckland fly``: one landing mission on the embedded simulator, with its report and video.

With ``--connect URL`` the same mission flies a MAVLink vehicle instead (PX4, ArduPilot or
``deckland sim-vehicle``) through :mod:`deckland.adapters`; the real-time loop lives there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

from deckland.commands._onboard import add_onboard_arguments, onboard_options
from deckland.commands._progress import ProgressBar
from deckland.eval.flight_report import write_log, write_report_png, write_video
from deckland.eval.scenarios import (
    FAULT_FAMILY,
    fixed_speed_overrides,
    sample_fault_for,
    sample_scenario,
)
from deckland.eval.stage_profile import (
    dominant_stage,
    format_stage_table,
    stage_table,
    trial_stage_frame,
)
from deckland.eval.trial import Method, build_setup, run_trial, with_onboard_options
from deckland.mission.config import MissionConfig, load_mission_config
from deckland.sim.config import load_sim_config
from deckland.sim.faults import fault_names
from deckland.sim.stages import StageTimer
from deckland.sim.velocity_response import VelocityResponse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``fly`` subcommand."""
    p = sub.add_parser(
        "fly",
        help="fly one landing on the simulator (MBZIRC 2017, 15 km/h by default)",
        description=(
            "Fly one mission on the embedded simulator: hover over the road, detect the passing "
            "vehicle, catch up, land on its deck by visual servoing. Writes report.png, "
            "camera.mp4 and log.parquet into --out."
        ),
    )
    p.add_argument("--config", type=Path, help="simulator scenario TOML (configs/mbzirc2017.toml)")
    p.add_argument("--mission", type=Path, help="mission parameters TOML (configs/mission.toml)")
    p.add_argument(
        "--speed-kmh", type=float,
        help="fix the vehicle's speed, km/h (default 15; no traffic profile); at most what the "
        "road's curves allow (figure 8: 26.5 km/h, highway: 108 km/h)",
    )
    p.add_argument(
        "--family",
        help="fly the scenario a campaign of this family samples for --seed (replays its trial)",
    )
    p.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    p.add_argument(
        "--fault",
        help=f"with --family {FAULT_FAMILY}: the fault to inject (default: the seed's); one of "
        + ", ".join(fault_names()),
    )
    p.add_argument("--method", choices=[m.value for m in Method], default="ibvs")
    add_onboard_arguments(p)
    p.add_argument(
        "--duration-s", type=float,
        help="time limit, s: simulated (default: room for one retry); with --connect the wall "
             "clock (default: until landed or released)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/fly"), help="output folder")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--no-video", action="store_true", help="do not record camera.mp4")
    p.add_argument(
        "--profile",
        action="store_true",
        help="time each stage per control tick (render, sensors, detect, mission, physics, "
        "logging; CPU time) and print p50/p99 by mission state",
    )
    g = p.add_argument_group(
        "companion flight (MAVLink)",
        "fly a PX4 / ArduPilot vehicle or deckland sim-vehicle instead of the embedded simulator",
    )
    g.add_argument("--connect", metavar="URL",
                   help="pymavlink connection string of the autopilot (udpin:, udpout:, tcp:, "
                        "serial device), e.g. tcp:127.0.0.1:5760 or udpin:127.0.0.1:14540")
    g.add_argument("--camera", metavar="SOURCE",
                   help="OpenCV video source: device index, file, RTSP/HTTP URL or GStreamer "
                        "pipeline (e.g. http://127.0.0.1:8554/camera.mjpg)")
    g.add_argument("--calibration", type=Path, metavar="FILE",
                   help="camera calibration (ROS camera_info YAML or OpenCV FileStorage)")
    g.add_argument("--arm-and-takeoff", action="store_true",
                   help="let deckland arm, take off and switch to OFFBOARD/GUIDED itself "
                        "(otherwise the pilot must)")
    g.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex characters)")
    g.add_argument("--source-system", type=int, default=1,
                   help="our MAVLink system id (default 1)")
    g.add_argument("--heartbeat-timeout-s", type=float, default=10.0,
                   help="how long to wait for the autopilot's HEARTBEAT, s (default 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fly, write the artifacts, print the summary."""
    if args.connect is not None:
        return run_connected(args)
    companion_only = ("camera", "calibration", "signing_key")
    given = [f"--{n.replace('_', '-')}" for n in companion_only if getattr(args, n) is not None]
    if args.arm_and_takeoff:
        given.append("--arm-and-takeoff")
    if given:
        raise ValueError(f"{', '.join(given)}: only with --connect URL")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    overrides: dict[str, object] = {}
    fault = None
    if args.fault is not None and args.family != FAULT_FAMILY:
        raise ValueError(f"--fault: needs --family {FAULT_FAMILY}, got --family {args.family}")
    if args.family is not None:
        overrides.update(sample_scenario(args.family, args.seed).sim_overrides())
        try:
            fault = sample_fault_for(args.family, args.seed, fault=args.fault)
        except ValueError as exc:
            raise ValueError(f"--fault: {exc}") from None
    if args.speed_kmh is not None:
        if not (math.isfinite(args.speed_kmh) and args.speed_kmh >= 0.0):
            raise ValueError(f"--speed-kmh: must be a finite speed >= 0, got {args.speed_kmh}")
        overrides.update(fixed_speed_overrides(args.speed_kmh))
    onboard = onboard_options(args)
    if onboard.velocity_response is not VelocityResponse.M100:
        overrides["multirotor__velocity_response"] = onboard.velocity_response
    try:
        sim = load_sim_config(args.config, **overrides)
    except ValueError as exc:  # above the road's curve limit: name the option
        if args.speed_kmh is not None and str(exc).startswith("truck.speed_mps:"):
            raise ValueError(f"--speed-kmh: {exc}") from None
        raise
    mission = load_mission_config(args.mission) if args.mission else MissionConfig()
    setup = with_onboard_options(
        build_setup(sim, mission),
        onboard.compute_latency_s, onboard.compute_slowdown, onboard.compensate_latency,
    )
    if fault is not None:
        setup = dataclasses.replace(setup, fault=fault)
    bar = ProgressBar("flying", enabled=not args.json)
    timer = StageTimer() if args.profile else None
    run_ = run_trial(
        setup,
        args.seed,
        Method(args.method),
        duration_s=args.duration_s,
        record_video=not args.no_video,
        progress=bar.fraction,
        stage_timer=timer,
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    log_path = write_log(run_, out / "log.parquet")
    report = write_report_png(run_, out / "report.png")
    video = None if args.no_video else write_video(run_, out / "camera.mp4")
    r = run_.result

    def f(x: float | None, unit: str) -> str:
        return "n/a" if x is None else f"{x:.2f} {unit}"

    print(f"outcome:                  {r.outcome.value} (mission state {r.mission_state})")
    print(f"time from first detection to touchdown: {f(r.time_to_land_s, 's')}")
    print(f"touchdown offset from deck centre:      {f(r.touchdown_offset_m, 'm')}")
    print(f"relative speed at touchdown:            {f(r.touchdown_rel_speed_mps, 'm/s')}")
    print(f"tries:                    {r.tries}")
    if r.fault is not None:
        fr = r.fault
        window = (f"t={fr.start_s:.2f}-{fr.end_s:.2f} s" if fr.start_s is not None
                  and fr.end_s is not None else "never started")
        print(f"fault:                    {fr.name} ({fr.params or 'no parameters'}), {window}, "
              f"mission {fr.state_at_start} -> {fr.state_at_end}")
    print(f"vehicle speed:            {r.truck_speed_mps * 3.6:.1f} km/h, seed {r.seed}")
    rtf = r.sim_time_s / r.wall_time_s if r.wall_time_s > 0 else float("nan")
    print(f"simulated {r.sim_time_s:.1f} s in {r.wall_time_s:.1f} s wall ({rtf:.1f}x real time)")
    print(f"report: {report}")
    print(f"video:  {video if video is not None else '(none)'}")
    print(f"log:    {log_path}")
    if timer is not None:
        table = stage_table(trial_stage_frame(run_, timer))
        print("stage timings (CPU time per control tick, this machine):")
        print(format_stage_table(table))
        print(f"dominant stage: {dominant_stage(table)}")
    if args.json:
        print(json.dumps(r.summary()))
    return 0


def run_connected(args: argparse.Namespace) -> int:
    """``deckland fly --connect``: the mission over MAVLink; writes the log and the report."""
    from deckland.adapters.fly_connect import ConnectOptions, fly_connected
    from deckland.eval.flight_report import write_telemetry_report_png

    if args.duration_s is not None and not args.duration_s > 0:
        raise ValueError(f"--duration-s: must be > 0, got {args.duration_s}")
    if not 1 <= args.source_system <= 255:
        raise ValueError(f"--source-system: must be in [1, 255], got {args.source_system}")
    if not args.heartbeat_timeout_s > 0:
        raise ValueError(f"--heartbeat-timeout-s: must be > 0, got {args.heartbeat_timeout_s}")
    if args.config is not None or args.family is not None or args.speed_kmh is not None:
        raise ValueError("--config, --family, --speed-kmh: simulator options, not with --connect")
    flight = fly_connected(
        ConnectOptions(
            url=args.connect, camera=args.camera, calibration=args.calibration,
            mission=args.mission, arm_and_takeoff=args.arm_and_takeoff,
            signing_key=args.signing_key, source_system=args.source_system,
            duration_s=args.duration_s, heartbeat_timeout_s=args.heartbeat_timeout_s,
        )
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    df = flight.to_dataframe()
    log_path = out / "log.parquet"
    df.to_parquet(log_path, index=False)
    summary = flight.summary()
    ttl = summary["time_to_land_s"]
    title = (
        f"deckland fly --connect {args.connect}: {summary['outcome']}"
        f" ({summary['release_reason']}), time to land "
        f"{'n/a' if ttl is None else f'{ttl:.2f}'} s"
    )
    report = write_telemetry_report_png(
        df, out / "report.png", title=title,
        hover_point_w_m=flight.mission_config.hover_point_w_m,
    )
    r = flight.result
    detail = f": {r.detail}" if r.detail else ""
    print(f"outcome:                  {summary['outcome']} (mission state "
          f"{summary['mission_state']}, supervisor {r.reason.value}{detail})")
    print(f"time from first detection to touchdown: {'n/a' if ttl is None else f'{ttl:.2f} s'}")
    print(f"tries:                    {summary['tries']}")
    print(f"link:                     {r.link_counters}")
    if r.rejected_commands:
        print(f"commands not accepted:    {r.rejected_commands}")
    print(f"report: {report}")
    print(f"log:    {log_path}")
    if args.json:
        print(json.dumps(summary))
    return 0
