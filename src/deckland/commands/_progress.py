"""A dependency-free progress indicator on standard error for the CLI."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``label [#####.....] 42% 3.1 s`` redrawn in place on a terminal, sparse lines elsewhere.

    Args:
        label: Text before the bar.
        enabled: False silences it (e.g. with ``--json``).
        stream: Where to draw (standard error by default).
    """

    def __init__(self, label: str, enabled: bool = True, stream: TextIO | None = None) -> None:
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._t0 = time.perf_counter()
        self._last_decile = -1

    def fraction(self, frac: float) -> None:
        """Show ``frac`` (0..1) done."""
        if not self.enabled:
            return
        frac = min(max(frac, 0.0), 1.0)
        elapsed = time.perf_counter() - self._t0
        if self._tty:
            n = int(30 * frac)
            bar = "#" * n + "." * (30 - n)
            self.stream.write(f"\r{self.label} [{bar}] {100 * frac:3.0f}% {elapsed:6.1f} s")
            if frac >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        else:
            decile = int(10 * frac)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {100 * frac:3.0f}% ({elapsed:.1f} s)\n")
                self.stream.flush()

    def count(self, done: int, total: int) -> None:
        """Show ``done`` of ``total`` items."""
        if not self.enabled:
            return
        if self._tty:
            self.label = self.label.split(" (")[0] + f" ({done}/{total})"
        self.fraction(done / total if total else 1.0)
