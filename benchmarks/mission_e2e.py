"""Real-time factor of whole landing missions: rendering, detection and control (one core).

The default scenario (MBZIRC 2017, 15 km/h) with the truck arriving late enough that the mission
lasts about 30 s (hover, wait, trigger, catch-up, servo, touchdown), without video recording,
as ``deckland fly --no-video`` runs it. Prints the real-time factor per seed and the median.

Run: .venv/bin/python benchmarks/mission_e2e.py [--seeds N] [--lead-time-s T]
"""

from __future__ import annotations

import argparse
import statistics

import cv2

from deckland.eval.trial import build_setup, run_trial
from deckland.sim.world import build_ground


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--lead-time-s", type=float, default=22.0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    setup = build_setup(lead_time_s=args.lead_time_s)
    build_ground(setup.sim.world)  # the cached ground texture is built once per process
    factors = []
    for seed in range(args.seeds):
        r = run_trial(setup, seed, duration_s=45.0).result
        rtf = r.sim_time_s / r.wall_time_s
        factors.append(rtf)
        print(
            f"seed {seed}: {r.outcome.value}, simulated {r.sim_time_s:.1f} s in "
            f"{r.wall_time_s:.2f} s wall = {rtf:.1f}x real time"
        )
    print(f"mission real-time factor (median of {args.seeds}): {statistics.median(factors):.1f}x")


if __name__ == "__main__":
    main()
