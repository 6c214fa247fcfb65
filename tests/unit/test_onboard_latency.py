"""The onboard compute-latency pipeline and the latency compensator's history."""

from __future__ import annotations

import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from deckland.cli import main
from deckland.control.prediction import propagate_plane_features
from deckland.frames import body_R_camera
from deckland.messages import DeckDetection, GimbalAngles
from deckland.mission.compensation import LatencyCompensator
from deckland.mission.onboard import (
    ComputeLatencyTracker,
    ComputeModel,
    canny_ms,
    yardstick_frame,
)

FRAME_DT = 1.0 / 30.0


class FakeTracker:
    """Finds the deck in every frame whose first pixel is non-zero; records what it processed."""

    def __init__(self, spin_s: float = 0.0) -> None:
        self.processed: list[float] = []
        self.spin_s = spin_s

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        self.processed.append(t_s)
        if self.spin_s > 0:
            c0 = time.thread_time()
            while time.thread_time() - c0 < self.spin_s:
                pass
        if image[0, 0] == 0:
            return None
        z2 = np.zeros(2)
        return DeckDetection(t_s, z2, np.ones(2), 0.0, 1.0, np.zeros((5, 2)))

    def reset(self) -> None:
        self.processed.clear()


def frames(n: int) -> list[tuple[np.ndarray, float]]:
    return [(np.ones((2, 2), dtype=np.uint8), k * FRAME_DT) for k in range(n)]


def test_fixed_latency_pipeline_skips_busy_frames_and_takes_the_newest() -> None:
    """0.1 s per frame at 30 Hz: frame 0 is ready at 0.1 s, delivered with frame 3; the
    detector then takes frame 3 (the newest waiting: frames 1 and 2 were replaced)."""
    inner = FakeTracker()
    trk = ComputeLatencyTracker(inner, ComputeModel(latency_s=0.1))
    delivered: list[tuple[int, float]] = []
    pending: list[bool] = []
    for k, (img, t) in enumerate(frames(13)):
        det = trk.update(img, t)
        pending.append(trk.pending)
        if det is not None:
            delivered.append((k, det.t_s))
    # processing starts: frame 0 at 0; busy until 0.1 -> frame 3 (t=0.1) taken at 0.1
    assert inner.processed == pytest.approx([0.0, 3 * FRAME_DT, 6 * FRAME_DT, 9 * FRAME_DT,
                                             12 * FRAME_DT])
    # each result is delivered with the first frame at or after its ready time
    assert [k for k, _ in delivered] == [3, 6, 9, 12]
    assert [t for _, t in delivered] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert pending[:3] == [True, True, True] and pending[3] is False
    assert trk.frames_skipped == 8  # frames 1, 2, 4, 5, 7, 8, 10, 11 never processed


def test_latency_between_frames_waits_for_the_newest_frame() -> None:
    """0.05 s: frame 0 ready at 0.05 (delivered at frame 2); frame 1 waited and starts at 0.05."""
    inner = FakeTracker()
    trk = ComputeLatencyTracker(inner, ComputeModel(latency_s=0.05))
    out = [trk.update(img, t) for img, t in frames(6)]
    assert inner.processed[:2] == pytest.approx([0.0, FRAME_DT])
    assert out[2] is not None and out[2].t_s == pytest.approx(0.0)
    # frame 1 started at 0.05, ready at 0.10: delivered with frame 3 (t = 0.1)
    assert out[3] is not None and out[3].t_s == pytest.approx(FRAME_DT)


def test_a_miss_is_a_result_and_no_model_is_transparent() -> None:
    inner = FakeTracker()
    trk = ComputeLatencyTracker(inner, ComputeModel(latency_s=0.05))
    blank = np.zeros((2, 2), dtype=np.uint8)
    assert trk.update(blank, 0.0) is None and trk.pending
    assert trk.update(blank, FRAME_DT) is None and trk.pending
    assert trk.update(blank, 2 * FRAME_DT) is None and not trk.pending  # a miss delivered
    off = ComputeLatencyTracker(FakeTracker(), ComputeModel())
    d = off.update(np.ones((2, 2), dtype=np.uint8), 1.0)
    assert d is not None and d.t_s == 1.0 and not off.pending
    # time going backwards: the frame is dropped, not processed
    assert trk.update(blank, 0.0) is None
    trk.reset()
    assert inner.processed == []


def test_slowdown_uses_measured_cpu_time_on_the_reference_scale() -> None:
    """A 10 ms CPU run on a machine whose Canny takes 2 ms is 5 ms on the reference core;
    a computer 4 times slower than that takes 20 ms."""
    inner = FakeTracker(spin_s=0.01)
    trk = ComputeLatencyTracker(inner, ComputeModel(slowdown=4.0, canny_ms=2.0))
    trk.update(np.ones((2, 2), dtype=np.uint8), 0.0)
    assert trk.last_compute_s >= 0.02 - 1e-6
    assert trk.last_compute_s < 0.2
    assert canny_ms(repeats=3) > 0.0


DEV_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "mbzirc_deck"


