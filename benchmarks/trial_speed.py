"""Real-time factor of one default trial as a user runs it: a fresh process, setup included.

Each run is a new Python process doing ``build_setup()`` then ``run_trial(..., seed,
record_video=False)`` (what ``deckland fly --no-video`` does before writing its files), so the
figure includes the interpreter's start, the imports and world construction (ground and deck
textures: from the disk cache when warm, see :mod:`deckland.sim.cache`). CPU time is the child
process's user + system time. Also times ``deckland fly --no-video`` itself (which writes
``report.png`` and ``log.parquet`` too) and ``write_report_png`` alone.

Run: .venv/bin/python benchmarks/trial_speed.py [--seeds N]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _reference import reference_canny_ms as canny_ms

_TRIAL = """
import json, time, cv2
cv2.setNumThreads(1)
from deckland.eval.trial import build_setup, run_trial
run = run_trial(build_setup(), {seed}, record_video=False)
print(json.dumps({{"sim_time_s": run.result.sim_time_s, "outcome": run.result.outcome.value}}))
"""

_REPORT = """
import json, time, cv2
cv2.setNumThreads(1)
from deckland.eval.trial import build_setup, run_trial
from deckland.eval.flight_report import write_report_png
run = run_trial(build_setup(), {seed}, record_video=False)
t0 = time.process_time()
write_report_png(run, {path!r})
print(json.dumps({{"report_cpu_s": time.process_time() - t0}}))
"""


def _child(args: list[str], env: dict[str, str]) -> tuple[float, str]:
    """Run a child process; its CPU seconds (user + system) and its stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(args, env=env, check=True, capture_output=True, text=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    canny_before = canny_ms()  # the yardstick before and after the children, averaged
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        cold_env = dict(env, DECKLAND_CACHE_DIR=str(Path(tmp) / "cache"))
        cpu, out = _child([py, "-c", _TRIAL.format(seed=0)], cold_env)
        sim = json.loads(out.strip().splitlines()[-1])["sim_time_s"]
        cold = (cpu, sim)
        rows = []
        for seed in range(args.seeds):
            cpu, out = _child([py, "-c", _TRIAL.format(seed=seed)], cold_env)
            res = json.loads(out.strip().splitlines()[-1])
            rows.append((seed, cpu, res["sim_time_s"], res["outcome"]))
        t0 = time.perf_counter()
        fly_cpu, _ = _child([py, "-m", "deckland.cli", "fly", "--no-video", "--out",
                             str(Path(tmp) / "fly")], cold_env)
        fly_wall = time.perf_counter() - t0
        _, out = _child([py, "-c", _REPORT.format(seed=0, path=str(Path(tmp) / "r.png"))],
                        cold_env)
        report_cpu = json.loads(out.strip().splitlines()[-1])["report_cpu_s"]
    canny_after = canny_ms()
    canny = 0.5 * (canny_before + canny_after)
    print(f"cv2.Canny reference frame here: {canny:.2f} ms (before {canny_before:.2f}, after "
          f"{canny_after:.2f}; reference core: 1.0 ms)")
    c_cpu, c_sim = cold
    print(f"cold cache (world built): {c_cpu:.2f} s CPU for {c_sim:.1f} s simulated -> "
          f"{c_sim / c_cpu:.1f}x real time here, {c_sim * canny / c_cpu:.1f}x on the "
          "reference core")
    rtf_here, rtf_ref = [], []
    for seed, cpu, sim_s, outcome in rows:
        rtf_here.append(sim_s / cpu)
        rtf_ref.append(sim_s * canny / cpu)
        print(f"seed {seed}: {outcome}, {cpu:.2f} s CPU (fresh process, setup included) for "
              f"{sim_s:.1f} s simulated -> {rtf_here[-1]:.1f}x here, {rtf_ref[-1]:.1f}x reference")
    print(f"median real-time factor, fresh process, warm world cache: "
          f"{statistics.median(rtf_here):.1f}x here, {statistics.median(rtf_ref):.1f}x on the "
          "reference core (target >= 10x)")
    print(f"deckland fly --no-video (trial + report.png + log.parquet): {fly_cpu:.2f} s CPU, "
          f"{fly_wall:.2f} s wall")
    print(f"write_report_png: {report_cpu:.2f} s CPU here, {report_cpu / canny:.2f} s reference "
          "(target <= 1.5 s here)")


if __name__ == "__main__":
    main()
