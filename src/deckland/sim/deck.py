"""The MBZIRC 2017 landing deck: geometry and its texture (white square, black ring, black cross).

Deck frame ``D``: origin at the centre of the deck's top surface, x along the truck's heading
(forward), y to the truck's left, z up (FLU, like the body frame).

Proportions were measured on real frames of ``../shared/data/mbzirc_deck`` (near top-down views
``2017-03-13-06-49-06/frame0409.jpg``, ``frame0346.jpg`` and
``dji_2017-03-15-04-58-26_2/frame0655.jpg``, using the labelled outer-circle ellipse as the scale):

* outer circle diameter / deck side = 376 px / 558 px = 0.67  -> 1.0 m on a 1.5 m deck;
* ring thickness / outer diameter = 0.100, 0.099, 0.100       -> 0.10 m;
* cross arm width / outer diameter = 0.100, 0.095, 0.099       -> 0.10 m;
* cross tip corner radius / outer radius = 0.74-0.78           -> arm length 0.74 m tip to tip;
* a black border band of 39 px / 372 px/m = 0.105 m along the deck's edge -> 0.10 m
  (on the truck the deck's edge looks dark as well); set ``border_width_m = 0`` for a plain
  white square;
* the cross is rotated 45 deg to the square's edges (an "X" when the square is axis-aligned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from deckland._validate import FloatArray, finite_float, non_negative_float, positive_float
from deckland.sim.cache import cached_image


@dataclass(frozen=True)
class DeckGeometry:
    """Landing deck pattern dimensions (metres, radians), deck frame ``D``.

    Attributes:
        side_m: Side of the square deck, metres (MBZIRC 2017 rules: 1.5 m).
        border_width_m: Black band along the deck's edge, metres (0 for none).
        circle_outer_diameter_m: Outer diameter of the black ring, metres.
        ring_width_m: Radial thickness of the black ring, metres.
        cross_arm_length_m: Tip-to-tip length of each cross bar, metres.
        cross_arm_width_m: Width of each cross bar, metres.
        cross_angle_rad: Angle of the first cross bar to the deck's x axis, radians.
        height_m: Height of the deck's top surface above the ground, metres (rules: 1.5 m).
    """

    side_m: float = 1.5
    border_width_m: float = 0.10
    circle_outer_diameter_m: float = 1.0
    ring_width_m: float = 0.10
    cross_arm_length_m: float = 0.74
    cross_arm_width_m: float = 0.10
    cross_angle_rad: float = math.pi / 4.0
    height_m: float = 1.5

    def __post_init__(self) -> None:
        side = positive_float(self.side_m, "deck.side_m")
        border = non_negative_float(self.border_width_m, "deck.border_width_m")
        diam = positive_float(self.circle_outer_diameter_m, "deck.circle_outer_diameter_m")
        ring = positive_float(self.ring_width_m, "deck.ring_width_m")
        positive_float(self.cross_arm_length_m, "deck.cross_arm_length_m")
        positive_float(self.cross_arm_width_m, "deck.cross_arm_width_m")
        finite_float(self.cross_angle_rad, "deck.cross_angle_rad")
        non_negative_float(self.height_m, "deck.height_m")
        if 2.0 * border >= side:
            raise ValueError(f"deck.border_width_m: must be < side_m / 2, got {border}")
        if diam > side - 2.0 * border + 1e-9:
            raise ValueError(
                f"deck.circle_outer_diameter_m: must fit inside the white square, got {diam}"
            )
        if 2.0 * ring >= diam:
            raise ValueError(f"deck.ring_width_m: must be < diameter / 2, got {ring}")

    @property
    def circle_outer_radius_m(self) -> float:
        """Outer radius of the black ring, metres."""
        return 0.5 * self.circle_outer_diameter_m

    @property
    def circle_inner_radius_m(self) -> float:
        """Inner radius of the black ring, metres."""
        return 0.5 * self.circle_outer_diameter_m - self.ring_width_m

    def corners_d_m(self) -> FloatArray:
        """(4, 3) deck corners in the deck frame, metres, counter-clockwise from (+x, +y)."""
        h = 0.5 * self.side_m
        return np.array([[h, h, 0.0], [-h, h, 0.0], [-h, -h, 0.0], [h, -h, 0.0]])

    def contains_d(self, x_d_m: float, y_d_m: float, margin_m: float = 0.0) -> bool:
        """Whether the deck-frame point (x, y) lies on the deck shrunk by ``margin_m``."""
        h = 0.5 * self.side_m - margin_m
        return abs(x_d_m) <= h and abs(y_d_m) <= h


def texture_size_px(geometry: DeckGeometry, px_per_m: float) -> int:
    """Side of the square texture :func:`deck_texture` returns, pixels."""
    return max(2, round(geometry.side_m * positive_float(px_per_m, "px_per_m")))


def texture_px_to_deck_m(geometry: DeckGeometry, px_per_m: float) -> FloatArray:
    """(3, 3) affine map from texture pixel indices ``(col, row, 1)`` to deck ``(x, y, 1)``.

    Pixel *centres* are at integer indices (as ``cv2.warpPerspective`` samples). Columns run
    along the deck's +x (forward), rows along -y (so the texture is the deck seen from above with
    the truck heading to the image's right).
    """
    n = texture_size_px(geometry, px_per_m)
    s = geometry.side_m / n  # metres per texture pixel
    h = 0.5 * geometry.side_m
    return np.array([[s, 0.0, -h + 0.5 * s], [0.0, -s, h - 0.5 * s], [0.0, 0.0, 1.0]])


def pattern_reflectance(geometry: DeckGeometry, x_d_m: FloatArray, y_d_m: FloatArray) -> FloatArray:
    """Black (0) / white (1) pattern value at deck-frame points (any matching shapes).

    Points outside the deck square are white (1); callers mask them.
    """
    h = 0.5 * geometry.side_m
    ax, ay = np.abs(x_d_m), np.abs(y_d_m)
    border = (np.maximum(ax, ay) > h - geometry.border_width_m) & (np.maximum(ax, ay) <= h)
    r = np.hypot(x_d_m, y_d_m)
    ring = (r <= geometry.circle_outer_radius_m) & (r >= geometry.circle_inner_radius_m)
    c, s = math.cos(geometry.cross_angle_rad), math.sin(geometry.cross_angle_rad)
    u = c * x_d_m + s * y_d_m
    v = -s * x_d_m + c * y_d_m
    half_l = 0.5 * geometry.cross_arm_length_m
    half_w = 0.5 * geometry.cross_arm_width_m
    bar1 = (np.abs(u) <= half_l) & (np.abs(v) <= half_w)
    bar2 = (np.abs(v) <= half_l) & (np.abs(u) <= half_w)
    black = border | ring | bar1 | bar2
    return np.where(black, 0.0, 1.0)


@lru_cache(maxsize=16)
def _deck_texture_cached(
    geometry: DeckGeometry, px_per_m: float, white: int, black: int, supersample: int
) -> np.ndarray:
    return cached_image(
        "deck", (geometry, px_per_m, white, black, supersample), (__file__,),
        lambda: _deck_texture_image(geometry, px_per_m, white, black, supersample))


def _deck_texture_image(
    geometry: DeckGeometry, px_per_m: float, white: int, black: int, supersample: int
) -> np.ndarray:
    n = texture_size_px(geometry, px_per_m)
    m = n * supersample
    s = geometry.side_m / m
    coords = (np.arange(m) + 0.5) * s - 0.5 * geometry.side_m
    x = coords[np.newaxis, :]
    y = -coords[:, np.newaxis]
    refl = pattern_reflectance(geometry, np.broadcast_to(x, (m, m)), np.broadcast_to(y, (m, m)))
    hi = (black + (white - black) * refl).astype(np.float32)
    lo = cv2.resize(hi, (n, n), interpolation=cv2.INTER_AREA) if supersample > 1 else hi
    out: np.ndarray = np.clip(np.rint(lo), 0, 255).astype(np.uint8)
    return out


def deck_texture(
    geometry: DeckGeometry,
    px_per_m: float,
    *,
    white: int = 255,
    black: int = 0,
    supersample: int = 4,
) -> np.ndarray:
    """The deck pattern seen from above as a uint8 image (anti-aliased by supersampling).

    Args:
        geometry: Deck dimensions.
        px_per_m: Texture resolution, pixels per metre; the side is
            ``round(side_m * px_per_m)`` pixels (see :func:`texture_px_to_deck_m` for the exact
            pixel-to-deck map).
        white: Grey level of the white areas.
        black: Grey level of the black areas.
        supersample: Samples per pixel along each axis (1 = aliased).

    Returns:
        (N, N) uint8 image, read-only (cached); columns along deck +x, rows along deck -y.

    Raises:
        ValueError: If an argument is out of range.
    """
    positive_float(px_per_m, "px_per_m")
    for name, val in (("white", white), ("black", black)):
        if not 0 <= int(val) <= 255:
            raise ValueError(f"{name}: must be in [0, 255], got {val}")
    if int(supersample) < 1:
        raise ValueError(f"supersample: must be >= 1, got {supersample}")
    return _deck_texture_cached(geometry, float(px_per_m), int(white), int(black), int(supersample))
