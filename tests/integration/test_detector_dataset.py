"""Deck detector on the real MBZIRC frames of ../shared (dev split, 952 frames, 10 sequences).

Floors are set below the measured figures (F1 0.994 detect and track at the time of writing)
so that a regression fails, not a fluctuation; they are the issue's target (F1 >= 0.98).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from deckland.eval.detector_eval import (
    EllipseGuess,
    evaluate,
    guesses_from_records,
    run_on_dataset,
)

DATASET = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mbzirc_deck"

pytestmark = pytest.mark.skipif(
    not (DATASET / "new_target_1" / "ground_truth.txt").is_file(),
    reason=f"MBZIRC deck frames not found at {DATASET} (../shared is absent)",
)


@pytest.mark.parametrize("track", [False, True], ids=["detect", "track"])
def test_f1_on_the_dev_frames(track: bool) -> None:
    labels, records = run_on_dataset(DATASET, track=track)
    assert sum(len(v) for v in labels.values()) == 952
    result = evaluate(labels, guesses_from_records(records))
    total = result.total
    assert total.positives == 786
    assert total.f1 >= 0.98, result.table()
    assert total.precision >= 0.995, result.table()
    # No sequence may collapse (one parameter set for all of them). The tracker spreads the
    # full-frame search over frames (a bounded cost per frame), so a deck entering the view
    # may be found a frame or two later: on the shortest sequence (5 decks) that one frame
    # alone is 0.11 of F1, hence a missed frame is allowed there.
    for name, counts in result.per_sequence.items():
        assert counts.f1 >= 0.9 or (track and counts.fn <= 1), (name, result.table())


def test_f1_under_lower_contrast_blur_and_noise() -> None:
    """Changing light and motion blur: every second dev frame with its contrast reduced to 60 %,
    a 1 px Gaussian blur and sensor noise (sigma 2 grey levels) still scores F1 >= 0.96
    (measured 0.98; halving the contrast with sigma-4 noise gives 0.97, misses mostly small
    grey-ringed decks of 2017-02-22)."""
    import cv2
    import numpy as np

    from deckland.eval.detector_eval import find_sequences, read_ground_truth
    from deckland.vision import DeckDetector

    rng = np.random.default_rng(0)
    det = DeckDetector()
    labels = {}
    guesses = {}
    for seq in find_sequences(DATASET):
        rows = read_ground_truth(seq / "ground_truth.txt")[::2]
        labels[seq.name] = rows
        for lab in rows:
            img = cv2.imread(str(seq / lab.file), cv2.IMREAD_GRAYSCALE).astype(np.float32)
            img = cv2.GaussianBlur(0.6 * img + 80.0, (0, 0), 1.0)
            img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
            out = det.detect(np.clip(np.rint(img), 0, 255).astype(np.uint8))
            guesses[(seq.name, lab.file)] = (
                None
                if out is None
                else EllipseGuess(tuple(out.center_px), tuple(out.axes_px), out.angle_deg)
            )
    result = evaluate(labels, guesses)
    assert result.total.f1 >= 0.96, result.table()
    assert result.total.precision >= 0.99, result.table()
