"""The camera stream: MJPEG over HTTP (``multipart/x-mixed-replace``), as IP cameras serve it.

:class:`MjpegServer` serves exactly the path of its URL (other paths: 404) on the URL's host
(127.0.0.1 unless told otherwise) from a daemon thread; every client receives each newly
published frame once (a slow client skips frames instead of queueing them). Frames are
JPEG-encoded once per publish, and only while a client is connected.
"""

from __future__ import annotations

import logging
import socketserver
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import urlsplit

import cv2
import numpy as np

log = logging.getLogger(__name__)

BOUNDARY = "frame"


def parse_camera_url(url: str) -> tuple[str, int, str]:
    """``(host, port, path)`` of an ``http://host:port/path`` URL.

    Raises:
        ValueError: Naming ``--camera-url`` if the URL is not an http URL with a port and path.
    """
    parts = urlsplit(url)
    if parts.scheme != "http" or not parts.hostname:
        raise ValueError(f"--camera-url: must be http://HOST:PORT/PATH, got {url!r}")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"--camera-url: bad port in {url!r}") from None
    if port is None:
        raise ValueError(f"--camera-url: needs a port, got {url!r}")
    path = parts.path or "/"
    return parts.hostname, int(port), path


class FrameHub:
    """The latest JPEG frame and a condition clients wait on."""

    def __init__(self, quality: int = 90) -> None:
        if not 1 <= quality <= 100:
            raise ValueError(f"quality: must be in [1, 100], got {quality}")
        self.quality = quality
        self.cond = threading.Condition()
        self.jpeg: bytes | None = None
        self.seq = 0
        self.clients = 0
        self.closed = False
        self.frames_sent = 0

    def publish(self, image: np.ndarray, t_s: float = 0.0) -> None:
        """Encode and publish one grayscale frame (skipped while nobody watches)."""
        if self.clients <= 0:
            return
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:  # pragma: no cover - cv2 failure
            log.warning("JPEG encoding failed")
            return
        with self.cond:
            self.jpeg = buf.tobytes()
            self.seq += 1
            self.cond.notify_all()

    def wait_next(self, last_seq: int, timeout_s: float) -> tuple[int, bytes | None]:
        """Block until a frame newer than ``last_seq`` (or timeout/close)."""
        with self.cond:
            self.cond.wait_for(lambda: self.seq != last_seq or self.closed, timeout_s)
            return self.seq, (self.jpeg if self.seq != last_seq else None)

    def close(self) -> None:
        """Wake every client so that it ends."""
        with self.cond:
            self.closed = True
            self.cond.notify_all()


def _handler_class(hub: FrameHub, path: str) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.0"

        def log_message(self, format: str, *args: Any) -> None:
            log.debug("camera http: " + format, *args)

        def do_GET(self) -> None:
            if urlsplit(self.path).path != path:
                self.send_error(404, "not found")
                return
            self.send_response(200)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Connection", "close")
            self.end_headers()
            with hub.cond:
                hub.clients += 1
            seq = hub.seq
            try:
                while not hub.closed:
                    seq, jpeg = hub.wait_next(seq, 1.0)
                    if jpeg is None:
                        continue
                    head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(jpeg)}\r\n\r\n").encode("ascii")
                    self.wfile.write(head + jpeg + b"\r\n")
                    self.wfile.flush()
                    hub.frames_sent += 1
            except (BrokenPipeError, ConnectionResetError, TimeoutError, OSError):
                pass
            finally:
                with hub.cond:
                    hub.clients -= 1

    return Handler


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True


class MjpegServer:
    """HTTP MJPEG server in a daemon thread.

    Args:
        url: ``http://HOST:PORT/PATH`` to serve (exactly that path).
        quality: JPEG quality (1-100).
    """

    def __init__(self, url: str, quality: int = 90) -> None:
        host, port, path = parse_camera_url(url)
        self.hub = FrameHub(quality)
        try:
            self.httpd: socketserver.TCPServer = _Server((host, port),
                                                         _handler_class(self.hub, path))
        except OSError as exc:
            raise ValueError(f"--camera-url: cannot bind {host}:{port}: {exc.strerror}") from None
        self.url = url
        self._thread = threading.Thread(target=self.httpd.serve_forever,
                                        kwargs={"poll_interval": 0.2}, daemon=True,
                                        name="mjpeg")

    @property
    def port(self) -> int:
        """The bound port."""
        return int(self.httpd.server_address[1])

    def start(self) -> None:
        """Start serving."""
        self._thread.start()
        log.info("camera stream at %s", self.url)

    def publish(self, image: np.ndarray, t_s: float) -> None:
        """Publish one frame (a :data:`~deckland.adapters.sim_vehicle.world.FrameSink`)."""
        self.hub.publish(image, t_s)

    def close(self) -> None:
        """Stop serving and end the client threads."""
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()
