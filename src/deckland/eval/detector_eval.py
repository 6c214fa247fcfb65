"""Scoring deck detections against the MBZIRC deck dataset's labels, with its authors' rule.

Each sequence folder holds ``ground_truth.txt`` (tab separated, header ``Filename HasTarget
TargetCenterX TargetCenterY TargetWidth TargetHeight TargetAngle``), one OpenCV RotatedRect of the
deck's outer black circle per frame. The rule (dataset README): a detection matches a label when
its centre is within ``0.1 * min(W, H)`` of the label's centre and ``|dW| <= 0.1 W`` and
``|dH| <= 0.1 H`` (angle not checked).

Axis order: a RotatedRect ``(w, h, a)`` and ``(h, w, a + 90)`` are the same ellipse, so the
pairing of the detection's axes with the label's would depend on the angle conventions of two
fitters. Every label in the dev split has ``W <= H`` (``cv2.fitEllipse``'s convention); we compare
*sorted* axes: detection ``(min, max)`` against label ``(min(W, H), max(W, H))``. This is the
order-insensitive comparison and equals the literal rule whenever both sides use the same
convention.

Outcome of one frame:

- label ``HasTarget = 0``: a detection is a false positive (FP), none is a true negative;
- label with an ellipse: a matching detection is a TP, a non-matching one is *wrong* (it counts
  against precision and, as the label is missed, against recall), none is a false negative (FN);
- label ``HasTarget = 1`` with ``-1`` values (deck present, no ellipse): ignored either way.

``precision = TP / (TP + FP + wrong)``, ``recall = TP / labelled positives``.
"""

from __future__ import annotations

import enum
import json
import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from deckland.messages import DeckDetection
from deckland.vision import DeckDetector, DeckTracker
from deckland.vision.detector import to_gray_u8

GROUND_TRUTH_FILE = "ground_truth.txt"
_HEADER = (
    "Filename",
    "HasTarget",
    "TargetCenterX",
    "TargetCenterY",
    "TargetWidth",
    "TargetHeight",
    "TargetAngle",
)


class LabelKind(enum.Enum):
    """What a ground-truth row says about its frame."""

    NO_DECK = "no_deck"
    ELLIPSE = "ellipse"
    UNLABELLED = "unlabelled"


class Outcome(enum.Enum):
    """Score of one frame."""

    TP = "tp"
    FP = "fp"
    WRONG = "wrong"
    FN = "fn"
    TN = "tn"
    IGNORED = "ignored"


@dataclass(frozen=True)
class EllipseLabel:
    """One ground-truth row.

    Attributes:
        file: Image file name inside the sequence folder.
        kind: Whether the frame has no deck, an ellipse label, or an unlabelled deck.
        center_px: (x, y) centre, pixels (NaN unless ``kind`` is ``ELLIPSE``).
        axes_px: (w, h) full axes, pixels.
        angle_deg: RotatedRect angle, degrees.
    """

    file: str
    kind: LabelKind
    center_px: tuple[float, float] = (math.nan, math.nan)
    axes_px: tuple[float, float] = (math.nan, math.nan)
    angle_deg: float = math.nan


@dataclass(frozen=True)
class EllipseGuess:
    """A detection in the units of the label (RotatedRect), or ``None`` for no detection."""

    center_px: tuple[float, float]
    axes_px: tuple[float, float]
    angle_deg: float = 0.0


def read_ground_truth(path: Path) -> list[EllipseLabel]:
    """Parse one ``ground_truth.txt``.

    Raises:
        ValueError: If the header or a row is malformed (message names ``path`` and the line).
    """
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines or tuple(lines[0].split()) != _HEADER:
        raise ValueError(f"path: {path} does not start with the header {' '.join(_HEADER)}")
    out: list[EllipseLabel] = []
    for lineno, line in enumerate(lines[1:], start=2):
        parts = line.split()
        if len(parts) != len(_HEADER):
            raise ValueError(f"path: {path}:{lineno}: expected 7 fields, got {len(parts)}")
        name = parts[0]
        try:
            has, cx, cy, w, h, a = int(parts[1]), *(float(p) for p in parts[2:])
        except ValueError as exc:
            raise ValueError(f"path: {path}:{lineno}: bad number in {line!r}") from exc
        if has == 0:
            out.append(EllipseLabel(name, LabelKind.NO_DECK))
        elif w <= 0.0 or h <= 0.0:
            out.append(EllipseLabel(name, LabelKind.UNLABELLED))
        else:
            out.append(EllipseLabel(name, LabelKind.ELLIPSE, (cx, cy), (w, h), a))
    return out


