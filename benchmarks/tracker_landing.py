"""``DeckTracker.update`` CPU time over whole landing missions and over the real dev sequences.

Rendered landings: each trial (the ``default`` scenario, i.e. ``build_setup()`` with the
simulator's defaults, and ``outdoor`` scenarios sampled from the seed) is flown once with the
mission's tracker wrapped in a recorder, which keeps every frame the mission handed to the
tracker (every 3rd frame while waiting for the vehicle, every frame once landing), its time
stamp, the mission state at the call and the tracker resets. The recording is cached under
``--cache`` (one ``.npz`` per trial), then a fresh :class:`DeckTracker` is replayed over it in
order and each ``update`` is timed with ``time.thread_time`` (CPU time of this thread). The
tracker's result depends only on the images and time stamps it is given, so the replay times
exactly what the mission ran (on the frames the recording's tracker version led the UAV to see).
The height of the camera above the deck at each frame (simulator truth, used for the breakdown
only) is interpolated from the tick records.

Real dev sequences: the frames of ``../shared/data/mbzirc_deck`` in order, 30 Hz time stamps.

Reports p50/p99/max per frame overall, by mission state and by height band, on this machine and
scaled to the reference core (``cv2.Canny(gray, 50, 150)`` of a 640x360 frame = 1.0 ms on the
dev frames of ``_reference.py``, measured in the same run). One core: ``cv2.setNumThreads(1)``.

    .venv/bin/python benchmarks/tracker_landing.py [--seeds 2] [--families default,outdoor]
        [--cache /tmp/deckland_tracker_landing] [--worst 5] [--profile N]

``--seeds 10`` is the issue's set (20 trials, ~5300 tracker calls; recording them takes about
1.5 minutes on this machine once, a replay about a minute). ``--profile N`` prints a cProfile of
the N slowest frames. Delete the cache to record the landings the current tracker leads to (the
recording also keeps the recording tracker's results and the trial's outcome).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import itertools
import math
import pstats
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from _reference import DEFAULT_DATASET, canny_ms, dev_sequences, reference_frames
from deckland.eval.scenarios import sample_scenario
from deckland.eval.trial import TrialSetup, build_setup, default_duration_s
from deckland.messages import DeckDetection
from deckland.mission.controller import MissionController, MissionPilot
from deckland.sim.config import load_sim_config
from deckland.sim.knowledge import static_knowledge
from deckland.sim.runner import run_simulation
from deckland.vision import DeckTracker

DEFAULT_CACHE = Path("/tmp/deckland_tracker_landing")
#: Version of the cache layout (bump when the recording changes).
CACHE_VERSION = 1
HEIGHT_BANDS_M = (0.0, 1.0, 2.0, 4.0, 8.0, math.inf)


class _Recorder:
    """A DeckTrackerLike that keeps the mission's calls (frames, times, states, resets)."""

    def __init__(self, inner: DeckTracker) -> None:
        self.inner = inner
        self.mission: MissionController | None = None
        self.images: list[np.ndarray] = []
        self.t_s: list[float] = []
        self.states: list[str] = []
        self.reset_before: list[bool] = []
        self.results: list[tuple[float, ...]] = []
        self._pending_reset = False

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        self.images.append(np.array(image, copy=True))
        self.t_s.append(float(t_s))
        self.states.append(self.mission.state.value if self.mission is not None else "")
        self.reset_before.append(self._pending_reset)
        self._pending_reset = False
        det = self.inner.update(image, t_s)
        self.results.append(_as_row(det))
        return det

    def reset(self) -> None:
        self._pending_reset = True
        self.inner.reset()


def _as_row(det: DeckDetection | None) -> tuple[float, ...]:
    if det is None:
        return (0.0, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    return (
        1.0,
        float(det.center_px[0]),
        float(det.center_px[1]),
        float(det.axes_px[0]),
        float(det.axes_px[1]),
        float(det.angle_deg),
        float(det.confidence),
    )


def trial_setup(family: str, seed: int) -> TrialSetup:
    """The trial of ``family`` ('default' or a scenario family) and ``seed``."""
    if family == "default":
        return build_setup()
    return build_setup(load_sim_config(**sample_scenario(family, seed).sim_overrides()))


def record(family: str, seed: int, path: Path) -> None:
    """Fly one trial and save the tracker's calls to ``path`` (npz)."""
    setup = trial_setup(family, seed)
    know = static_knowledge(setup.sim)
    rec = _Recorder(DeckTracker())
    mission = MissionController(setup.mission, know.camera, know.b_t_c_m, rec)
    rec.mission = mission
    sim = run_simulation(setup.sim, MissionPilot(mission), seed, default_duration_s(setup))
    tick_t = np.array([r.t_s for r in sim.ticks])
    height = np.array([r.uav_z_m - r.deck_z_m for r in sim.ticks])
    frame_h = np.interp(np.array(rec.t_s), tick_t, height) if rec.t_s else np.zeros(0)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        version=np.array(CACHE_VERSION),
        images=np.stack(rec.images) if rec.images else np.zeros((0, 1, 1), np.uint8),
        t_s=np.array(rec.t_s),
        states=np.array(rec.states),
        reset_before=np.array(rec.reset_before, dtype=bool),
        height_m=frame_h,
        results=np.array(rec.results).reshape(-1, 7),
        outcome=np.array(sim.outcome.value),
    )
    tmp.replace(path)


@dataclass
class Timed:
    """Per-frame CPU times (ms here) with their labels."""

    ms: list[float]
    states: list[str]
    heights_m: list[float]
    sources: list[str]
    frames: list[tuple[str, int]]


