"""Run every benchmark script in this folder (``make bench``); each prints its own figures.

``compare_methods.py`` is left out: it tabulates finished campaigns rather than measuring; so
are modules starting with ``_`` (helpers imported by the scripts).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    skip = {Path(__file__).name, "compare_methods.py"}
    scripts = sorted(
        p for p in here.glob("*.py") if p.name not in skip and not p.name.startswith("_")
    )
    failed = []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        if subprocess.run([sys.executable, str(script)], check=False).returncode != 0:
            failed.append(script.name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
