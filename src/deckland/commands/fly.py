"""``deckland fly``: one landing mission on the embedded simulator, with its report and video."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from deckland.commands._onboard import add_onboard_arguments, onboard_options
from deckland.commands._progress import ProgressBar
from deckland.eval.flight_report import write_log, write_report_png, write_video
from deckland.eval.scenarios import sample_scenario
from deckland.eval.trial import Method, build_setup, run_trial, with_onboard_options
from deckland.mission.config import MissionConfig, load_mission_config
from deckland.sim.config import load_sim_config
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
    p.add_argument("--speed-kmh", type=float, help="vehicle speed, km/h (default 15)")
    p.add_argument(
        "--family",
        help="fly the scenario a campaign of this family samples for --seed (replays its trial)",
    )
    p.add_argument("--seed", type=int, default=0, help="trial seed (default 0)")
    p.add_argument("--method", choices=[m.value for m in Method], default="ibvs")
    add_onboard_arguments(p)
    p.add_argument(
        "--duration-s", type=float, help="simulated time limit, s (default: room for one retry)"
    )
    p.add_argument("--out", type=Path, default=Path("runs/fly"), help="output folder")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--no-video", action="store_true", help="do not record camera.mp4")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fly, write the artifacts, print the summary."""
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    overrides: dict[str, object] = {}
    if args.family is not None:
        overrides.update(sample_scenario(args.family, args.seed).sim_overrides())
    if args.speed_kmh is not None:
        if not 0.0 <= args.speed_kmh <= 50.0:
            raise ValueError(f"--speed-kmh: must be in [0, 50], got {args.speed_kmh}")
        overrides["truck__speed_mps"] = args.speed_kmh / 3.6
    onboard = onboard_options(args)
    if onboard.velocity_response is not VelocityResponse.M100:
        overrides["multirotor__velocity_response"] = onboard.velocity_response
    sim = load_sim_config(args.config, **overrides)
    mission = load_mission_config(args.mission) if args.mission else MissionConfig()
    setup = with_onboard_options(
        build_setup(sim, mission),
        onboard.compute_latency_s, onboard.compute_slowdown, onboard.compensate_latency,
    )
    bar = ProgressBar("flying", enabled=not args.json)
    run_ = run_trial(
        setup,
        args.seed,
        Method(args.method),
        duration_s=args.duration_s,
        record_video=not args.no_video,
        progress=bar.fraction,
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
    print(f"vehicle speed:            {r.truck_speed_mps * 3.6:.1f} km/h, seed {r.seed}")
    rtf = r.sim_time_s / r.wall_time_s if r.wall_time_s > 0 else float("nan")
    print(f"simulated {r.sim_time_s:.1f} s in {r.wall_time_s:.1f} s wall ({rtf:.1f}x real time)")
    print(f"report: {report}")
    print(f"video:  {video if video is not None else '(none)'}")
    print(f"log:    {log_path}")
    if args.json:
        print(json.dumps(r.summary()))
    return 0
