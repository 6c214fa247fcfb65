"""``deckland detect PATH [--jsonl OUT] [--overlay DIR] [--track]``: find the deck in images.

PATH is an image (8- or 16-bit, grayscale or colour; a 16-bit one is scaled to 8 bits by its
sensor's bit depth, see :func:`deckland.vision.detector.to_gray_u8`), a folder (searched
recursively; a frame's sequence is its folder relative to PATH) or a video file (the
sequence is the video's stem, frames are named ``frame%06d``). One
JSON line per frame (keys :data:`deckland.eval.detector_eval.RECORD_KEYS`) goes to OUT, or to
standard output without ``--jsonl``. ``--overlay DIR`` writes each frame with the detection drawn
(green ellipse and the five IBVS features) under ``DIR/<sequence>/``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from deckland.eval.detector_eval import SequenceDetector, detection_record, read_gray_u8
from deckland.messages import DeckDetection
from deckland.vision import DeckDetector

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"})
VIDEO_SUFFIXES = frozenset({".mp4", ".avi", ".mov", ".mkv", ".webm", ".mpg", ".mpeg", ".m4v"})


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``detect`` subcommand."""
    p = subparsers.add_parser(
        "detect",
        help="detect the landing deck in an image, a folder of images or a video",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("path", type=Path, metavar="PATH", help="image, folder or video file")
    p.add_argument(
        "--jsonl", type=Path, metavar="OUT", help="write JSON lines here (default stdout)"
    )
    p.add_argument("--overlay", type=Path, metavar="DIR", help="write frames with detections here")
    p.add_argument(
        "--track",
        action="store_true",
        help="use the tracker within each sequence (frames in name order, 30 Hz time stamps)",
    )
    p.set_defaults(func=run)


def iter_frames(path: Path) -> Iterator[tuple[str, str, np.ndarray]]:
    """(sequence, file, grayscale image) for every frame under ``path``.

    Raises:
        ValueError: If ``path`` does not exist, holds no images, or cannot be read.
    """
    if path.is_dir():
        files = sorted(
            p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
        )
        if not files:
            raise ValueError(f"path: no images under {path}")
        for f in files:
            rel = f.parent.relative_to(path).as_posix()
            yield ("" if rel == "." else rel), f.name, _read(f)
        return
    if not path.is_file():
        raise ValueError(f"path: no such file or folder: {path}")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        yield path.parent.name, path.name, _read(path)
        return
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"path: cannot open {path} as an image or a video")
    try:
        i = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            yield path.stem, f"frame{i:06d}", gray
            i += 1
        if i == 0:
            raise ValueError(f"path: no frames in video {path}")
    finally:
        cap.release()


def _read(f: Path) -> np.ndarray:
    return read_gray_u8(f, "path")


def draw_detection(gray: np.ndarray, det: DeckDetection | None) -> np.ndarray:
    """BGR copy of ``gray`` with the detection's ellipse and features drawn."""
    out = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    if det is None:
        cv2.putText(out, "no deck", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 255), 2)
        return out
    rect = (
        (float(det.center_px[0]), float(det.center_px[1])),
        (float(det.axes_px[0]), float(det.axes_px[1])),
        float(det.angle_deg),
    )
    cv2.ellipse(out, rect, (0, 255, 0), 1, cv2.LINE_AA)
    for x, y in det.features_px:
        cv2.circle(out, (round(float(x)), round(float(y))), 3, (0, 0, 255), -1)
    cv2.putText(
        out, f"{det.confidence:.2f}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 0), 2
    )
    return out


def run(args: argparse.Namespace) -> int:
    """Run the detector over PATH and write JSON lines (and overlays)."""
    find = SequenceDetector(DeckDetector(), args.track)
    sink: TextIO = sys.stdout
    opened = None
    if args.jsonl is not None:
        args.jsonl.parent.mkdir(parents=True, exist_ok=True)
        opened = args.jsonl.open("w")
        sink = opened
    try:
        for seq, name, gray in iter_frames(args.path):
            t0 = time.perf_counter()
            det = find(seq, gray)
            ms = 1e3 * (time.perf_counter() - t0)
            sink.write(json.dumps(detection_record(seq, name, det, ms)) + "\n")
            if args.overlay is not None:
                out_dir = args.overlay / seq
                out_dir.mkdir(parents=True, exist_ok=True)
                target = out_dir / (name if Path(name).suffix else f"{name}.png")
                if not cv2.imwrite(str(target), draw_detection(gray, det)):
                    raise ValueError(f"overlay: cannot write {target}")
    finally:
        if opened is not None:
            opened.close()
    return 0
