"""CPU time of the road watch's background difference per frame (issue 11's far track).

Runs :class:`deckland.vision.motion.MovingObjectDetector` on the first frames of the real dev
sequences (cycled, 640 x 360) and reports the median CPU time per frame here and on the
reference core (``benchmarks/_reference.py``). Run by hand: ``python benchmarks/motion_watch.py``.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from _reference import reference_canny_ms, reference_frames
from deckland.vision.motion import MotionParams, MovingObjectDetector


def main() -> None:
    """Print the median per-frame time of the background difference."""
    cv2.setNumThreads(1)
    frames = [cv2.resize(f, (640, 360), interpolation=cv2.INTER_AREA) for f in reference_frames()]
    det = MovingObjectDetector(MotionParams(warmup_frames=1))
    times = []
    for k in range(600):
        img = frames[k % len(frames)]
        c0 = time.thread_time()
        det.update(img, k / 30.0)
        times.append(time.thread_time() - c0)
    here_ms = 1e3 * float(np.median(times))
    canny = reference_canny_ms()
    print(f"motion watch: {here_ms:.3f} ms/frame here, Canny {canny:.3f} ms, "
          f"{here_ms / canny:.3f} reference-core units (ms on the reference core)")


if __name__ == "__main__":
    main()
