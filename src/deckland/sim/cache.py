"""On-disk cache of expensive, deterministic simulator images (ground albedo, deck texture).

Building the arena's ground image takes about a second, the deck texture a few hundred
milliseconds: more than a whole trial's physics. Both are pure functions of their configuration
and of the code that draws them, so they are built once, written as ``.npy`` files and read back
(a few milliseconds) by later processes: a fresh ``deckland fly``, every campaign worker.

The file name holds a SHA-256 of the configuration's ``repr``, of the source files that draw
the image and of the NumPy and OpenCV versions (whose noise and resampling code shape the
pixels), so a change of any of them builds a new file instead of reading a stale one.

Where: ``$DECKLAND_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/deckland`` or
``~/.cache/deckland``. ``DECKLAND_CACHE_DIR=off`` (or ``0``, ``none``, empty) disables it.
Every failure (unwritable folder, corrupt or truncated file, wrong shape) falls back to
building the image in memory; it is logged, never raised.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from collections.abc import Callable, Sequence
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger(__name__)

#: Environment variable naming the cache folder (or ``off``).
CACHE_ENV = "DECKLAND_CACHE_DIR"
#: Bumped when the file layout changes.
_FORMAT = "1"
_OFF = {"", "0", "off", "none", "false", "no"}


def cache_dir() -> Path | None:
    """The cache folder now (from the environment), or None when caching is off."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "deckland"


@lru_cache(maxsize=16)
def _sources_digest(paths: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.encode())
        try:
            h.update(Path(p).read_bytes())
        except OSError:  # an installed copy without sources: the versions still key it
            h.update(b"?")
    return h.hexdigest()


def cache_key(kind: str, config: object, sources: Sequence[str]) -> str:
    """File stem for ``kind`` built from ``config`` by the code in ``sources`` (file paths)."""
    h = hashlib.sha256()
    for part in (_FORMAT, kind, repr(config), _sources_digest(tuple(sources)), np.__version__,
                 cv2.__version__):
        h.update(part.encode())
        h.update(b"\0")
    return f"{kind}-{h.hexdigest()[:32]}"


def cached_image(
    kind: str,
    config: object,
    sources: Sequence[str],
    build: Callable[[], np.ndarray],
    *,
    directory: Path | None = None,
) -> np.ndarray:
    """``build()``'s uint8 image, read from the disk cache when a valid copy exists.

    Args:
        kind: Short name of what is cached (part of the file name), e.g. ``"ground"``.
        config: What the image is a function of; its ``repr`` keys the file (frozen dataclasses
            of floats and ints have a stable one).
        sources: Source files whose code draws the image (their bytes key the file too).
        build: Builds the image (a 2-D uint8 array) when no valid copy is cached.
        directory: Cache folder; default :func:`cache_dir` (None there: no caching).

    Returns:
        The image, read-only.
    """
    folder = directory if directory is not None else cache_dir()
    if folder is None:
        return _read_only(build())
    path = folder / f"{cache_key(kind, config, sources)}.npy"
    if path.is_file():
        try:
            img = np.load(path, allow_pickle=False)
            if img.dtype == np.uint8 and img.ndim == 2 and img.size > 0:
                return _read_only(img)
            log.warning("cache: %s holds a %s %s array, rebuilding", path, img.dtype, img.shape)
        except (OSError, ValueError, EOFError) as exc:
            log.warning("cache: unreadable %s (%s), rebuilding", path, exc)
    img = build()
    _write(path, img)
    return _read_only(img)


def _write(path: Path, img: np.ndarray) -> None:
    """Write atomically (temporary file, then rename); a failure only logs."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, np.ascontiguousarray(img), allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        log.warning("cache: cannot write %s (%s); continuing without the disk cache", path, exc)


def _read_only(img: np.ndarray) -> np.ndarray:
    img.setflags(write=False)
    return img