def replay(data: dict[str, np.ndarray], name: str, out: Timed) -> None:
    """Replay a recording through a fresh tracker, timing each update."""
    tracker = DeckTracker()
    images, t_s = data["images"], data["t_s"]
    for i in range(len(t_s)):
        if data["reset_before"][i]:
            tracker.reset()
        img = images[i]
        c0 = time.thread_time()
        tracker.update(img, float(t_s[i]))
        out.ms.append(1e3 * (time.thread_time() - c0))
        out.states.append(str(data["states"][i]))
        out.heights_m.append(float(data["height_m"][i]))
        out.sources.append(name)
        out.frames.append((name, i))


def replay_dev(seqs: list[tuple[str, list[np.ndarray]]], out: Timed) -> None:
    for name, frames in seqs:
        tracker = DeckTracker()
        for i, img in enumerate(frames):
            c0 = time.thread_time()
            tracker.update(img, i / 30.0)
            out.ms.append(1e3 * (time.thread_time() - c0))
            out.states.append("dev")
            out.heights_m.append(math.nan)
            out.sources.append(f"dev/{name}")
            out.frames.append((f"dev/{name}", i))


def _line(label: str, ms: np.ndarray, canny: float) -> str:
    if ms.size == 0:
        return f"  {label:22s}      0 frames"
    p50, p99, mx = np.percentile(ms, 50), np.percentile(ms, 99), ms.max()
    return (
        f"  {label:22s} {ms.size:6d} frames  here p50 {p50:6.2f} p99 {p99:6.2f} max {mx:6.2f} ms"
        f"  | reference p50 {p50 / canny:5.2f} p99 {p99 / canny:5.2f} max {mx / canny:5.2f} ms"
    )


def summarise(title: str, t: Timed, canny: float) -> None:
    ms = np.array(t.ms)
    print(f"{title}")
    print(_line("all", ms, canny))
    states = np.array(t.states)
    for s in sorted(set(t.states)):
        print(_line(f"state {s}", ms[states == s], canny))
    hh = np.array(t.heights_m)
    if np.isfinite(hh).any():
        for lo, hi in itertools.pairwise(HEIGHT_BANDS_M):
            sel = (hh >= lo) & (hh < hi)
            print(_line(f"height {lo:.0f}-{hi:.0f} m", ms[sel], canny))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=2, help="seeds per family (0, 1, ...)")
    ap.add_argument("--families", default="default,outdoor")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--dataset", type=Path, default=DEFAULT_DATASET)
    ap.add_argument("--record-only", action="store_true", help="fill the cache, do not time")
    ap.add_argument("--worst", type=int, default=5, help="list the N slowest frames")
    ap.add_argument("--profile", type=int, default=0, help="cProfile the N slowest frames")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    trials = [(f, s) for f in args.families.split(",") if f for s in range(args.seeds)]
    for fam, seed in trials:
        path = args.cache / f"{fam}_seed{seed}.npz"
        if not path.exists():
            c0 = time.process_time()
            record(fam, seed, path)
            print(f"recorded {path} ({time.process_time() - c0:.0f} s CPU)", flush=True)
    if args.record_only:
        return 0
    ref = reference_frames(args.dataset)
    canny0 = canny_ms(ref)
    sim = Timed([], [], [], [], [])
    recordings: dict[str, dict[str, np.ndarray]] = {}
    for fam, seed in trials:
        name = f"{fam}_seed{seed}"
        with np.load(args.cache / f"{name}.npz") as z:
            data = {k: z[k] for k in z.files}
        if int(data["version"]) != CACHE_VERSION:
            raise SystemExit(f"{name}: cache version mismatch; delete {args.cache}")
        replay(data, name, sim)
        if args.profile:
            recordings[name] = data
        del data
    dev = Timed([], [], [], [], [])
    dev_seqs: list[tuple[str, list[np.ndarray]]] = []
    if args.dataset.is_dir():
        dev_seqs = dev_sequences(args.dataset)
        replay_dev(dev_seqs, dev)
    canny = 0.5 * (canny0 + canny_ms(ref))
    print(f"cv2 threads {cv2.getNumThreads()}; Canny 640x360 here {canny:.2f} ms (reference 1.0)")
    summarise(f"rendered landings: {len(trials)} trials ({args.families})", sim, canny)
    if dev.ms:
        summarise(f"real dev sequences in order: {len(dev_seqs)}", dev, canny)
    both = np.array(sim.ms + dev.ms)
    print(_line("rendered + dev", both, canny))
    for title, t in (("rendered", sim), ("dev", dev)):
        order = np.argsort(t.ms)[::-1][: args.worst]
        for i in order:
            src, k = t.frames[i]
            print(
                f"  slowest {title}: {src} frame {k} {t.ms[i]:.1f} ms here"
                f" state {t.states[i]} height {t.heights_m[i]:.2f} m"
            )
    if args.profile:
        _profile(sim, recordings, args.profile)
    return 0


def _profile(t: Timed, recordings: dict[str, dict[str, np.ndarray]], n: int) -> None:
    """cProfile the ``n`` slowest rendered frames, replaying each one's sequence up to it."""
    prof = cProfile.Profile()
    for i in np.argsort(t.ms)[::-1][:n]:
        src, k = t.frames[i]
        data = recordings[src]
        tracker = DeckTracker()
        for j in range(k + 1):
            if data["reset_before"][j]:
                tracker.reset()
            if j == k:
                prof.enable()
            tracker.update(data["images"][j], float(data["t_s"][j]))
        prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(25)
    print(s.getvalue())


if __name__ == "__main__":
    sys.exit(main())
