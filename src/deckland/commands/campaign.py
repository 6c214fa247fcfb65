"""``deckland campaign``: hundreds of seeded trials of a scenario family, with statistics."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import pandas as pd

from deckland.commands._onboard import add_onboard_arguments, onboard_options
from deckland.commands._progress import ProgressBar
from deckland.eval.campaign import DaskExecutor, Executor, LocalExecutor, run_campaign
from deckland.eval.report import (
    campaign_summary,
    fault_summary,
    write_campaign_report,
    write_speed_sweep,
)
from deckland.eval.scenarios import FAMILIES, FAULT_FAMILY, family_names, family_speed_limit_kmh
from deckland.eval.trial import Method, ScenarioTrial
from deckland.sim.faults import fault_names, parse_fault_name
from deckland.sim.velocity_response import VelocityResponse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``campaign`` subcommand."""
    p = sub.add_parser(
        "campaign",
        help="Monte Carlo campaign of a scenario family (resumable; local or Dask)",
        description=(
            "Run N seeded trials of a scenario family; results stream to OUT/parts and "
            "OUT/results.parquet, with OUT/report.md and plots. Re-running the same command "
            "resumes without redoing finished trials. Families: "
            + "; ".join(f"{k}: {v.description}" for k, v in sorted(FAMILIES.items()))
        ),
    )
    p.add_argument("--family", required=True, help=f"one of {', '.join(family_names())}")
    p.add_argument("--trials", type=int, required=True, help="number of trials (>= 1)")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument("--method", choices=[m.value for m in Method], default="ibvs")
    p.add_argument(
        "--fault",
        help=f"with --family {FAULT_FAMILY}: inject this fault in every trial (default: "
        "round-robin over all faults); one of " + ", ".join(fault_names()),
    )
    add_onboard_arguments(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    where.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    p.add_argument(
        "--duration-s", type=float, help="simulated time limit, s (default: room for one retry)"
    )
    speed = p.add_mutually_exclusive_group()
    speed.add_argument(
        "--speed-kmh", type=float,
        help="fix the vehicle's nominal speed, km/h, for any family (no traffic profile); "
        "at most what the family's road allows (figure 8: 26.5 km/h, highway: 108 km/h)",
    )
    speed.add_argument(
        "--speeds-kmh", type=parse_speeds_kmh, metavar="V1,V2,...",
        help="fixed speeds, km/h, cycled over the trials (trial i flies speed i mod n), for a "
        "success-against-speed sweep in one folder, e.g. 5,10,15,20,25,30,35,40,45,50,55,60",
    )
    p.add_argument(
        "--compare", type=Path, action="append", default=[], metavar="DIR",
        help="another campaign folder (e.g. the other method's) whose results.parquet joins "
        "this one's in the success-against-speed plot (speed_sweep.png); repeatable",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/campaign-FAMILY-METHOD)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=run)


def parse_speeds_kmh(text: str) -> tuple[float, ...]:
    """``--speeds-kmh``: comma-separated speeds, km/h (argparse type)."""
    try:
        out = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"--speeds-kmh: expected comma-separated numbers, got {text!r}") from exc
    if not out:
        raise argparse.ArgumentTypeError(f"--speeds-kmh: no speed given in {text!r}")
    return out


def checked_speeds_kmh(
    family: str, speed_kmh: float | None, speeds_kmh: tuple[float, ...] | None
) -> tuple[float, ...]:
    """The fixed speeds of a campaign (empty: the family's own), checked against the road.

    Each must be finite, >= 0 and within the family road's curve limit.

    Raises:
        ValueError: On a negative or non-finite speed, or one above the road's limit (the
            message names the option, the speed and the limit).
    """
    name = "--speed-kmh" if speed_kmh is not None else "--speeds-kmh"
    speeds = (speed_kmh,) if speed_kmh is not None else tuple(speeds_kmh or ())
    limit = family_speed_limit_kmh(family)
    for v in speeds:
        if not math.isfinite(v) or v < 0.0:
            raise ValueError(f"{name}: speeds must be finite and >= 0 km/h, got {v}")
        if v > limit + 1e-9:
            raise ValueError(
                f"{name}: {v:g} km/h exceeds the {limit:.1f} km/h the {family} family's road "
                "allows (v_max = sqrt(a_lat * R_min) at 3 m/s^2 lateral acceleration)"
            )
    return speeds


