"""Scoring rule of the MBZIRC deck dataset (deckland.eval.detector_eval)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deckland.eval.detector_eval import (
    RECORD_KEYS,
    Counts,
    EllipseGuess,
    EllipseLabel,
    LabelKind,
    Outcome,
    detection_record,
    evaluate,
    matches,
    read_detections_jsonl,
    read_ground_truth,
    score_frame,
)
from deckland.messages import DeckDetection

LABEL = EllipseLabel("f.jpg", LabelKind.ELLIPSE, (100.0, 50.0), (40.0, 80.0), 95.0)


def test_matching_rule_thresholds() -> None:
    # Centre within 0.1 * min(W, H) = 4 px; |dW| <= 4, |dH| <= 8.
    assert matches(LABEL, EllipseGuess((103.9, 50.0), (40.0, 80.0)))
    assert not matches(LABEL, EllipseGuess((104.1, 50.0), (40.0, 80.0)))
    assert matches(LABEL, EllipseGuess((100.0, 50.0), (43.9, 87.9)))
    assert not matches(LABEL, EllipseGuess((100.0, 50.0), (44.1, 80.0)))
    assert not matches(LABEL, EllipseGuess((100.0, 50.0), (40.0, 88.1)))
    assert matches(LABEL, EllipseGuess((102.0, 52.0), (40.0, 80.0)))  # 2.83 px
    assert not matches(LABEL, EllipseGuess((103.0, 53.0), (40.0, 80.0)))  # 4.24 px


def test_axes_are_compared_order_insensitively() -> None:
    # (w, h, a) and (h, w, a + 90) are the same ellipse.
    assert matches(LABEL, EllipseGuess((100.0, 50.0), (80.0, 40.0), 5.0))
    assert matches(LABEL, EllipseGuess((100.0, 50.0), (82.0, 41.0), 185.0))


def test_frame_outcomes() -> None:
    none = EllipseLabel("a", LabelKind.NO_DECK)
    unl = EllipseLabel("b", LabelKind.UNLABELLED)
    good = EllipseGuess((100.0, 50.0), (40.0, 80.0))
    bad = EllipseGuess((300.0, 50.0), (40.0, 80.0))
    assert score_frame(none, None) is Outcome.TN
    assert score_frame(none, good) is Outcome.FP
    assert score_frame(unl, good) is Outcome.IGNORED
    assert score_frame(unl, None) is Outcome.IGNORED
    assert score_frame(LABEL, good) is Outcome.TP
    assert score_frame(LABEL, bad) is Outcome.WRONG
    assert score_frame(LABEL, None) is Outcome.FN


def test_counts_scores() -> None:
    c = Counts(tp=8, fp=1, wrong=1, fn=2, tn=5, ignored=3)
    assert c.positives == 11
    assert c.precision == pytest.approx(0.8)
    assert c.recall == pytest.approx(8 / 11)
    assert c.f1 == pytest.approx(2 * 0.8 * (8 / 11) / (0.8 + 8 / 11))
    assert (c + c).tp == 16


def test_read_ground_truth_and_evaluate(tmp_path: Path) -> None:
    gt = tmp_path / "ground_truth.txt"
    gt.write_text(
        "Filename\tHasTarget\tTargetCenterX\tTargetCenterY\tTargetWidth\tTargetHeight\tTargetAngle\n"
        "a.jpg\t0\t0.000\t0.000\t0.000\t0.000\t0.000\n"
        "b.jpg\t1\t-1.000\t-1.000\t-1.000\t-1.000\t-1.000\n"
        "c.jpg\t1\t100.000\t50.000\t40.000\t80.000\t95.000\n"
    )
    rows = read_ground_truth(gt)
    assert [r.kind for r in rows] == [LabelKind.NO_DECK, LabelKind.UNLABELLED, LabelKind.ELLIPSE]
    assert rows[2].axes_px == (40.0, 80.0)
    res = evaluate(
        {"s": rows},
        {
            ("s", "a.jpg"): None,
            ("s", "b.jpg"): EllipseGuess((5.0, 5.0), (9.0, 9.0)),
            ("s", "c.jpg"): EllipseGuess((100.5, 50.0), (41.0, 79.0)),
        },
    )
    assert res.total == Counts(tp=1, tn=1, ignored=1)
    assert res.total.f1 == 1.0
    assert "total" in res.table()


def test_bad_ground_truth_names_the_path(tmp_path: Path) -> None:
    gt = tmp_path / "ground_truth.txt"
    gt.write_text("nope\n")
    with pytest.raises(ValueError, match="path"):
        read_ground_truth(gt)


def test_jsonl_round_trip(tmp_path: Path) -> None:
    det = DeckDetection(
        t_s=0.0,
        center_px=np.array([10.0, 20.0]),
        axes_px=np.array([30.0, 40.0]),
        angle_deg=12.5,
        confidence=0.75,
        features_px=np.zeros((5, 2)),
    )
    recs = [detection_record("s", "x.jpg", det, 1.25), detection_record("s", "y.jpg", None, 0.5)]
    assert all(tuple(r) == RECORD_KEYS for r in recs)
    path = tmp_path / "d.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    got = read_detections_jsonl(path)
    assert got[("s", "y.jpg")] is None
    g = got[("s", "x.jpg")]
    assert g is not None and g.center_px == (10.0, 20.0) and g.axes_px == (30.0, 40.0)
    path.write_text('{"sequence": "s"}\n')
    with pytest.raises(ValueError, match="detections"):
        read_detections_jsonl(path)
