"""Does the onboard latency model's Canny calibration agree with the benchmarks' yardstick?

``deckland.mission.onboard.canny_ms`` times Canny on a synthetic frame (no data files at run
time); every benchmark scales with ``benchmarks/_reference.py`` (Canny on the first frame of each
real dev sequence). Both are timed interleaved, frame by frame, so that the shared machine's
drifting speed affects them alike; the ratio should be within about 10 % of 1.

Run: .venv/bin/python benchmarks/onboard_yardstick.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from _reference import reference_frames
from deckland.mission.onboard import yardstick_frame


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=150)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    frames = reference_frames()
    synth = yardstick_frame()
    noise = np.random.default_rng(0).integers(0, 256, size=(360, 640), dtype=np.uint8)
    t_ref, t_syn, t_noise = [], [], []
    for _ in range(args.repeats):
        for f in frames:
            for img, acc in ((f, t_ref), (synth, t_syn), (noise, t_noise)):
                c0 = time.thread_time()
                cv2.Canny(img, 50, 150)
                acc.append(time.thread_time() - c0)
    ref = 1e3 * float(np.median(t_ref))
    syn = 1e3 * float(np.median(t_syn))
    nz = 1e3 * float(np.median(t_noise))
    print(f"Canny, median CPU time here: real dev frames (benchmarks' yardstick) {ref:.3f} ms; "
          f"onboard.yardstick_frame {syn:.3f} ms (ratio {syn / ref:.3f}); "
          f"uniform noise {nz:.3f} ms (ratio {nz / ref:.2f})")


if __name__ == "__main__":
    main()
