"""The IBVS vs PBVS table from finished campaigns (``deckland campaign ... --out DIR``).

Run: .venv/bin/python benchmarks/compare_methods.py RUNS_DIR
where RUNS_DIR holds campaign folders named FAMILY-METHOD (e.g. outdoor-ibvs, outdoor-pbvs);
prints one Markdown table per family with success, median/p90 time to land and touchdown error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from deckland.eval.report import method_table


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs", type=Path, nargs="?", default=Path("runs"))
    args = parser.parse_args()
    found: dict[str, dict[str, pd.DataFrame]] = {}
    for results in sorted(args.runs.glob("*-*/results.parquet")):
        family, method = results.parent.name.rsplit("-", 1)
        found.setdefault(family, {})[method] = pd.read_parquet(results)
    if not found:
        print(f"no campaign folders FAMILY-METHOD with results.parquet under {args.runs}")
        return 1
    for family, by_method in found.items():
        print(f"\n### {family}\n")
        print(method_table(by_method))
    return 0


if __name__ == "__main__":
    sys.exit(main())