def find_sequences(dataset_dir: Path) -> list[Path]:
    """Sequence folders (those holding ``ground_truth.txt``) under ``dataset_dir``, sorted."""
    if not dataset_dir.is_dir():
        raise ValueError(f"dataset_dir: not a directory: {dataset_dir}")
    seqs = sorted(p.parent for p in dataset_dir.rglob(GROUND_TRUTH_FILE))
    if not seqs:
        raise ValueError(f"dataset_dir: no {GROUND_TRUTH_FILE} under {dataset_dir}")
    return seqs


def matches(label: EllipseLabel, guess: EllipseGuess) -> bool:
    """The dataset's matching rule, with order-insensitive axes (module docstring)."""
    lw, lh = sorted(label.axes_px)
    gw, gh = sorted(guess.axes_px)
    dx = guess.center_px[0] - label.center_px[0]
    dy = guess.center_px[1] - label.center_px[1]
    return math.hypot(dx, dy) <= 0.1 * lw and abs(gw - lw) <= 0.1 * lw and abs(gh - lh) <= 0.1 * lh


def score_frame(label: EllipseLabel, guess: EllipseGuess | None) -> Outcome:
    """The outcome of one frame (module docstring)."""
    if label.kind is LabelKind.UNLABELLED:
        return Outcome.IGNORED
    if label.kind is LabelKind.NO_DECK:
        return Outcome.TN if guess is None else Outcome.FP
    if guess is None:
        return Outcome.FN
    return Outcome.TP if matches(label, guess) else Outcome.WRONG


@dataclass(frozen=True)
class Counts:
    """Frame outcomes of one sequence (or the total) and the derived scores."""

    tp: int = 0
    fp: int = 0
    wrong: int = 0
    fn: int = 0
    tn: int = 0
    ignored: int = 0

    @property
    def positives(self) -> int:
        """Frames with an ellipse label."""
        return self.tp + self.wrong + self.fn

    @property
    def precision(self) -> float:
        """TP / (TP + FP + wrong); 1 when nothing was detected."""
        den = self.tp + self.fp + self.wrong
        return self.tp / den if den else 1.0

    @property
    def recall(self) -> float:
        """TP / labelled positives; 1 when there are none."""
        return self.tp / self.positives if self.positives else 1.0

    @property
    def f1(self) -> float:
        """Harmonic mean of precision and recall."""
        p, r = self.precision, self.recall
        return 2.0 * p * r / (p + r) if p + r > 0.0 else 0.0

    def __add__(self, other: Counts) -> Counts:
        return Counts(
            self.tp + other.tp,
            self.fp + other.fp,
            self.wrong + other.wrong,
            self.fn + other.fn,
            self.tn + other.tn,
            self.ignored + other.ignored,
        )

    @classmethod
    def from_outcomes(cls, outcomes: Iterable[Outcome]) -> Counts:
        """Count a sequence of frame outcomes."""
        n = dict.fromkeys(Outcome, 0)
        for o in outcomes:
            n[o] += 1
        return cls(
            n[Outcome.TP],
            n[Outcome.FP],
            n[Outcome.WRONG],
            n[Outcome.FN],
            n[Outcome.TN],
            n[Outcome.IGNORED],
        )

    def as_dict(self) -> dict[str, float | int]:
        """Counts and scores as a JSON-friendly dict."""
        return {
            "tp": self.tp,
            "fp": self.fp,
            "wrong": self.wrong,
            "fn": self.fn,
            "tn": self.tn,
            "ignored": self.ignored,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
        }


@dataclass(frozen=True)
class FrameScore:
    """One frame's label, detection and outcome."""

    sequence: str
    file: str
    outcome: Outcome
    label: EllipseLabel
    guess: EllipseGuess | None


