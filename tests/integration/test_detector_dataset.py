"""Deck detector on the real MBZIRC frames of ../shared (dev split, 952 frames, 10 sequences).

Floors are set below the measured figures (F1 0.992 detect, 0.992 track at the time of writing)
so that a regression fails, not a fluctuation; they are the issue's target (F1 >= 0.98).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from deckland.eval.detector_eval import evaluate, guesses_from_records, run_on_dataset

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
    # No sequence may collapse (one parameter set for all of them).
    for name, counts in result.per_sequence.items():
        assert counts.f1 >= 0.9, (name, result.table())