def test_yardstick_frame_is_deterministic_and_edged_like_the_dev_frames() -> None:
    """The calibration frame is the same every time and, as the benchmarks' yardstick (the first
    frame of each real dev sequence), has Canny edges on a fraction of pixels between those
    frames' quartiles (Canny's cost grows with its edge pixels; uniform noise has 4x more)."""
    cv2.setNumThreads(1)
    a, b = yardstick_frame(), yardstick_frame()
    assert a.shape == (360, 640) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    frac = float(np.count_nonzero(cv2.Canny(a, 50, 150))) / a.size
    if not DEV_DATA.is_dir():
        pytest.skip("real dev data not found")
    fracs = []
    for seq in sorted(p for p in DEV_DATA.iterdir() if p.is_dir()):
        files = sorted(seq.glob("*.jpg"))
        if files:
            img = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
            fracs.append(float(np.count_nonzero(cv2.Canny(img, 50, 150))) / img.size)
    assert len(fracs) >= 5
    q1, q3 = np.percentile(fracs, [25, 75])
    assert q1 <= frac <= q3, (frac, fracs)
    noise = np.random.default_rng(0).integers(0, 256, size=(360, 640), dtype=np.uint8)
    assert np.count_nonzero(cv2.Canny(noise, 50, 150)) / noise.size > 3 * frac


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"latency_s": -0.1}, "latency_s.*>= 0"),
        ({"latency_s": math.nan}, "latency_s"),
        ({"slowdown": 0.5}, "slowdown.*>= 1"),
        ({"slowdown": math.inf}, "slowdown"),
        ({"latency_s": 0.1, "slowdown": 2.0}, "not both"),
        ({"slowdown": 2.0, "canny_ms": 0.0}, "canny_ms"),
    ],
)
def test_compute_model_rejects_bad_values(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ComputeModel(**kwargs)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--compute-latency-s", "-0.1"], "--compute-latency-s"),
        (["--compute-slowdown", "0.5"], "--compute-slowdown"),
        (["--compute-latency-s", "0.1", "--compute-slowdown", "2"], "--compute-slowdown"),
        (["--autopilot-response", "betaflight"], "--autopilot-response"),
    ],
)
@pytest.mark.parametrize("command", ["fly", "campaign"])
def test_cli_rejects_bad_onboard_options(command: str, argv: list[str], needle: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    extra = ["--family", "outdoor", "--trials", "1"] if command == "campaign" else []
    assert main([command, *extra, *argv]) == 2
    assert needle in capsys.readouterr().err


def test_compensator_pairs_gimbal_and_interpolates_pose() -> None:
    comp = LatencyCompensator(np.array([0.1, 0.0, -0.1]))
    for k in range(10):
        t = k * 0.02
        comp.record_odometry(t, np.array([2.0 * t, 0.0, 4.0]), np.array([2.0, 0.0, 0.0]), 0.0)
        comp.record_frame(t, GimbalAngles(0.0, 1.0 + t, 0.0))
    g = comp.gimbal_at(0.06)
    assert g is not None and g.pitch_rad == pytest.approx(1.06)
    assert comp.gimbal_at(0.061) is None
    pose = comp.pose_at(0.05)
    assert pose is not None and pose[0] == pytest.approx([0.1, 0.0, 4.0])
    ahead = comp.pose_at(0.28)  # beyond the newest sample: constant velocity
    assert ahead is not None and ahead[0] == pytest.approx([0.56, 0.0, 4.0])
    assert comp.pose_at(-1.0) is None


def test_compensator_propagation_equals_the_pure_function() -> None:
    """The deck moving at 4 m/s, the UAV at 2 m/s, 0.1 s lag: 2 m/s * 0.1 s of relative shift."""
    comp = LatencyCompensator(np.zeros(3))
    for k in range(20):
        t = k * 0.02
        comp.record_odometry(t, np.array([2.0 * t, 0.0, 4.5]), np.array([2.0, 0.0, 0.0]), 0.0)
    h_R_c = body_R_camera(0.0, math.pi / 2, 0.0)
    s = np.array([[0.0, 0.0], [0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    got = comp.propagate(s, h_R_c, 0.2, 0.3, np.array([4.0, 0.0]), 3.0)
    want = propagate_plane_features(s, h_R_c, 3.0, np.array([0.2, 0.0, 0.0]), 0.0, 0.0)
    assert got == pytest.approx(want)
    assert not np.allclose(got, s)
    # no lag, unknown height, or a lag beyond the limit: the features as they are
    assert comp.propagate(s, h_R_c, 0.3, 0.3, np.array([4.0, 0.0]), 3.0) is s
    assert comp.propagate(s, h_R_c, 0.2, 0.3, np.array([4.0, 0.0]), math.nan) is s


def test_compensator_displacement_integrates_velocity_not_noisy_positions() -> None:
    """Uniform acceleration 1.5 m/s^2 from 2 m/s, velocity samples at 50 Hz: the trapezoidal
    integral is exact for a linear velocity, ``v0 t + a t^2 / 2``, between and beyond samples
    (held velocity after the newest); positions carrying 0.1 m of white noise do not enter."""
    rng = np.random.default_rng(5)
    comp = LatencyCompensator(np.zeros(3))
    for k in range(20):
        t = k * 0.02
        v = np.array([2.0 + 1.5 * t, -1.0, 0.0])
        p = np.array([2.0 * t + 0.75 * t * t, -t, 4.0]) + rng.normal(0.0, 0.1, 3)
        comp.record_odometry(t, p, v, 0.0)

    def exact(t: float) -> float:
        return 2.0 * t + 0.75 * t * t

    d = comp.displacement_w(0.051, 0.287)
    assert d is not None
    assert d == pytest.approx([exact(0.287) - exact(0.051), -(0.287 - 0.051), 0.0], abs=1e-12)
    t_last = 19 * 0.02
    d = comp.displacement_w(0.3, 0.5)  # beyond the newest sample: its velocity held
    v_last = 2.0 + 1.5 * t_last
    assert d is not None
    assert d[0] == pytest.approx(exact(t_last) - exact(0.3) + v_last * (0.5 - t_last))
    assert comp.displacement_w(0.2, 0.2) == pytest.approx(np.zeros(3))
    assert comp.displacement_w(0.3, 0.2) is None
    assert comp.displacement_w(-1.0, 0.2) is None
    assert comp.displacement_w(math.nan, 0.2) is None
