"""Rendered hard frames (sun glare on the deck, 0.5-5 m above it), labelled; recall on them.

``record``: flies trials of a family (as ``deckland fly --family F --seed N`` flies them) and
keeps every frame the mission's tracker read while the camera was 0.5-5 m above the deck with
the deck's centre in the image, with the simulator's exact label of the ring's outer ellipse
(:meth:`~deckland.sim.render.Renderer.deck_outer_ellipse_px`), the camera's height above the
deck and where the renderer's glare spot falls (in the deck's frame and in pixels). The truth
is read only here, for labels and metrics: the detector sees pixels only. One ``.npz`` per
trial under ``--out``.

``eval``: runs :meth:`DeckDetector.detect` (full frame, no tracking) on every recorded frame
and scores it against the label with the dataset's matching rule
(:func:`deckland.eval.detector_eval.matches`): recall at any confidence and at the mission's
floor (0.5), and detections elsewhere than the deck, overall, with glare on the deck's ring
(spot centre within 0.3 m of the ring's circle), with the whole ring in view or cut by the
image border, by height band; and for the missed full-view glare frames the pattern check's
outcome on the refined label (why the true ellipse was rejected).

    .venv/bin/python benchmarks/glare_frames.py record --family outdoor --seeds 4976543969830669432
    .venv/bin/python benchmarks/glare_frames.py eval [--dir /tmp/glare/frames] [--json OUT]
    .venv/bin/python benchmarks/glare_frames.py negatives NEGATIVES_DIR [--variants 3]

``speed``: full-frame detection on the real dev frames with and without the glare-aware
tests, interleaved frame by frame (CPU time, one core, scaled to the reference core), and the
number of dev frames whose detection they change.

    .venv/bin/python benchmarks/glare_frames.py speed [--repeats 3]

``negatives``: the false-deck count on a ``deckland make-negatives`` folder whose every image
gets glare spots centred on its dark structures (:func:`add_glare`), so that glare lifts part
of each look-alike; run it with another checkout's interpreter to compare detectors.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deckland.eval.detector_eval import EllipseGuess, EllipseLabel, LabelKind, matches
from deckland.eval.scenarios import sample_scenario
from deckland.eval.trial import Method, build_setup, run_trial
from deckland.sim.config import load_sim_config
from deckland.sim.render import FrameJob, Renderer
from deckland.vision import DeckDetector
from deckland.vision.detector import refine_outer_edge
from deckland.vision.pattern import pattern_score

DEFAULT_DIR = Path("/tmp/glare/frames")
HEIGHT_BANDS_M = (0.5, 1.5, 2.5, 5.0)
#: The mission ignores detections below this confidence (``MissionConfig``'s default).
MISSION_MIN_CONFIDENCE = 0.5


def _glare_point(r: Renderer, job: FrameJob) -> tuple[float, float, float, float]:
    """Where the glare spot's centre falls: (x, y) in the deck frame (m), (u, v) pixels; NaN off.

    The same geometry as the renderer's glare (the sun's mirror point on the deck's plane).
    """
    nan = (math.nan,) * 4
    if not r.glare_active or job.truck is None:
        return nan
    cfg = r.config.truck
    hgt = cfg.deck.height_m
    s = r.sun_w
    w_t_c = job.w_t_c_m
    if w_t_c[2] <= hgt:
        return nan
    tpar = (w_t_c[2] - hgt) / s[2]
    p = np.array([w_t_c[0] + tpar * s[0], w_t_c[1] + tpar * s[1], hgt])
    pt = job.truck.to_truck(p)
    pc = job.w_R_c.T @ (p - w_t_c)
    if pc[2] <= 1e-3:
        return nan
    uv = r.K @ pc
    return (float(pt[0] - cfg.deck_center_x_m), float(pt[1]),
            float(uv[0] / uv[2] - 0.5), float(uv[1] / uv[2] - 0.5))


def record(family: str, seed: int, out: Path) -> dict[str, Any]:
    """Fly one trial and save its labelled frames (module docstring); the trial's summary."""
    kept: list[dict[str, Any]] = []
    draw0 = Renderer.draw

    def draw(self: Renderer, job: FrameJob) -> np.ndarray:
        img = draw0(self, job)
        if job.truck is None:
            return img
        deck_z = job.truck.position_w_m[2] + self.config.truck.deck.height_m
        height = float(job.w_t_c_m[2] - deck_z)
        if not 0.5 <= height <= 5.0:
            return img
        lab = self.deck_outer_ellipse_px(job.w_R_c, job.w_t_c_m, job.truck)
        if lab is None:
            return img
        (cx, cy), (ax, ay), ang = lab
        h, w = img.shape[:2]
        if not (0.0 <= cx <= w and 0.0 <= cy <= h):
            return img
        gx, gy, gu, gv = _glare_point(self, job)
        kept.append({"image": np.array(img, copy=True), "height_m": height,
                     "label": (float(cx) - 0.5, float(cy) - 0.5, float(ax), float(ay), ang),
                     "glare_deck_m": (gx, gy), "glare_px": (gu, gv)})
        return img

    scn = sample_scenario(family, seed)
    setup = build_setup(load_sim_config(**scn.sim_overrides()))
    Renderer.draw = draw  # type: ignore[method-assign]
    try:
        run = run_trial(setup, seed, Method.IBVS)
    finally:
        Renderer.draw = draw0  # type: ignore[method-assign]
    out.mkdir(parents=True, exist_ok=True)
    r = run.result
    summary = {"family": family, "seed": seed, "outcome": r.outcome.value,
               "tries": r.tries, "frames": len(kept), "glare": bool(scn.glare),
               "glare_strength": float(scn.glare_strength)}
    if kept:
        np.savez_compressed(
            out / f"{family}_{seed}.npz",
            images=np.stack([k["image"] for k in kept]),
            labels=np.array([k["label"] for k in kept]),
            height_m=np.array([k["height_m"] for k in kept]),
            glare_deck_m=np.array([k["glare_deck_m"] for k in kept]),
            glare_px=np.array([k["glare_px"] for k in kept]),
            summary=json.dumps(summary),
        )
    return summary


