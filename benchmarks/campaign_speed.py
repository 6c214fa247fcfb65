"""Campaign throughput: ``deckland campaign --family outdoor --workers 2`` on a few trials.

Runs the CLI in a fresh temporary folder (worker start-up, world construction, Parquet parts
and the report included) and prints trials per minute, wall time extrapolated to 500 trials at
that rate, and CPU seconds per trial (all processes), with the 500-trial time it implies on
two otherwise idle cores (``500 * cpu_per_trial / 2``): on a shared machine the wall figure
depends on the other load, the CPU figure much less. Target: 500 trials in <= 10 minutes wall
on this project's 2-core machine.

Run: .venv/bin/python benchmarks/campaign_speed.py [--trials N] [--workers W]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _reference import reference_canny_ms as canny_ms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--family", default="outdoor")
    args = ap.parse_args()
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "deckland.cli", "campaign", "--family", args.family,
               "--trials", str(args.trials), "--workers", str(args.workers), "--out",
               str(Path(tmp) / "c"), "--json"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    per_min = 60.0 * args.trials / wall
    cpu_per_trial = cpu / args.trials
    canny = canny_ms()
    print(out.strip().splitlines()[0])
    print(f"{args.trials} trials, {args.workers} workers: {wall:.1f} s wall -> {per_min:.1f} "
          f"trials/min -> 500 trials in {500 / per_min:.1f} min at this rate (target <= 10)")
    print(f"CPU {cpu:.1f} s = {cpu_per_trial:.2f} s per trial (all processes) -> 500 trials on "
          f"{args.workers} idle cores: {500 * cpu_per_trial / args.workers / 60:.1f} min; "
          f"load average now {os.getloadavg()[0]:.1f}; cv2.Canny reference frame "
          f"{canny:.2f} ms ({cpu_per_trial / canny:.2f} s per trial on the reference core)")


if __name__ == "__main__":
    main()
