"""``deckland campaign``: hundreds of seeded trials of a scenario family, with statistics."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from deckland.commands._onboard import add_onboard_arguments, onboard_options
from deckland.commands._progress import ProgressBar
from deckland.eval.campaign import DaskExecutor, Executor, LocalExecutor, run_campaign
from deckland.eval.report import campaign_summary, fault_summary, write_campaign_report
from deckland.eval.scenarios import FAMILIES, FAULT_FAMILY, family_names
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
    p.add_argument("--out", type=Path, help="output folder (default runs/campaign-FAMILY-METHOD)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.set_defaults(func=run)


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
        args.fault,
    )
    manifest: dict[str, object] = {
        "family": args.family, "method": args.method, "duration_s": args.duration_s
    }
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