@dataclass(frozen=True)
class EvaluationResult:
    """Per-sequence and total counts, and every frame's score."""

    per_sequence: Mapping[str, Counts]
    frames: tuple[FrameScore, ...]

    @property
    def total(self) -> Counts:
        """Sum over sequences."""
        out = Counts()
        for c in self.per_sequence.values():
            out = out + c
        return out

    def table(self) -> str:
        """A fixed-width text table: one row per sequence and a total row."""
        name_w = max([len("total"), *(len(s) for s in self.per_sequence)])
        head = (
            f"{'sequence':<{name_w}}  {'TP':>5} {'FP':>4} {'wrong':>5} {'FN':>4} "
            f"{'prec':>6} {'recall':>6} {'F1':>6}"
        )
        rows = [head, "-" * len(head)]
        items = [*self.per_sequence.items(), ("total", self.total)]
        for i, (name, c) in enumerate(items):
            if i == len(items) - 1:
                rows.append("-" * len(head))
            rows.append(
                f"{name:<{name_w}}  {c.tp:>5} {c.fp:>4} {c.wrong:>5} {c.fn:>4} "
                f"{c.precision:>6.3f} {c.recall:>6.3f} {c.f1:>6.3f}"
            )
        return "\n".join(rows)


def evaluate(
    labels: Mapping[str, list[EllipseLabel]],
    guesses: Mapping[tuple[str, str], EllipseGuess | None],
) -> EvaluationResult:
    """Score detections against labels.

    Args:
        labels: Sequence name -> its ground-truth rows.
        guesses: (sequence, file) -> detection or None; a missing key counts as no detection.
    """
    per_seq: dict[str, Counts] = {}
    frames: list[FrameScore] = []
    for seq, rows in labels.items():
        outs = []
        for lab in rows:
            g = guesses.get((seq, lab.file))
            o = score_frame(lab, g)
            outs.append(o)
            frames.append(FrameScore(seq, lab.file, o, lab, g))
        per_seq[seq] = Counts.from_outcomes(outs)
    return EvaluationResult(per_seq, tuple(frames))


# --------------------------------------------------------------------------------------------
# detections as JSON lines (the format of ``deckland detect --jsonl``)

#: Keys of one JSON line; ``center_px``, ``axes_px``, ``angle_deg`` and ``confidence`` are null
#: when ``detected`` is false.
RECORD_KEYS = (
    "sequence",
    "file",
    "detected",
    "center_px",
    "axes_px",
    "angle_deg",
    "confidence",
    "time_ms",
)


def detection_record(
    sequence: str, file: str, detection: DeckDetection | None, time_ms: float
) -> dict[str, object]:
    """One JSON-line record (keys :data:`RECORD_KEYS`) for a frame's detection or None."""
    if detection is None:
        return {
            "sequence": sequence,
            "file": file,
            "detected": False,
            "center_px": None,
            "axes_px": None,
            "angle_deg": None,
            "confidence": None,
            "time_ms": round(float(time_ms), 4),
        }
    return {
        "sequence": sequence,
        "file": file,
        "detected": True,
        "center_px": [round(float(v), 4) for v in detection.center_px],
        "axes_px": [round(float(v), 4) for v in detection.axes_px],
        "angle_deg": round(float(detection.angle_deg), 4),
        "confidence": round(float(detection.confidence), 4),
        "time_ms": round(float(time_ms), 4),
    }


def read_detections_jsonl(path: Path) -> dict[tuple[str, str], EllipseGuess | None]:
    """Parse ``deckland detect --jsonl`` output into (sequence, file) -> detection or None.

    Raises:
        ValueError: On a malformed line (naming ``path`` and the line number).
    """
    out: dict[tuple[str, str], EllipseGuess | None] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            key = (str(rec["sequence"]), str(rec["file"]))
            if rec["detected"]:
                cx, cy = (float(v) for v in rec["center_px"])
                w, h = (float(v) for v in rec["axes_px"])
                out[key] = EllipseGuess((cx, cy), (w, h), float(rec.get("angle_deg") or 0.0))
            else:
                out[key] = None
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"detections: {path}:{lineno}: bad record ({exc})") from exc
    return out


def guess_from_detection(detection: DeckDetection | None) -> EllipseGuess | None:
    """The RotatedRect of a detection, for :func:`evaluate`."""
    if detection is None:
        return None
    return EllipseGuess(
        (float(detection.center_px[0]), float(detection.center_px[1])),
        (float(detection.axes_px[0]), float(detection.axes_px[1])),
        float(detection.angle_deg),
    )


class SequenceDetector:
    """The deck in frame after frame: detected in each alone, or tracked within each sequence.

    With ``track`` every sequence gets its own :class:`DeckTracker`, its frames time-stamped
    ``index / 30`` s in the order they are given (a 30 Hz camera).
    """

    def __init__(self, detector: DeckDetector, track: bool) -> None:
        self.detector = detector
        self.track = track
        self._trackers: dict[str, DeckTracker] = {}
        self._counts: dict[str, int] = {}

    def __call__(self, sequence: str, gray: np.ndarray) -> DeckDetection | None:
        """The detection in the next frame of ``sequence`` (None if no deck)."""
        if not self.track:
            return self.detector.detect(gray)
        tracker = self._trackers.setdefault(sequence, DeckTracker(self.detector))
        n = self._counts.get(sequence, 0)
        self._counts[sequence] = n + 1
        return tracker.update(gray, n / 30.0)


