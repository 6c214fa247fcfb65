"""CPU time per control tick of each stage of a landing, p50/p99 by mission state (one core).

Flies the default scenario (``build_setup()``, as ``deckland fly --no-video``) for a few seeds
with a :class:`deckland.sim.stages.StageTimer` injected: render, sensors, detect/track (the deck
tracker), mission (the rest of ``MissionController.update``), physics (the ten 300 Hz steps
between two 30 Hz ticks: truck, wind, multirotor, gimbal, contact) and logging (the tick's
record and the mission's telemetry). Prints the table on this machine and scaled to the
reference core (``benchmarks/_reference.py``), and which stage dominates.

Run: .venv/bin/python benchmarks/stages.py [--seeds N] [--family outdoor]
"""

from __future__ import annotations

import argparse

import cv2
import pandas as pd

from _reference import reference_canny_ms as canny_ms
from deckland.eval.scenarios import sample_scenario
from deckland.eval.stage_profile import (
    dominant_stage,
    format_stage_table,
    stage_table,
    trial_stage_frame,
)
from deckland.eval.trial import build_setup, run_trial
from deckland.sim.config import load_sim_config
from deckland.sim.stages import StageTimer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--family", help="sample each seed's scenario from this family instead")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    frames = []
    for seed in range(args.seeds):
        if args.family:
            sim = load_sim_config(**sample_scenario(args.family, seed).sim_overrides())
            setup = build_setup(sim)
        else:
            setup = build_setup()
        timer = StageTimer()
        run = run_trial(setup, seed, record_video=False, stage_timer=timer)
        df = trial_stage_frame(run, timer)
        frames.append(df)
        print(f"seed {seed}: {run.result.outcome.value}, {len(df)} ticks, "
              f"{df['total'].sum() / 1e3:.2f} s CPU for {run.result.sim_time_s:.1f} s simulated")
    canny = canny_ms()
    allf = pd.concat(frames, ignore_index=True)
    print(f"\nthis machine (cv2.Canny reference frame: {canny:.2f} ms):")
    here = stage_table(allf)
    print(format_stage_table(here))
    print(f"\nreference core (times x 1.0 ms / {canny:.2f} ms):")
    print(format_stage_table(stage_table(allf, scale=1.0 / canny)))
    print(f"\ndominant stage over all ticks: {dominant_stage(here)}; "
          + ", ".join(f"in {s}: {dominant_stage(here, s)}"
                      for s in dict.fromkeys(allf["state"])))


if __name__ == "__main__":
    main()
