"""Deck detector speed on one core: per-frame CPU time of full-frame detection and of tracking.

All dev frames of ``../shared/data/mbzirc_deck`` (640x360) are loaded into memory first (as
grayscale), then timed with ``cv2.setNumThreads(1)`` and ``time.thread_time`` (CPU time of this
thread, so that the shared machine's other load does not count): ``DeckDetector.detect`` on every
frame, and ``DeckTracker.update`` over each sequence in order (30 Hz time stamps). Each mode runs
``--repeats`` times; a frame's time is its median over the repeats. Printed: p50/p99/max per frame
and frames/s (1000 / median ms, and frames over total CPU time), on this machine and scaled to the
reference core (``cv2.Canny(gray, 50, 150)`` of a 640x360 frame = 1.0 ms, see ``_reference.py``),
plus bad-input frames (empty, all black, all white, 4K, BGR, non-contiguous; and the tracker fed a
stream of all-black, all-white and noise frames).

    .venv/bin/python benchmarks/detector.py [--repeats 3] [--dataset PATH]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from _reference import DEFAULT_DATASET, canny_ms, dev_sequences, reference_frames
from deckland.vision import DeckDetector, DeckTracker


def time_detect(seqs: list[list[np.ndarray]]) -> tuple[list[float], int]:
    det = DeckDetector()
    ms, found = [], 0
    for frames in seqs:
        for img in frames:
            c0 = time.thread_time()
            found += det.detect(img) is not None
            ms.append(1e3 * (time.thread_time() - c0))
    return ms, found


def time_track(seqs: list[list[np.ndarray]]) -> tuple[list[float], int]:
    det = DeckDetector()
    ms, found = [], 0
    for frames in seqs:
        tracker = DeckTracker(det)
        for i, img in enumerate(frames):
            c0 = time.thread_time()
            found += tracker.update(img, i / 30.0) is not None
            ms.append(1e3 * (time.thread_time() - c0))
    return ms, found


def time_bad_inputs(repeats: int) -> list[tuple[str, float, str]]:
    """(case, median ms, outcome) of the detector on degenerate and wrong frames."""
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (360, 640), dtype=np.uint8)
    cases: dict[str, np.ndarray] = {
        "all black 640x360": np.zeros((360, 640), np.uint8),
        "all white 640x360": np.full((360, 640), 255, np.uint8),
        "uniform noise 640x360": noise,
        "empty 0x0": np.zeros((0, 0), np.uint8),
        "BGR 640x360x3": np.dstack([noise] * 3),
        "non-contiguous (every 2nd column of 640x1280)": np.zeros((360, 1280), np.uint8)[:, ::2],
        "over 4K (4096x2160)": np.zeros((2160, 4096), np.uint8),
        "uint16 640x360": np.zeros((360, 640), np.uint16),
        "textured 1024x769": cv2.resize(noise, (1024, 769), interpolation=cv2.INTER_LINEAR),
        "textured 300x300": np.ascontiguousarray(noise[:300, :300]),
    }
    det = DeckDetector()
    out = []
    for name, img in cases.items():
        times, outcome = [], ""
        for _ in range(repeats):
            c0 = time.thread_time()
            try:
                outcome = "deck" if det.detect(img) is not None else "none"
            except (TypeError, ValueError) as exc:
                outcome = f"{type(exc).__name__}: {exc}"
            times.append(1e3 * (time.thread_time() - c0))
        out.append((name, float(np.median(times)), outcome))
    # The tracker fed a stream of such frames (acquisition steps in turn): median per frame.
    for name in ("all black 640x360", "all white 640x360", "uniform noise 640x360"):
        tracker = DeckTracker(det)
        times = []
        found = 0
        for i in range(10 * max(4, repeats)):
            c0 = time.thread_time()
            found += tracker.update(cases[name], i / 30.0) is not None
            times.append(1e3 * (time.thread_time() - c0))
        outcome = f"{found} decks; max {max(times):.2f} ms"
        out.append((f"tracker stream, {name}", float(np.median(times)), outcome))
    return out


def _report(name: str, per_frame: np.ndarray, found: int, canny: float) -> None:
    p50, p99, mx = (float(np.percentile(per_frame, q)) for q in (50, 99, 100))
    total = float(per_frame.sum())
    print(
        f"{name:18s}: here p50 {p50:6.2f} p99 {p99:6.2f} max {mx:6.2f} ms; "
        f"{1e3 / p50:6.1f} frames/s at p50, {1e3 * per_frame.size / total:6.1f} frames/s overall"
    )
    print(
        f"{'':18s}  reference p50 {p50 / canny:5.2f} p99 {p99 / canny:5.2f} "
        f"max {mx / canny:5.2f} ms; {canny * 1e3 / p50:6.1f} frames/s at p50, "
        f"{canny * 1e3 * per_frame.size / total:6.1f} frames/s overall; "
        f"detections {found}/{per_frame.size}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    args = ap.parse_args()
    if not args.dataset.is_dir():
        print(f"dataset not found: {args.dataset}", file=sys.stderr)
        return 1
    cv2.setNumThreads(1)
    seqs = [frames for _, frames in dev_sequences(args.dataset)]
    ref = reference_frames(args.dataset)
    n = sum(len(s) for s in seqs)
    h, w = seqs[0][0].shape
    print(f"{n} frames ({w}x{h}) preloaded, cv2 threads = {cv2.getNumThreads()}")
    DeckDetector().detect(seqs[0][0])  # warm-up
    canny0 = canny_ms(ref)
    results = {}
    for name, fn in (("full-frame detect", time_detect), ("tracking (ROI)", time_track)):
        runs = [fn(seqs) for _ in range(max(1, args.repeats))]
        results[name] = (np.median(np.array([r[0] for r in runs]), axis=0), runs[0][1])
    bad = time_bad_inputs(max(5, args.repeats))
    canny = 0.5 * (canny0 + canny_ms(ref))
    print(
        f"Canny(gray, 50, 150) on 640x360 dev frames here: {canny:.2f} ms "
        f"(reference core: 1.0 ms; this machine is {canny:.1f}x slower)"
    )
    for name, (per_frame, found) in results.items():
        _report(name, per_frame, found, canny)
    print("bad input (full-frame detect, median CPU time):")
    for name, ms, outcome in bad:
        print(f"  {name:46s} {ms:7.3f} ms here ({ms / canny:6.3f} reference): {outcome[:90]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