def run_on_dataset(
    dataset_dir: Path, detector: DeckDetector | None = None, track: bool = False
) -> tuple[dict[str, list[EllipseLabel]], list[dict[str, object]]]:
    """Run the detector (or a tracker per sequence, frames in label order) on a dataset.

    Args:
        dataset_dir: Folder whose sub-folders hold ``ground_truth.txt`` and the frames.
        detector: Detector to use; default parameters if None.
        track: Use :class:`DeckTracker` (time stamps ``index / 30`` s) instead of per-frame
            full detection.

    Returns:
        The labels per sequence and one :func:`detection_record` per labelled frame.
    """
    det = detector if detector is not None else DeckDetector()
    labels: dict[str, list[EllipseLabel]] = {}
    records: list[dict[str, object]] = []
    for seq_dir in find_sequences(dataset_dir):
        name = seq_dir.relative_to(dataset_dir).as_posix()
        rows = read_ground_truth(seq_dir / GROUND_TRUTH_FILE)
        labels[name] = rows
        tracker = DeckTracker(det) if track else None
        for i, lab in enumerate(rows):
            image = cv2.imread(str(seq_dir / lab.file), cv2.IMREAD_GRAYSCALE)
            if image is None:
                raise ValueError(f"dataset_dir: cannot read image {seq_dir / lab.file}")
            t0 = time.perf_counter()
            found = tracker.update(image, i / 30.0) if tracker is not None else det.detect(image)
            ms = 1e3 * (time.perf_counter() - t0)
            records.append(detection_record(name, lab.file, found, ms))
    return labels, records


def guesses_from_records(
    records: Iterable[Mapping[str, object]],
) -> dict[tuple[str, str], EllipseGuess | None]:
    """(sequence, file) -> detection, from :func:`detection_record` dicts."""
    out: dict[tuple[str, str], EllipseGuess | None] = {}
    for rec in records:
        key = (str(rec["sequence"]), str(rec["file"]))
        if rec["detected"]:
            c = rec["center_px"]
            a = rec["axes_px"]
            if not isinstance(c, list | tuple) or not isinstance(a, list | tuple):
                raise ValueError(f"records: center_px/axes_px must be lists in {key}")
            ang = rec["angle_deg"]
            out[key] = EllipseGuess(
                (float(c[0]), float(c[1])),
                (float(a[0]), float(a[1])),
                float(ang) if isinstance(ang, int | float) else 0.0,
            )
        else:
            out[key] = None
    return out


# --------------------------------------------------------------------------------------------
# negatives: folders of frames without the deck

#: Image suffixes read from a negatives folder.
NEGATIVE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"})


def read_gray_u8(path: Path, name: str = "path") -> np.ndarray:
    """Read an image file (8- or 16-bit, grayscale or colour) as 8-bit grayscale.

    8-bit files are decoded as ``cv2.IMREAD_GRAYSCALE`` does; 16-bit ones are scaled by their
    bit depth (:func:`deckland.vision.detector.to_gray_u8`).

    Raises:
        ValueError: If the file cannot be read as an image (naming ``name`` and the path).
    """
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise ValueError(f"{name}: cannot read image {path}")
    return to_gray_u8(img, f"{name} {path}")


@dataclass(frozen=True)
class NegativeFrameResult:
    """One negative frame: where it is and what the detector said.

    Attributes:
        file: Path relative to the negatives folder (POSIX).
        kind: Its first folder (the scene kind of ``deckland make-negatives``), or "".
        shape: (height, width) of the frame as read, pixels.
        detection: The detection (every one is false), or None.
        confidence: Its confidence, or None.
        verified: Its ``verified`` flag, or None.
    """

    file: str
    kind: str
    shape: tuple[int, int]
    detection: EllipseGuess | None
    confidence: float | None = None
    verified: bool | None = None


