"""Video adapter: calibration files, the newest-frame grabber, undistorted detections."""

from __future__ import annotations

import itertools
import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from deckland.adapters.fly_connect import build_mission
from deckland.adapters.site import SiteConfig
from deckland.adapters.video.calibration import camera_info_yaml, load_calibration
from deckland.adapters.video.capture import VideoSource, VideoSourceError, parse_source, to_gray
from deckland.adapters.video.undistort import UndistortingTracker, ideal_camera
from deckland.camera import OPENCV_TO_CAMERA_PX, PinholeCamera
from deckland.messages import DeckDetection
from deckland.vision.features import Ellipse, ellipse_features_px

DISTORTED = PinholeCamera(640, 360, 340.0, 342.0, 322.5, 178.5, (-0.28, 0.09, 0.001, -0.0005, 0.0))


def test_ros_camera_info_roundtrip(tmp_path: Path) -> None:
    p = tmp_path / "cam.yaml"
    p.write_text(camera_info_yaml(DISTORTED))
    assert load_calibration(p) == DISTORTED
    # cx from the file is in OpenCV's convention: +0.5 px in deckland's
    text = p.read_text()
    assert "322.0" in text


def test_opencv_filestorage(tmp_path: Path) -> None:
    p = tmp_path / "cam.yml"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 360)
    fs.write("camera_matrix", np.array([[340.0, 0, 322.0], [0, 342.0, 178.0], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[-0.28, 0.09, 0.001, -0.0005, 0.0]]))
    fs.release()
    assert load_calibration(p) == DISTORTED


def test_bad_calibration_files(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("image_width: 640\nimage_height: 360\ncamera_matrix: {data: [1, 2, 3]}\n")
    with pytest.raises(ValueError, match="camera_matrix"):
        load_calibration(p)
    p.write_text("image_width: 640\nimage_height: 360\ndistortion_model: equidistant\n"
                 "camera_matrix: {data: [300, 0, 320, 0, 300, 180, 0, 0, 1]}\n"
                 "distortion_coefficients: {data: [0.1, 0, 0, 0]}\n")
    with pytest.raises(ValueError, match="fisheye"):
        load_calibration(p)
    p.write_text("{{{ not yaml")
    with pytest.raises(ValueError, match="YAML"):
        load_calibration(p)


def test_sources_and_gray() -> None:
    assert parse_source("0") == 0 and parse_source("http://x/y.mjpg") == "http://x/y.mjpg"
    with pytest.raises(ValueError, match="camera source"):
        parse_source("  ")
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 255
    assert to_gray(bgr).shape == (4, 5) and int(to_gray(bgr)[0, 0]) == 76
    with pytest.raises(ValueError, match="uint8"):
        to_gray(np.zeros((4, 5), np.float32))
    with pytest.raises(VideoSourceError, match="nonexistent"):
        VideoSource("/nonexistent/video.avi", open_timeout_s=0.5)


def test_file_source_newest_frame_then_camera_stops(tmp_path: Path) -> None:
    p = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter.fourcc(*"MJPG"), 100.0, (64, 48))
    assert w.isOpened()
    for i in range(12):
        w.write(np.full((48, 64, 3), 20 * i, np.uint8))
    w.release()
    t0 = time.monotonic()
    src = VideoSource(str(p))
    try:
        seen = []
        while src.alive or seen == [] or src.frames_captured > (seen[-1].seq if seen else 0):
            f = src.newest()
            if f is not None:
                seen.append(f)
            if time.monotonic() - t0 > 5.0:
                break
            time.sleep(0.03)  # a slow consumer: it gets the newest, skipping the others
        assert seen and seen[-1].seq == 12
        assert all(b.seq > a.seq and b.t_s >= a.t_s for a, b in itertools.pairwise(seen))
        assert len(seen) < 12  # some frames were skipped, never queued
        assert seen[0].image.shape == (48, 64) and seen[0].image.dtype == np.uint8
        # the stream ended: no frame reaches the mission any more
        time.sleep(0.1)
        assert src.newest() is None and not src.alive
    finally:
        src.close()


