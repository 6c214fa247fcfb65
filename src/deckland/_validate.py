"""Input checks shared by every module: one place for the error messages.

Every public function validates its arguments with these helpers so that bad input raises a
`ValueError` (or `TypeError`) naming the argument and the offending value, never a NaN result.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def as_float_array(value: Any, name: str, shape: tuple[int | None, ...]) -> FloatArray:
    """Convert ``value`` to a finite float64 array of the given shape.

    Args:
        value: Anything ``numpy.asarray`` accepts.
        name: Argument name used in error messages.
        shape: Expected shape; ``None`` entries accept any length along that axis.

    Returns:
        A float64 array (a copy when conversion was needed).

    Raises:
        TypeError: If the value is not numeric.
        ValueError: If the shape is wrong or any entry is NaN or infinite.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a numeric array, got {type(value).__name__}") from exc
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        want_txt = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want_txt}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values: {arr!r}")
    return arr


def finite_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float or raise ``ValueError`` naming ``name``."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a number, got {value!r}") from exc
    if not math.isfinite(out):
        raise ValueError(f"{name}: must be finite, got {out}")
    return out


def positive_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float > 0 or raise ``ValueError`` naming ``name``."""
    out = finite_float(value, name)
    if out <= 0.0:
        raise ValueError(f"{name}: must be > 0, got {out}")
    return out


def non_negative_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float >= 0 or raise ``ValueError`` naming ``name``."""
    out = finite_float(value, name)
    if out < 0.0:
        raise ValueError(f"{name}: must be >= 0, got {out}")
    return out


def float_in_range(value: Any, name: str, low: float, high: float) -> float:
    """Return ``value`` as a float in ``[low, high]`` or raise ``ValueError`` naming ``name``."""
    out = finite_float(value, name)
    if not low <= out <= high:
        raise ValueError(f"{name}: must be in [{low}, {high}], got {out}")
    return out


def below(obj: Any, name: str, limit_name: str) -> None:
    """Raise ``ValueError`` unless ``obj.<name>`` is below ``obj.<limit_name>`` (both named)."""
    value, limit = getattr(obj, name), getattr(obj, limit_name)
    if value >= limit:
        raise ValueError(f"{name}: must be below {limit_name} ({limit}), got {value}")


def positive_int(value: Any, name: str) -> int:
    """Return ``value`` as an int >= 1 or raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name}: expected an integer, got {value!r}")
    if value < 1:
        raise ValueError(f"{name}: must be >= 1, got {value}")
    return int(value)