@dataclass(frozen=True)
class NegativesResult:
    """False positives of the detector on frames that hold no deck."""

    frames: tuple[NegativeFrameResult, ...]

    @property
    def false_positives(self) -> tuple[NegativeFrameResult, ...]:
        """The frames with a detection."""
        return tuple(f for f in self.frames if f.detection is not None)

    @property
    def rate(self) -> float:
        """False positives per frame (0 for an empty set)."""
        return len(self.false_positives) / len(self.frames) if self.frames else 0.0

    def per_kind(self) -> dict[str, tuple[int, int]]:
        """Kind -> (false positives, frames)."""
        out: dict[str, tuple[int, int]] = {}
        for f in self.frames:
            fp, n = out.get(f.kind, (0, 0))
            out[f.kind] = (fp + (f.detection is not None), n + 1)
        return dict(sorted(out.items()))

    def summary(self) -> dict[str, object]:
        """JSON-friendly figures: counts, rate, frames with a detection, confidence range."""
        fps = self.false_positives
        confs = [f.confidence for f in fps if f.confidence is not None]
        return {
            "frames": len(self.frames),
            "false_positives": len(fps),
            "false_positives_verified": sum(1 for f in fps if f.verified),
            "rate": self.rate,
            "confidence_range": [min(confs), max(confs)] if confs else None,
            "per_kind": {
                k: {"false_positives": a, "frames": b} for k, (a, b) in self.per_kind().items()
            },
            "false_positive_frames": [
                {
                    "file": f.file,
                    "confidence": f.confidence,
                    "verified": f.verified,
                    "center_px": list(f.detection.center_px) if f.detection else None,
                    "axes_px": list(f.detection.axes_px) if f.detection else None,
                }
                for f in fps
            ],
        }

    def table(self) -> str:
        """Fixed-width text: false positives per kind and in total, then each such frame."""
        kinds = self.per_kind()
        name_w = max([len("total"), *(len(k or ".") for k in kinds)])
        head = f"{'kind':<{name_w}}  {'frames':>6} {'FP':>4} {'FP/frame':>8}"
        rows = [head, "-" * len(head)]
        for k, (fp, n) in kinds.items():
            rows.append(f"{k or '.':<{name_w}}  {n:>6} {fp:>4} {fp / n if n else 0.0:>8.4f}")
        rows.append("-" * len(head))
        n_fp = len(self.false_positives)
        rows.append(f"{'total':<{name_w}}  {len(self.frames):>6} {n_fp:>4} {self.rate:>8.4f}")
        confs = [f.confidence for f in self.false_positives if f.confidence is not None]
        if confs:
            n_ver = sum(1 for f in self.false_positives if f.verified)
            rows.append(
                f"false positives: {n_fp} ({n_ver} verified), confidence {min(confs):.3f}-"
                f"{max(confs):.3f}"
            )
            for f in self.false_positives:
                rows.append(
                    f"  {f.file}  confidence {f.confidence:.3f}"
                    f"{'' if f.verified else ' (unverified)'}"
                )
        return "\n".join(rows)


def run_on_negatives(
    negatives_dir: Path, detector: DeckDetector | None = None, track: bool = False
) -> NegativesResult:
    """Run the detector (or a tracker per folder, frames in name order) on frames without a deck.

    Args:
        negatives_dir: Folder searched recursively for images (see :data:`NEGATIVE_SUFFIXES`).
        detector: Detector to use; default parameters if None.
        track: Use a :class:`DeckTracker` per folder (time stamps ``index / 30`` s; a frame of
            another size restarts its track).

    Raises:
        ValueError: If the folder does not exist, holds no images, or an image is unreadable.
    """
    if not negatives_dir.is_dir():
        raise ValueError(f"negatives: not a directory: {negatives_dir}")
    files = sorted(
        p for p in negatives_dir.rglob("*") if p.is_file() and p.suffix.lower() in NEGATIVE_SUFFIXES
    )
    if not files:
        raise ValueError(f"negatives: no images under {negatives_dir}")
    det = detector if detector is not None else DeckDetector()
    find = SequenceDetector(det, track)
    out: list[NegativeFrameResult] = []
    for f in files:
        rel = f.relative_to(negatives_dir)
        kind = rel.parts[0] if len(rel.parts) > 1 else ""
        gray = read_gray_u8(f, "negatives")
        found = find(rel.parent.as_posix(), gray)
        out.append(
            NegativeFrameResult(
                rel.as_posix(),
                kind,
                (int(gray.shape[0]), int(gray.shape[1])),
                guess_from_detection(found),
                None if found is None else round(float(found.confidence), 4),
                None if found is None else bool(found.verified),
            )
        )
    return NegativesResult(tuple(out))