def _label(row: np.ndarray) -> EllipseLabel:
    return EllipseLabel("f", LabelKind.ELLIPSE, (float(row[0]), float(row[1])),
                        (float(row[2]), float(row[3])), float(row[4]))


def _in_image(row: np.ndarray, shape: tuple[int, int]) -> bool:
    """Whether the whole labelled ellipse lies inside the image (full-view frames)."""
    (cx, cy), (ax, ay), ang = (row[0], row[1]), (row[2], row[3]), row[4]
    pts = cv2.ellipse2Poly((int(cx), int(cy)), (int(ax / 2), int(ay / 2)), int(ang), 0, 360, 10)
    h, w = shape
    return bool((pts[:, 0] >= 0).all() and (pts[:, 0] < w).all() and (pts[:, 1] >= 0).all()
                and (pts[:, 1] < h).all())


def evaluate(folder: Path, pattern: str = "*.npz") -> dict[str, Any]:
    """Recall of the full-frame detector on the recorded frames (module docstring)."""
    det = DeckDetector()
    # per key: [frames, found (any confidence), found at the mission's floor, wrong ellipse]
    counts: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0, 0, 0])
    why: collections.Counter[str] = collections.Counter()
    missed: list[tuple[str, int]] = []
    files = sorted(folder.glob(pattern))
    if not files:
        raise SystemExit(f"no recorded frames under {folder}")
    for f in files:
        with np.load(f) as z:
            images, labels = z["images"], z["labels"]
            heights, glare_deck = z["height_m"], z["glare_deck_m"]
        for i in range(images.shape[0]):
            img, row = images[i], labels[i]
            height = float(heights[i])
            gx, gy = glare_deck[i]
            ring_glare = bool(math.isfinite(gx) and abs(math.hypot(gx, gy) - 0.5) <= 0.3)
            full = _in_image(row, img.shape)
            d = det.detect(img)
            ok = d is not None and matches(
                _label(row), EllipseGuess(tuple(d.center_px), tuple(d.axes_px), d.angle_deg))
            ok_floor = ok and d is not None and d.confidence >= MISSION_MIN_CONFIDENCE
            wrong = d is not None and not ok and d.confidence >= MISSION_MIN_CONFIDENCE
            band = next((f"{lo}-{hi} m" for lo, hi in itertools.pairwise(HEIGHT_BANDS_M)
                         if lo <= height < hi), "other")
            keys = ["all", f"all {band}"]
            if not full:
                keys += ["cut by the border", f"cut by the border {band}"]
            if ring_glare:
                keys += ["ring glare", f"ring glare {band}"]
                if full:
                    keys += ["ring glare, full view", f"ring glare, full view {band}"]
                else:
                    keys += ["ring glare, cut by the border",
                             f"ring glare, cut by the border {band}"]
            for k in keys:
                c = counts[k]
                c[0] += 1
                c[1] += int(ok)
                c[2] += int(ok_floor)
                c[3] += int(wrong)
            if not ok_floor and ring_glare and full:
                missed.append((f.name, i))
                rect = ((float(row[0]), float(row[1])), (float(row[2]), float(row[3])),
                        float(row[4]))
                ref = refine_outer_edge(img, rect)
                why[pattern_score(img, ref if ref is not None else rect,
                                  det.params).check.value] += 1
    return {
        "recall": {k: {"n": v[0], "found": v[1], "found_at_floor": v[2], "wrong": v[3],
                       "recall": v[1] / v[0], "recall_at_floor": v[2] / v[0]}
                   for k, v in sorted(counts.items())},
        "missed_ring_glare_full_view_check_of_label": dict(why),
        "missed": missed,
    }


