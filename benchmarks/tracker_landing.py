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
only) is interpolated from the tick records, and each frame's true outer ring ellipse (the
renderer's exact projection, :meth:`~deckland.sim.render.Renderer.deck_outer_ellipse_px`) is
kept with it: the replay reports, per height band, the detections' centre error against it
(as a share of the ring's true major axis, frames whose true centre is in the image), for the
replayed tracker and for the recording's. Speed-ups are checked there against accuracy.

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
import hashlib
import io
import itertools
import math
import pstats
import sys
import time
from dataclasses import dataclass, field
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
from deckland.sim.render import FrameJob, Renderer
from deckland.sim.runner import run_simulation
from deckland.vision import DeckTracker

DEFAULT_CACHE = Path("/tmp/deckland_tracker_landing")
#: Version of the cache layout (bump when the recording changes).
CACHE_VERSION = 2
HEIGHT_BANDS_M = (0.0, 1.0, 2.0, 4.0, 8.0, math.inf)
ACCURACY_BANDS_M = ((0.0, 0.6), (0.6, 1.0), (1.0, 2.0), (2.0, math.inf))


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


def _digest(image: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(image).tobytes(), digest_size=16).hexdigest()


def record(family: str, seed: int, path: Path) -> None:
    """Fly one trial and save the tracker's calls to ``path`` (npz), with truth labels."""
    setup = trial_setup(family, seed)
    know = static_knowledge(setup.sim)
    rec = _Recorder(DeckTracker())
    mission = MissionController(setup.mission, know.camera, know.b_t_c_m, rec)
    rec.mission = mission
    truth: dict[str, tuple[float, ...]] = {}
    draw0 = Renderer.draw

    def draw(self: Renderer, job: FrameJob) -> np.ndarray:
        img = draw0(self, job)
        if job.truck is not None:
            lab = self.deck_outer_ellipse_px(job.w_R_c, job.w_t_c_m, job.truck)
            if lab is not None:  # the renderer's pixel centres are at +0.5, the detector's at 0
                (cx, cy), (ax, ay), _ = lab
                truth[_digest(img)] = (float(cx) - 0.5, float(cy) - 0.5, max(ax, ay))
        return img

    Renderer.draw = draw  # type: ignore[method-assign]
    try:
        sim = run_simulation(setup.sim, MissionPilot(mission), seed, default_duration_s(setup))
    finally:
        Renderer.draw = draw0  # type: ignore[method-assign]
    nan3 = (math.nan, math.nan, math.nan)
    labels = np.array([truth.get(_digest(im), nan3) for im in rec.images]).reshape(-1, 3)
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
        truth=labels,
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
    #: Per frame whose true ring centre is in the image (else NaN): the replayed and the
    #: recorded detection's centre error over the true major axis (inf: no detection).
    errors: list[float] = field(default_factory=list)
    recorded_errors: list[float] = field(default_factory=list)


def _relative_error(center_px: tuple[float, float] | None, truth: np.ndarray,
                    shape: tuple[int, ...]) -> float:
    cx, cy, major = (float(v) for v in truth)
    if not (math.isfinite(cx) and 0.0 <= cx <= shape[1] - 1 and 0.0 <= cy <= shape[0] - 1):
        return math.nan
    if center_px is None:
        return math.inf
    return math.hypot(center_px[0] - cx, center_px[1] - cy) / major


def replay(data: dict[str, np.ndarray], name: str, out: Timed) -> None:
    """Replay a recording through a fresh tracker, timing each update."""
    tracker = DeckTracker()
    images, t_s = data["images"], data["t_s"]
    for i in range(len(t_s)):
        if data["reset_before"][i]:
            tracker.reset()
        img = images[i]
        c0 = time.thread_time()
        det = tracker.update(img, float(t_s[i]))
        out.ms.append(1e3 * (time.thread_time() - c0))
        row = data["results"][i]
        out.errors.append(_relative_error(
            None if det is None else (float(det.center_px[0]), float(det.center_px[1])),
            data["truth"][i], img.shape))
        out.recorded_errors.append(_relative_error(
            (float(row[1]), float(row[2])) if row[0] > 0 else None, data["truth"][i], img.shape))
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
    if t.errors:
        print("  centre error / true major axis, frames with the true centre in view "
              "(replayed tracker | the recording's):")
        err, rec = np.array(t.errors), np.array(t.recorded_errors)
        for lo, hi in ACCURACY_BANDS_M:
            sel = (hh >= lo) & (hh < hi) & np.isfinite(hh) & ~np.isnan(err)
            print(f"    {lo:.1f}-{hi:.1f} m {sel.sum():5d} frames: "
                  f"{_accuracy(err[sel])} | {_accuracy(rec[sel])}")


def _accuracy(err: np.ndarray) -> str:
    found = err[np.isfinite(err)]
    if found.size == 0:
        return f"detected 0/{err.size}"
    p50, p90 = np.percentile(found, [50, 90])
    return (f"detected {found.size}/{err.size}, p50 {100 * p50:.2f}% p90 {100 * p90:.2f}% "
            f"max {100 * found.max():.1f}%")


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
