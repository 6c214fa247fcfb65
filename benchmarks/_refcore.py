"""The reference-core yardstick shared by the benchmarks (imported, not run by ``run_all.py``).

Speeds are quoted on a *reference core*: one where ``cv2.Canny(gray, 50, 150)`` of a 640x360
frame takes 1.0 ms. The frame is uniform random noise from ``default_rng(0)`` (dense edges, the
costliest content; real deck frames take 3-4x less). Every benchmark measures it in the same
run, because the machines' speed changes through the day. A machine whose Canny takes
``canny_ms_here`` is that many times slower than the reference core, so
``time_on_reference = time_here * 1.0 / canny_ms_here`` and
``rate_on_reference = rate_here * canny_ms_here / 1.0``.
"""

from __future__ import annotations

import statistics
import time

import cv2
import numpy as np


def canny_ms(repeats: int = 200) -> float:
    """Median CPU time of ``cv2.Canny(gray, 50, 150)`` on the reference frame, milliseconds."""
    cv2.setNumThreads(1)
    gray = np.random.default_rng(0).integers(0, 256, size=(360, 640), dtype=np.uint8)
    cv2.Canny(gray, 50, 150)
    ts = []
    for _ in range(repeats):
        t0 = time.thread_time()
        cv2.Canny(gray, 50, 150)
        ts.append(time.thread_time() - t0)
    return 1e3 * statistics.median(ts)


def to_reference_s(seconds_here: float, canny_here_ms: float) -> float:
    """A CPU time measured here as it would be on the reference core, seconds."""
    return seconds_here * 1.0 / canny_here_ms
