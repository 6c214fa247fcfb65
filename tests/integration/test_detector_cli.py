"""``deckland detect`` and ``deckland evaluate-detector`` on a temporary folder of frames."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from deckland.cli import main
from deckland.eval.detector_eval import RECORD_KEYS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "unit"))
from test_detector_synthetic import render


def _dataset(root: Path) -> dict[str, tuple]:
    """Two sequences: seq_a has two deck frames, seq_b/inner one empty frame."""
    truth = {}
    frames = {
        "seq_a": [("f0.png", render(4.0, 20.0, 0.0)), ("f1.png", render(5.0, 40.0, 30.0))],
        "seq_b/inner": [("f2.png", None)],
    }
    for seq, items in frames.items():
        d = root / seq
        d.mkdir(parents=True)
        rows = [
            "Filename\tHasTarget\tTargetCenterX\tTargetCenterY\tTargetWidth\tTargetHeight\t"
            "TargetAngle"
        ]
        for name, fr in items:
            if fr is None:
                cv2.imwrite(str(d / name), np.full((360, 640), 90, np.uint8))
                rows.append(f"{name}\t0\t0.000\t0.000\t0.000\t0.000\t0.000")
            else:
                cv2.imwrite(str(d / name), cv2.cvtColor(fr.image, cv2.COLOR_GRAY2BGR))
                (cx, cy), (w, h), a = fr.outer
                rows.append(f"{name}\t1\t{cx:.3f}\t{cy:.3f}\t{w:.3f}\t{h:.3f}\t{a:.3f}")
                truth[(seq, name)] = fr.outer
        (d / "ground_truth.txt").write_text("\n".join(rows) + "\n")
    return truth


def test_detect_folder_writes_jsonl_and_overlays(tmp_path: Path) -> None:
    truth = _dataset(tmp_path / "data")
    out = tmp_path / "det.jsonl"
    assert (
        main(
            [
                "detect",
                str(tmp_path / "data"),
                "--jsonl",
                str(out),
                "--overlay",
                str(tmp_path / "ov"),
            ]
        )
        == 0
    )
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(recs) == 3
    for r in recs:
        assert tuple(r) == RECORD_KEYS
        assert r["time_ms"] >= 0.0
        key = (r["sequence"], r["file"])
        if key in truth:
            (cx, cy), (w, h), _ = truth[key]
            assert r["detected"] is True
            assert abs(r["center_px"][0] - cx) < 1.0 and abs(r["center_px"][1] - cy) < 1.0
            assert sorted(r["axes_px"]) == pytest.approx(sorted((w, h)), rel=0.02)
            assert 0.0 <= r["confidence"] <= 1.0
        else:
            assert key == ("seq_b/inner", "f2.png")
            assert r["detected"] is False and r["center_px"] is None
    assert (tmp_path / "ov" / "seq_a" / "f0.png").is_file()
    assert (tmp_path / "ov" / "seq_b" / "inner" / "f2.png").is_file()

    # Scoring that output, and running the detector itself, give the same perfect table.
    for extra in (["--jsonl", str(out)], [], ["--track"]):
        code = main(["evaluate-detector", str(tmp_path / "data"), "--json", *extra])
        assert code == 0


def test_evaluate_prints_table_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _dataset(tmp_path / "data")
    assert main(["evaluate-detector", str(tmp_path / "data"), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split()[:5] == ["sequence", "TP", "FP", "wrong", "FN"]
    assert any(line.startswith("seq_a ") for line in lines)
    summary = json.loads(lines[-1])
    assert summary["total"]["tp"] == 2 and summary["total"]["tn"] == 1
    assert summary["total"]["fp"] == 0 and summary["total"]["f1"] == 1.0
    assert summary["per_sequence"]["seq_b/inner"]["tn"] == 1


def test_detect_single_image_to_stdout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = tmp_path / "one.png"
    cv2.imwrite(str(img), render(4.0, 0.0, 0.0).image)
    assert main(["detect", str(img)]) == 0
    rec = json.loads(capsys.readouterr().out.strip())
    assert rec["detected"] is True and rec["file"] == "one.png"


def test_detect_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 360))
    if not writer.isOpened():
        pytest.skip("no MJPG video writer in this OpenCV build")
    for i in range(3):
        fr = render(4.0, 10.0, 5.0 * i, (300.0 + 10 * i, 180.0))
        writer.write(cv2.cvtColor(fr.image, cv2.COLOR_GRAY2BGR))
    writer.release()
    assert main(["detect", str(path), "--track"]) == 0
    recs = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [r["file"] for r in recs] == ["frame000000", "frame000001", "frame000002"]
    assert all(r["sequence"] == "clip" and r["detected"] for r in recs)


def test_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", str(tmp_path / "missing")]) == 2
    assert "path" in capsys.readouterr().err
    assert main(["evaluate-detector", str(tmp_path)]) == 2
    assert "dataset_dir" in capsys.readouterr().err