def with_compared(df: pd.DataFrame, method: str, folders: list[Path]) -> pd.DataFrame:
    """This campaign's rows joined by those of the ``--compare`` folders (for the speed plot).

    Raises:
        ValueError: If a folder holds no readable ``results.parquet`` (named).
    """
    frames = [df if "method" in df else df.assign(method=method)]
    for folder in folders:
        path = Path(folder) / "results.parquet"
        try:
            frames.append(pd.read_parquet(path))
        except (OSError, ValueError) as exc:
            raise ValueError(f"--compare: cannot read {path}: {exc}") from exc
    return pd.concat(frames, ignore_index=True)


def run(args: argparse.Namespace) -> int:
    """Run or resume the campaign and write its report."""
    if args.family not in FAMILIES:
        raise ValueError(
            f"--family: unknown family {args.family!r} (known: {', '.join(family_names())})"
        )
    if args.trials < 1:
        raise ValueError(f"--trials: must be >= 1, got {args.trials}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    if args.fault is not None:
        if args.family != FAULT_FAMILY:
            raise ValueError(f"--fault: needs --family {FAULT_FAMILY}, got --family {args.family}")
        try:
            parse_fault_name(args.fault)
        except ValueError as exc:
            raise ValueError(f"--fault: {exc}") from None
    speeds = checked_speeds_kmh(args.family, args.speed_kmh, args.speeds_kmh)
    onboard = onboard_options(args)
    if args.duration_s is not None and not args.duration_s > 0:
        raise ValueError(f"--duration-s: must be > 0, got {args.duration_s}")
    executor: Executor
    if args.scheduler:
        executor = DaskExecutor(args.scheduler)
    else:
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
        if workers < 1:
            raise ValueError(f"--workers: must be >= 1, got {workers}")
        executor = LocalExecutor(workers)
    out: Path = args.out or Path("runs") / f"campaign-{args.family}-{args.method}"
    fn = ScenarioTrial(
        args.family, args.method, args.duration_s, onboard.velocity_response.value,
        onboard.compute_latency_s, onboard.compute_slowdown, onboard.compensate_latency,
        args.fault, speeds,
    )
    manifest: dict[str, object] = {
        "family": args.family, "method": args.method, "duration_s": args.duration_s
    }
    if speeds:
        manifest["speeds_kmh"] = list(speeds)
    # only non-default options enter the manifest (older campaign folders stay resumable)
    if onboard.velocity_response is not VelocityResponse.M100:
        manifest["velocity_response"] = onboard.velocity_response.value
    if onboard.compute_latency_s > 0.0:
        manifest["compute_latency_s"] = onboard.compute_latency_s
    if onboard.compute_slowdown is not None:
        manifest["compute_slowdown"] = onboard.compute_slowdown
    if not onboard.compensate_latency:
        manifest["compensate_latency"] = False
    if args.fault is not None:
        manifest["fault"] = args.fault
    bar = ProgressBar(f"campaign {args.family}/{args.method}", enabled=not args.json)
    df = run_campaign(fn, args.trials, args.seed, out, manifest, executor, bar.count)
    title = (
        f"deckland campaign: {args.family}, {args.method}, {args.trials} trials, seed {args.seed}"
    )
    report = write_campaign_report(df, out, title)
    sweep = write_speed_sweep(with_compared(df, args.method, args.compare), out, title)
    report.write_text(report.read_text() + "\n" + sweep.read_text())
    s = campaign_summary(df)
    t = s["time_to_land_s"]

    def f(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.2f}"

    print(
        f"{s['landed']}/{s['trials']} landed ({100 * s['success_rate']:.1f}%), "
        f"time to land median {f(t['median'])} s (p10 {f(t['p10'])}, p90 {f(t['p90'])})"
    )
    print("outcomes: " + ", ".join(f"{k} {v}" for k, v in s["by_outcome"].items()))
    print(f"results: {out / 'results.parquet'}\nreport:  {report}")
    if args.json:
        keys = ("trials", "landed", "success_rate", "time_to_land_s", "by_outcome", "by_speed_kmh")
        obj = {k: s[k] for k in keys}
        faults = fault_summary(df)
        if faults:
            obj["by_fault"] = {r.pop("fault"): r for r in faults}
        print(json.dumps(obj))
    return 0
