"""Small pure helpers of the vision package: an ellipse's frame and fast medians."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

RotatedRect = tuple[tuple[float, float], tuple[float, float], float]


def ellipse_frame(rect: RotatedRect) -> tuple[float, float, float, float, float, float]:
    """(cx, cy, semi-axis a, semi-axis b, cos, sin of the angle) of a RotatedRect."""
    (cx, cy), (w, h), a = rect
    t = math.radians(a)
    return cx, cy, w / 2.0, h / 2.0, math.cos(t), math.sin(t)


def median_1d(x: NDArray[np.floating]) -> float:
    """``float(np.median(x))`` of a non-empty 1-D array without NaNs, with less overhead.

    The same arithmetic as ``np.median`` (the middle value, or the mean of the two middle values
    in the array's own precision), so the results are identical.
    """
    n = x.shape[0]
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2)


def row_median(x: NDArray[np.float32]) -> NDArray[np.float32]:
    """``np.median(x, axis=1)`` of a 2-D array without NaNs (same arithmetic, less overhead)."""
    n = x.shape[1]
    k = n // 2
    if n % 2:
        out: NDArray[np.float32] = np.partition(x, k, axis=1)[:, k]
        return out
    part = np.partition(x, (k - 1, k), axis=1)
    half: NDArray[np.float32] = (part[:, k - 1] + part[:, k]) / x.dtype.type(2)
    return half
