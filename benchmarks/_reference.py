"""Reference-core scale shared by every benchmark (imported, not run by ``run_all.py``).

Speeds are reported on this machine and scaled to a *reference core*: one where
``cv2.Canny(gray, 50, 150)`` of a 640x360 frame takes 1.0 ms. Canny's cost depends on the frame's
content (on this machine: ~0.3 ms on a black frame, ~1.0-1.3 ms on the real dev frames, ~2.2 ms on
a rendered frame with sensor noise, ~3.6 ms on uniform noise), so the frames are fixed: the first
frame of each real dev sequence (``../shared/data/mbzirc_deck``), which is what the issue's
baseline figures were scaled with. The median CPU time (``time.thread_time``) over all of them and
many repeats is the scale; it is measured in the same run as the figures it scales, twice (before
and after) and averaged, since the shared machine's speed drifts.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

DEFAULT_DATASET = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mbzirc_deck"


def reference_frames(dataset: Path = DEFAULT_DATASET) -> list[np.ndarray]:
    """The first frame of each dev sequence, grayscale 640x360 (sorted by sequence name)."""
    out = []
    for seq in sorted(p for p in dataset.iterdir() if p.is_dir()):
        files = sorted(seq.glob("*.jpg"))
        if files:
            img = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
            if img is not None and img.shape == (360, 640):
                out.append(img)
    if not out:
        raise SystemExit(f"no 640x360 reference frames under {dataset}")
    return out


def canny_ms(frames: Sequence[np.ndarray], repeats: int = 40) -> float:
    """Median CPU time of ``cv2.Canny(gray, 50, 150)`` over ``frames`` x ``repeats``, ms."""
    times = []
    for _ in range(repeats):
        for gray in frames:
            c0 = time.thread_time()
            cv2.Canny(gray, 50, 150)
            times.append(time.thread_time() - c0)
    return 1e3 * float(np.median(times))


def reference_canny_ms(repeats: int = 40, dataset: Path = DEFAULT_DATASET) -> float:
    """This machine's Canny time on the reference frames, ms (the yardstick of every benchmark).

    A machine whose Canny takes ``c`` ms is ``c`` times slower than the reference core, so
    ``time_on_reference = time_here / c`` and ``rate_on_reference = rate_here * c``. This scale
    reproduces issue 10's baselines for main's detector (about 270 frames/s on the reference core).
    """
    cv2.setNumThreads(1)
    return canny_ms(reference_frames(dataset), repeats)


def dev_sequences(dataset: Path = DEFAULT_DATASET) -> list[tuple[str, list[np.ndarray]]]:
    """Every labelled frame of the real dev sequences, grayscale, in order: ``(name, frames)``."""
    from deckland.eval.detector_eval import GROUND_TRUTH_FILE, find_sequences, read_ground_truth

    seqs = []
    for seq_dir in find_sequences(dataset):
        frames = []
        for lab in read_ground_truth(seq_dir / GROUND_TRUTH_FILE):
            img = cv2.imread(str(seq_dir / lab.file), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise SystemExit(f"cannot read {seq_dir / lab.file}")
            frames.append(img)
        seqs.append((seq_dir.name, frames))
    return seqs
