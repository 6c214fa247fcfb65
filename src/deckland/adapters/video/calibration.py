"""Camera intrinsics and distortion from a calibration file.

Two formats:

* ROS ``camera_info`` YAML, as ``camera_calibration`` writes it (``image_width``,
  ``image_height``, ``camera_matrix: {rows, cols, data}``, ``distortion_model``,
  ``distortion_coefficients``), or a ``sensor_msgs/CameraInfo`` dump (``width``, ``height``,
  ``K``/``k``, ``D``/``d``);
* an OpenCV calibration file read with ``cv2.FileStorage`` (YAML with a ``%YAML:1.0`` header,
  or XML): ``camera_matrix`` (or ``K``), ``distortion_coefficients`` (or ``D``), ``image_width``,
  ``image_height``.

Both give the principal point in OpenCV's pixel convention (pixel centres at integers);
:class:`deckland.camera.PinholeCamera` puts pixel (0, 0)'s corner at the origin, so ``cx`` and
``cy`` are shifted by +0.5 here, once. The radial-tangential model (``plumb_bob``; a
``rational_polynomial`` whose extra terms are zero) is supported; fisheye models are refused.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deckland.camera import OPENCV_TO_CAMERA_PX, PinholeCamera


def _camera(width: Any, height: Any, K: Any, D: Any, model: str, source: str) -> PinholeCamera:
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: image width/height missing or not integers") from exc
    k = np.asarray(K, dtype=np.float64).reshape(-1)
    if k.shape != (9,) or not np.all(np.isfinite(k)):
        raise ValueError(f"{source}: camera_matrix must be 9 finite numbers, got {K!r}")
    d = np.asarray(D if D is not None else [], dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{source}: distortion_coefficients must be finite, got {D!r}")
    m = (model or "plumb_bob").lower()
    if m in ("equidistant", "fisheye", "kannala_brandt"):
        raise ValueError(f"{source}: distortion_model {model!r} (fisheye) is not supported")
    if len(d) > 5 and np.any(d[5:] != 0.0):
        raise ValueError(
            f"{source}: distortion_coefficients beyond k1, k2, p1, p2, k3 are not supported, "
            f"got {d.tolist()}"
        )
    dist = np.zeros(5)
    dist[: min(5, len(d))] = d[:5]
    if abs(k[1]) > 1e-9 or abs(k[3]) > 1e-9 or abs(k[6]) > 1e-9 or abs(k[7]) > 1e-9 or (
        abs(k[8] - 1.0) > 1e-9
    ):
        raise ValueError(f"{source}: camera_matrix must be [[fx,0,cx],[0,fy,cy],[0,0,1]], got "
                         f"{k.tolist()}")
    try:
        return PinholeCamera(
            width_px=w, height_px=h, fx_px=float(k[0]), fy_px=float(k[4]),
            cx_px=float(k[2]) + OPENCV_TO_CAMERA_PX, cy_px=float(k[5]) + OPENCV_TO_CAMERA_PX,
            distortion=(float(dist[0]), float(dist[1]), float(dist[2]), float(dist[3]),
                        float(dist[4])),
        )
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from exc


def _ros_matrix(node: Any) -> Any:
    if isinstance(node, dict):
        return node.get("data")
    return node


def _from_ros_yaml(text: str, source: str) -> PinholeCamera:
    try:
        import yaml
    except ImportError as exc:  # pragma: no cover - the test extra installs it
        raise ImportError(
            f"{source}: reading a ROS camera_info YAML needs PyYAML: pip install 'deckland[video]'"
        ) from exc

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{source}: invalid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a mapping of calibration keys")
    width = data.get("image_width", data.get("width"))
    height = data.get("image_height", data.get("height"))
    K = _ros_matrix(data.get("camera_matrix", data.get("K", data.get("k"))))
    D = _ros_matrix(data.get("distortion_coefficients", data.get("D", data.get("d"))))
    if K is None:
        raise ValueError(f"{source}: no camera_matrix (or K) found")
    return _camera(width, height, K, D, str(data.get("distortion_model", "plumb_bob")), source)


def _from_filestorage(path: Path) -> PinholeCamera:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ValueError(f"{path}: cv2.FileStorage cannot read it")

        def mat(*names: str) -> Any:
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    return node.mat()
            return None

        def num(*names: str) -> Any:
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    return node.real()
            return None

        K = mat("camera_matrix", "K", "cameraMatrix")
        D = mat("distortion_coefficients", "D", "dist_coeffs", "distCoeffs")
        if K is None:
            raise ValueError(f"{path}: no camera_matrix (or K) found")
        w = num("image_width", "width")
        h = num("image_height", "height")
        model_node = fs.getNode("distortion_model")
        model = model_node.string() if not model_node.empty() else "plumb_bob"
        return _camera(
            None if w is None else round(w), None if h is None else round(h), K, D, model,
            str(path),
        )
    finally:
        fs.release()


def load_calibration(path: str | Path) -> PinholeCamera:
    """Read a camera calibration (ROS camera_info YAML or OpenCV FileStorage YAML/XML).

    Raises:
        ValueError: On a malformed file, naming it and the key at fault.
        OSError: If it cannot be read.
    """
    p = Path(path)
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: not a text calibration file") from exc
    head = text.lstrip()[:20]
    if head.startswith("%YAML") or head.startswith("<?xml") or head.startswith("<opencv"):
        return _from_filestorage(p)
    return _from_ros_yaml(text, str(p))


def camera_info_yaml(camera: PinholeCamera, name: str = "camera") -> str:
    """A ROS camera_info YAML of ``camera`` (inverse of :func:`load_calibration`)."""
    cx = camera.cx_px - OPENCV_TO_CAMERA_PX
    cy = camera.cy_px - OPENCV_TO_CAMERA_PX
    k = [camera.fx_px, 0.0, cx, 0.0, camera.fy_px, cy, 0.0, 0.0, 1.0]
    d = list(camera.distortion)
    fmt = ", ".join
    return (
        f"image_width: {camera.width_px}\nimage_height: {camera.height_px}\n"
        f"camera_name: {name}\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{fmt(repr(float(x)) for x in k)}]\n"
        f"distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: 5\n"
        f"  data: [{fmt(repr(float(x)) for x in d)}]\n"
    )


def is_finite_camera(camera: PinholeCamera) -> bool:
    """Whether every intrinsic is finite (a sanity check for logs)."""
    vals = (camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px, *camera.distortion)
    return all(math.isfinite(v) for v in vals)