def add_glare(gray: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``gray`` with a saturating Gaussian glare spot centred on one of its dark pixels.

    The spot (sigma 8-60 px, peak 120-255 grey levels, added and clipped as the renderer's
    glare) lands on a dark structure of the frame, where a look-alike ring, wheel or outline
    is, so that it lifts part of it as sun glare lifts part of the deck's ring.
    """
    med = float(np.median(gray))
    ys, xs = np.nonzero(gray < med - 40.0)
    if ys.size == 0:
        ys, xs = np.nonzero(gray <= np.percentile(gray, 5))
    k = int(rng.integers(ys.size))
    sig = float(rng.uniform(8.0, 60.0))
    peak = float(rng.uniform(120.0, 255.0))
    yy, xx = np.mgrid[0 : gray.shape[0], 0 : gray.shape[1]]
    spot = peak * np.exp(-0.5 * ((yy - ys[k]) ** 2 + (xx - xs[k]) ** 2) / sig**2)
    return np.clip(gray.astype(np.float64) + spot, 0, 255).astype(np.uint8)


def negatives_with_glare(folder: Path, variants: int, seed: int) -> dict[str, Any]:
    """False decks on a negatives folder with glare spots added (:func:`add_glare`).

    Every image of ``folder`` (``deckland make-negatives``) gets ``variants`` glare spots
    (one per copy), drawn from ``seed``; a detection at any confidence is a false deck.
    """
    from deckland.eval.detector_eval import NEGATIVE_SUFFIXES, read_gray_u8

    det = DeckDetector()
    rng = np.random.default_rng(seed)
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in NEGATIVE_SUFFIXES)
    if not files:
        raise SystemExit(f"no images under {folder}")
    per_kind: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0, 0])
    frames: list[dict[str, Any]] = []
    for f in files:
        gray = read_gray_u8(f, "negatives")
        kind = f.relative_to(folder).parts[0]
        for v in range(variants):
            d = det.detect(add_glare(gray, rng))
            c = per_kind[kind]
            c[0] += 1
            if d is not None:
                c[1] += 1
                c[2] += int(d.confidence >= MISSION_MIN_CONFIDENCE)
                frames.append({"file": f.relative_to(folder).as_posix(), "variant": v,
                               "confidence": round(float(d.confidence), 4),
                               "verified": bool(d.verified)})
    tot = [sum(c[i] for c in per_kind.values()) for i in range(3)]
    return {"frames": tot[0], "false_decks": tot[1], "false_decks_at_floor": tot[2],
            "per_kind": {k: {"frames": c[0], "false_decks": c[1], "at_floor": c[2]}
                         for k, c in sorted(per_kind.items())},
            "false_deck_frames": frames}


def speed_ab(dataset: Path, repeats: int) -> dict[str, Any]:
    """Full-frame detection with and without the glare-aware tests, interleaved frame by frame.

    Each dev frame is detected by both detectors in turn (``repeats`` times, order alternating;
    a frame's time is its median), so that the shared machine's drift hits both alike; the
    glare-off detector (``glare_min_contrast`` out of reach) runs exactly the plain tests. Also
    counts the dev frames whose detection differs between the two.
    """
    from _reference import dev_sequences, reference_canny_ms

    frames = [f for _, seq in dev_sequences(dataset) for f in seq]
    on = DeckDetector()
    off = DeckDetector(dataclasses.replace(on.params, glare_min_contrast=1e9))
    canny0 = reference_canny_ms()
    t_on: list[list[float]] = [[] for _ in frames]
    t_off: list[list[float]] = [[] for _ in frames]
    differ = 0
    for r in range(repeats):
        for i, img in enumerate(frames):
            pair = ((on, t_on), (off, t_off)) if (i + r) % 2 == 0 else ((off, t_off), (on, t_on))
            got = []
            for det, acc in pair:
                c0 = time.thread_time()
                got.append(det.detect(img))
                acc[i].append(1e3 * (time.thread_time() - c0))
            if r == 0:
                a, b = got
                same = (a is None) == (b is None) and (
                    a is None or b is None or (
                        np.array_equal(a.center_px, b.center_px)
                        and np.array_equal(a.axes_px, b.axes_px)
                        and a.confidence == b.confidence and a.verified == b.verified))
                differ += int(not same)
    canny = 0.5 * (canny0 + reference_canny_ms())
    med_on = [float(np.median(t)) for t in t_on]
    med_off = [float(np.median(t)) for t in t_off]

    def stats(ms: list[float]) -> dict[str, float]:
        p50 = float(np.percentile(ms, 50))
        return {"p50_ms": p50, "p99_ms": float(np.percentile(ms, 99)), "max_ms": max(ms),
                "fps_p50": 1e3 / p50, "fps_p50_ref": 1e3 / p50 * canny}

    return {"frames": len(frames), "canny_ms": canny, "glare_on": stats(med_on),
            "glare_off": stats(med_off), "detections_differ": differ}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("--family", required=True)
    rec.add_argument("--seeds", required=True, help="comma-separated trial seeds")
    rec.add_argument("--out", type=Path, default=DEFAULT_DIR)
    ev = sub.add_parser("eval")
    ev.add_argument("--dir", type=Path, default=DEFAULT_DIR)
    ev.add_argument("--json", type=Path, default=None)
    ev.add_argument("--files", default="*.npz", help="glob of the recordings to score")
    neg = sub.add_parser("negatives")
    neg.add_argument("folder", type=Path, help="a `deckland make-negatives` folder")
    neg.add_argument("--variants", type=int, default=3, help="glare spots per image")
    neg.add_argument("--seed", type=int, default=0)
    sp = sub.add_parser("speed")
    sp.add_argument("--dataset", type=Path, default=None)
    sp.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.cmd == "speed":
        from _reference import DEFAULT_DATASET

        res = speed_ab(args.dataset or DEFAULT_DATASET, args.repeats)
        print(json.dumps(res, indent=1))
        return 0
    if args.cmd == "negatives":
        print(json.dumps(negatives_with_glare(args.folder, args.variants, args.seed)))
        return 0
    if args.cmd == "record":
        for s in args.seeds.split(","):
            print(json.dumps(record(args.family, int(s), args.out)), flush=True)
        return 0
    res = evaluate(args.dir, args.files)
    print(f"{'frames':40s} {'n':>5s} {'recall':>7s} {'@0.5':>7s} {'wrong':>5s}")
    for k, v in res["recall"].items():
        print(f"{k:40s} {v['n']:5d} {v['recall']:7.3f} {v['recall_at_floor']:7.3f} "
              f"{v['wrong']:5d}")
    print("missed (ring glare, full view): check of the refined label:",
          res["missed_ring_glare_full_view_check_of_label"])
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