def _deck_detection(camera: PinholeCamera, centre_c_m: np.ndarray) -> DeckDetection:
    """The deck's circle (1 m) at ``centre_c_m`` in the optical frame, fitted in ``camera``."""
    th = np.linspace(0, 2 * math.pi, 200, endpoint=False)
    pts = centre_c_m + 0.5 * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    px, _ = camera.project(pts)
    px_cv = (px - OPENCV_TO_CAMERA_PX).astype(np.float32)  # OpenCV's pixel convention
    ell = Ellipse.from_rotated_rect(cv2.fitEllipse(px_cv))
    return DeckDetection(0.0, np.array(ell.center_px), np.array(ell.axes_px), ell.angle_deg, 1.0,
                         ellipse_features_px(ell))


class _Fixed:
    def __init__(self, det: DeckDetection) -> None:
        self.det = det

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        return self.det

    def reset(self) -> None:
        pass


@pytest.mark.parametrize("centre", [(1.2, 0.6, 3.0), (-1.5, -0.7, 3.5), (0.2, 0.1, 2.0)])
def test_detections_are_undistorted(centre: tuple[float, float, float]) -> None:
    c = np.array(centre)
    ideal = _deck_detection(ideal_camera(DISTORTED), c)  # what a perfect lens would show
    seen = _deck_detection(DISTORTED, c)  # what the detector fits in the real image
    raw_err = np.abs(seen.features_px - ideal.features_px).max()
    fixed = UndistortingTracker(_Fixed(seen), DISTORTED).update(np.zeros((1, 1), np.uint8), 0.0)
    assert fixed is not None
    err = np.abs(fixed.features_px - ideal.features_px).max()
    assert raw_err > 5.0  # the lens moves the features by many pixels near the border
    assert err < 0.35 * max(1.0, raw_err / 20.0)
    assert err < 0.2 * raw_err
    # the mission normalises them with the ideal camera: the true normalized coordinates
    s = ideal_camera(DISTORTED).pixel_to_normalized(fixed.features_px[:1] + OPENCV_TO_CAMERA_PX)
    np.testing.assert_allclose(s[0], c[:2] / c[2], atol=0.01)


def test_mission_gets_the_ideal_camera_and_undistorting_tracker() -> None:
    site = SiteConfig(camera=DISTORTED)
    pilot, rec = build_mission(site.mission_config(), site)
    assert not pilot.mission.camera.has_distortion
    assert pilot.mission.camera.K.tolist() == DISTORTED.K.tolist()
    assert isinstance(rec.inner, UndistortingTracker)


class _BlockingCapture:
    """A capture whose read blocks until released by the test (a silent network stream)."""

    def __init__(self) -> None:
        self.unblock = threading.Event()
        self.in_read = threading.Event()
        self.released_during_read = False
        self.released = False

    def grab(self) -> bool:
        self.in_read.set()
        self.unblock.wait(10.0)
        self.in_read.clear()
        return False

    def retrieve(self) -> tuple[bool, None]:
        return False, None

    def release(self) -> None:
        self.released_during_read = self.in_read.is_set()
        self.released = True

    def isOpened(self) -> bool:
        return True


def test_close_never_releases_the_capture_under_a_blocked_read(
        monkeypatch: pytest.MonkeyPatch) -> None:
    cap = _BlockingCapture()
    monkeypatch.setattr(VideoSource, "_open", lambda self, timeout_s: cap)
    src = VideoSource("http://127.0.0.1:9/camera.mjpg", reopen_after_s=1e9)
    assert cap.in_read.wait(5.0)
    t0 = time.monotonic()
    src.close()  # gives up after 2 s: the read is still blocked
    assert 1.5 < time.monotonic() - t0 < 5.0
    assert not cap.released  # not under the read (FFmpeg crashes then)
    cap.unblock.set()  # the read returns: the grabber releases the capture itself
    src._thread.join(5.0)
    assert cap.released and not cap.released_during_read
