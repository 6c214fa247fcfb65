"""Deep fuzz of ``MissionController``: >= 10,000 hypothesis examples of hostile observations.

Every command must be finite and within the vehicle's configured limits
(``MissionConfig().vehicle_limits()``); the mission is driven through its public API only
(constructor with an injected tracker, ``update``, ``reset``). Strategies and the recorded
missions they start from: ``tests/mission_fuzz_support.py`` (CI runs the same strategies for
300 examples in ``tests/property/test_mission_fuzz.py``).

Usage: ``.venv/bin/python benchmarks/fuzz_mission.py [--examples 10000] [--seed 0]``. Prints
the examples run, the commands checked (by mission state), the non-finite and out-of-limit
counts, and on a failure hypothesis's minimal failing example; exit code 1 on a failure.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import Counter
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hypothesis import HealthCheck, given, seed, settings

from mission_fuzz_support import (
    Case,
    cases,
    recordings,
    run_case,
    violations,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-ticks", type=int, default=40, help="most hostile ticks per example")
    ap.add_argument("--min-ticks", type=int, default=5, help="fewest hostile ticks per example")
    args = ap.parse_args()
    logging.disable(logging.CRITICAL)  # the mission logs every injected tracker exception
    cv2.setNumThreads(1)
    c0 = time.thread_time()
    recs = recordings()
    c_rec = time.thread_time() - c0
    stats: Counter[str] = Counter()
    by_state: Counter[str] = Counter()
    by_mutation: Counter[str] = Counter()
    bad: list[str] = []

    @seed(args.seed)
    @settings(max_examples=args.examples, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case=cases(recs, max_len=args.max_ticks, min_len=args.min_ticks))
    def fuzz(case: Case) -> None:
        stats["examples"] += 1
        for s in case.suffix:
            by_mutation[s.mutation] += 1
        for _, state, v, g in run_case(recs[case.recording], case.snapshot, case.suffix):
            stats["commands"] += 1
            by_state[state.value] += 1
            problems = violations(state, v, g)
            if problems:
                kind = "non_finite" if problems[0].startswith("non-finite") else "out_of_limit"
                stats[kind] += 1
                bad.append("; ".join(problems))
                raise AssertionError("; ".join(problems))

    c1 = time.thread_time()
    failed = None
    try:
        fuzz()
    except Exception as exc:  # the minimal failing example, shrunk by hypothesis
        failed = exc
    cpu = time.thread_time() - c1
    print(f"recorded missions: {', '.join(r.name for r in recs)} "
          f"({sum(len(r.snapshots) for r in recs)} snapshots, {c_rec:.1f} s CPU)")
    print(f"examples run: {stats['examples']} (asked {args.examples}, seed {args.seed}), "
          f"commands checked: {stats['commands']}, {cpu:.0f} s CPU")
    print("commands by mission state after the tick: "
          + ", ".join(f"{k} {v}" for k, v in sorted(by_state.items())))
    print("hostile ticks by mutation: "
          + ", ".join(f"{k} {v}" for k, v in sorted(by_mutation.items())))
    print(f"non-finite commands: {stats['non_finite']}, out-of-limit commands: "
          f"{stats['out_of_limit']} (counted while searching and shrinking)")
    if failed is not None:
        print(f"FAILED: {type(failed).__name__}: {failed}")
        for note in getattr(failed, "__notes__", []):
            print(note)
        return 1
    print("0 bad commands")
    return 0


if __name__ == "__main__":
    sys.exit(main())
