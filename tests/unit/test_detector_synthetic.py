"""Deck detector on synthetic frames with exact ground truth.

The deck texture of :mod:`deckland.sim.deck` is warped into the image by the homography of a
pinhole camera looking at the deck plane; the exact image ellipse of the outer circle is the
circle's conic pushed through that homography (``C_img = H^-T C_tex H^-1``). The helpers here
are also used by ``test_tracker.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from deckland.eval.detector_eval import EllipseGuess, EllipseLabel, LabelKind, matches
from deckland.sim.deck import DeckGeometry, deck_texture, texture_px_to_deck_m
from deckland.vision import DeckDetector
from deckland.vision.features import Ellipse, ellipse_features_px

RotatedRect = tuple[tuple[float, float], tuple[float, float], float]

WIDTH, HEIGHT = 640, 360
F_PX = 342.38  # the project's default camera (DJI Zenmuse X3 at 640x360)


def conic_to_rect(C: np.ndarray) -> RotatedRect:
    """RotatedRect (cv2 convention) of the ellipse ``[x y 1] C [x y 1]^T = 0``."""
    C = 0.5 * (C + C.T)
    M = C[:2, :2]
    d = C[:2, 2]
    centre = np.linalg.solve(M, -d)
    k = float(centre @ M @ centre + 2.0 * d @ centre + C[2, 2])
    lam, vec = np.linalg.eigh(M)
    semi = np.sqrt(-k / lam)
    angle = math.degrees(math.atan2(vec[1, 0], vec[0, 0]))
    return (float(centre[0]), float(centre[1])), (2.0 * semi[0], 2.0 * semi[1]), angle


def rect_to_conic(rect: RotatedRect) -> np.ndarray:
    (cx, cy), (w, h), a = rect
    t = math.radians(a)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    M = R @ np.diag([4.0 / w**2, 4.0 / h**2]) @ R.T
    c = np.array([cx, cy])
    C = np.zeros((3, 3))
    C[:2, :2] = M
    C[:2, 2] = C[2, :2] = -M @ c
    C[2, 2] = c @ M @ c - 1.0
    return C


@dataclass(frozen=True)
class SyntheticFrame:
    image: np.ndarray
    outer: RotatedRect  # exact outer-circle ellipse
    homography: np.ndarray  # texture pixel -> image pixel


def deck_homography(
    distance_m: float,
    tilt_deg: float,
    yaw_deg: float,
    centre_px: tuple[float, float],
    geometry: DeckGeometry,
    px_per_m: float,
) -> np.ndarray:
    """Texture-pixel -> image-pixel homography of a camera ``distance_m`` from the deck centre,
    its optical axis tilted ``tilt_deg`` from the deck normal, the deck turned by ``yaw_deg``,
    and the deck centre imaged at ``centre_px``."""
    yaw, tilt = math.radians(yaw_deg), math.radians(tilt_deg)
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    ct_, st_ = math.cos(tilt), math.sin(tilt)
    Rz = np.array([[cy_, -sy_, 0.0], [sy_, cy_, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, ct_, -st_], [0.0, st_, ct_]])
    flip = np.diag([1.0, -1.0, -1.0])  # seen from above: deck z points at the camera
    R = Rx @ Rz @ flip  # deck frame -> camera frame
    t = np.array([0.0, 0.0, distance_m])
    K = np.array([[F_PX, 0, centre_px[0]], [0, F_PX, centre_px[1]], [0, 0, 1]])
    H_deck = K @ np.column_stack([R[:, 0], R[:, 1], t])  # deck (x, y, 1) -> image
    return H_deck @ texture_px_to_deck_m(geometry, px_per_m)


def render(
    distance_m: float = 4.0,
    tilt_deg: float = 0.0,
    yaw_deg: float = 0.0,
    centre_px: tuple[float, float] = (320.0, 180.0),
    geometry: DeckGeometry | None = None,
    rng: np.random.Generator | None = None,
    background: int = 90,
    noise: float = 4.0,
    blur_px: float = 0.0,
    white: int = 235,
    black: int = 30,
) -> SyntheticFrame:
    """A 640x360 frame of the deck on a textured background, with its exact outer ellipse."""
    geometry = geometry if geometry is not None else DeckGeometry()
    rng = rng if rng is not None else np.random.default_rng(0)
    px_per_m = 400.0
    tex = deck_texture(geometry, px_per_m, white=white, black=black)
    H = deck_homography(distance_m, tilt_deg, yaw_deg, centre_px, geometry, px_per_m)
    img = np.full((HEIGHT, WIDTH), background, np.float32)
    img += cv2.GaussianBlur(rng.normal(0.0, 25.0, img.shape).astype(np.float32), (0, 0), 3.0)
    # Warp onto a 4x finer canvas, then average 4x4 blocks: a camera integrates over each
    # pixel, where plain warping of a far deck would alias its thin ring away.
    ss = 4
    S = np.array([[ss, 0.0, 0.5 * (ss - 1)], [0.0, ss, 0.5 * (ss - 1)], [0.0, 0.0, 1.0]])
    big = (WIDTH * ss, HEIGHT * ss)
    warped = cv2.warpPerspective(tex.astype(np.float32), S @ H, big, flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(np.ones(tex.shape, np.float32), S @ H, big, flags=cv2.INTER_LINEAR)
    warped = cv2.resize(warped, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    mask = cv2.resize(mask, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    img = img * (1.0 - mask) + warped * mask
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img += rng.normal(0.0, noise, img.shape).astype(np.float32)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    # Outer circle x^2 + y^2 = R^2 in deck metres -> texture pixels -> image pixels.
    r = geometry.circle_outer_radius_m
    A = texture_px_to_deck_m(geometry, px_per_m)
    C_tex = A.T @ np.diag([1.0, 1.0, -(r**2)]) @ A
    Hi = np.linalg.inv(H)
    return SyntheticFrame(image, conic_to_rect(Hi.T @ C_tex @ Hi), H)


def assert_close(rect: RotatedRect, det_center, det_axes, centre_tol_px=1.0, axis_rel=0.02) -> None:
    (cx, cy), (w, h), _ = rect
    assert math.hypot(det_center[0] - cx, det_center[1] - cy) <= centre_tol_px, (rect, det_center)
    gw, gh = sorted(det_axes)
    lw, lh = sorted((w, h))
    assert abs(gw - lw) <= axis_rel * lw, (rect, det_axes)
    assert abs(gh - lh) <= axis_rel * lh, (rect, det_axes)


# ------------------------------------------------------------------------------------------
# the oracle itself


def test_conic_round_trip() -> None:
    rect = ((100.5, 50.25), (40.0, 90.0), 30.0)
    back = conic_to_rect(rect_to_conic(rect))
    assert back[0] == pytest.approx(rect[0])
    assert sorted(back[1]) == pytest.approx(sorted(rect[1]))


def test_projected_circle_points_lie_on_the_ellipse() -> None:
    geo = DeckGeometry()
    frame = render(distance_m=4.0, tilt_deg=50.0, yaw_deg=20.0)
    A = texture_px_to_deck_m(geo, 400.0)
    th = np.linspace(0, 2 * np.pi, 50)
    deck = np.stack([0.5 * np.cos(th), 0.5 * np.sin(th), np.ones_like(th)])
    img = frame.homography @ np.linalg.inv(A) @ deck
    img = img[:2] / img[2]
    C = rect_to_conic(frame.outer)
    hom = np.vstack([img, np.ones(img.shape[1])])
    vals = np.einsum("in,ij,jn->n", hom, C, hom)
    np.testing.assert_allclose(vals, 0.0, atol=1e-9)


# ------------------------------------------------------------------------------------------
# detection accuracy against the exact ellipse

POSES = [
    # distance_m, tilt_deg, yaw_deg, centre_px
    (4.0, 0.0, 0.0, (320.0, 180.0)),  # top-down, ~85 px
    (2.2, 10.0, 30.0, (300.0, 170.0)),  # close, ~155 px
    (5.0, 55.0, 15.0, (250.0, 200.0)),  # tilted
    (9.0, 30.0, 70.0, (450.0, 120.0)),  # small (~35 px)
    (12.0, 62.0, 40.0, (200.0, 250.0)),  # small and steep: minor axis ~13 px
    (6.0, 70.0, -25.0, (330.0, 160.0)),  # very steep
]


@pytest.mark.parametrize(("distance", "tilt", "yaw", "centre"), POSES)
def test_detects_projected_deck_with_exact_ellipse(distance, tilt, yaw, centre) -> None:
    frame = render(distance, tilt, yaw, centre, rng=np.random.default_rng(1))
    det = DeckDetector().detect(frame.image, t_s=1.5)
    assert det is not None, frame.outer
    minor = min(frame.outer[1])
    # 1 px on the centre (relaxed to 5 % of the minor axis for the tiniest deck), 2 % on axes.
    assert_close(frame.outer, det.center_px, det.axes_px, max(1.0, 0.05 * minor), 0.02)
    assert det.t_s == 1.5
    assert 0.0 <= det.confidence <= 1.0
    expected = ellipse_features_px(Ellipse(tuple(det.center_px), tuple(det.axes_px), det.angle_deg))
    np.testing.assert_allclose(det.features_px, expected)


def test_small_minor_axis_matches_dataset_rule() -> None:
    frame = render(12.0, 62.0, 40.0, (200.0, 250.0), rng=np.random.default_rng(2))
    assert min(frame.outer[1]) < 20.0
    det = DeckDetector().detect(frame.image)
    assert det is not None
    label = EllipseLabel("f", LabelKind.ELLIPSE, frame.outer[0], frame.outer[1], frame.outer[2])
    assert matches(label, EllipseGuess(tuple(det.center_px), tuple(det.axes_px), det.angle_deg))


def test_thinner_ring_and_cross_variant() -> None:
    thin = DeckGeometry(ring_width_m=0.05, cross_arm_width_m=0.05)
    for pose in [(4.0, 0.0, 0.0, (320.0, 180.0)), (5.0, 50.0, 30.0, (300.0, 190.0))]:
        frame = render(*pose, geometry=thin, rng=np.random.default_rng(3))
        det = DeckDetector().detect(frame.image)
        assert det is not None, pose
        assert_close(frame.outer, det.center_px, det.axes_px, 1.0, 0.02)


def test_plain_white_square_variant_without_black_border() -> None:
    frame = render(4.0, 30.0, 10.0, geometry=DeckGeometry(border_width_m=0.0))
    det = DeckDetector().detect(frame.image)
    assert det is not None
    assert_close(frame.outer, det.center_px, det.axes_px)


def test_motion_blur_low_contrast_and_shadow() -> None:
    rng = np.random.default_rng(4)
    frame = render(4.5, 35.0, 20.0, blur_px=1.5, white=170, black=80, noise=6.0, rng=rng)
    img = frame.image.astype(np.float32)
    # A soft shadow across half of the deck.
    xx = np.arange(WIDTH)[None, :]
    img *= np.where(xx > 330, 0.6, 1.0).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    det = DeckDetector().detect(np.clip(img, 0, 255).astype(np.uint8))
    assert det is not None
    assert_close(frame.outer, det.center_px, det.axes_px, 1.5, 0.03)


@pytest.mark.parametrize("centre", [(40.0, 180.0), (320.0, 345.0), (605.0, 35.0)])
def test_deck_cut_by_the_image_border(centre) -> None:
    frame = render(3.0, 20.0, 10.0, centre, rng=np.random.default_rng(5))
    (cx, cy), (w, h), _ = frame.outer
    # Check that a good part of the circle is indeed outside the image.
    th = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    t = math.radians(frame.outer[2])
    xs = cx + 0.5 * w * np.cos(th) * math.cos(t) - 0.5 * h * np.sin(th) * math.sin(t)
    ys = cy + 0.5 * w * np.cos(th) * math.sin(t) + 0.5 * h * np.sin(th) * math.cos(t)
    outside = np.mean((xs < 0) | (xs > WIDTH - 1) | (ys < 0) | (ys > HEIGHT - 1))
    assert 0.2 < outside < 0.6
    det = DeckDetector().detect(frame.image)
    assert det is not None
    # The fit sees only the visible arc: allow 3 % of the axis on the centre and 3 % on axes.
    assert_close(frame.outer, det.center_px, det.axes_px, 0.03 * max(w, h), 0.03)


def test_bgr_input_gives_the_gray_result() -> None:
    frame = render(4.0, 20.0, 5.0)
    det_gray = DeckDetector().detect(frame.image)
    det_bgr = DeckDetector().detect(cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR))
    assert det_gray is not None and det_bgr is not None
    np.testing.assert_allclose(det_gray.center_px, det_bgr.center_px)
    np.testing.assert_allclose(det_gray.axes_px, det_bgr.axes_px)


def test_deterministic() -> None:
    frame = render(5.0, 40.0, 12.0)
    a = DeckDetector().detect(frame.image)
    b = DeckDetector().detect(frame.image.copy())
    assert a is not None and b is not None
    assert a.center_px.tolist() == b.center_px.tolist()
    assert a.confidence == b.confidence


@pytest.mark.parametrize(
    "geometry",
    [DeckGeometry(), DeckGeometry(ring_width_m=0.05, cross_arm_width_m=0.05)],
    ids=["standard", "thin"],
)
def test_pose_grid_detection_rate(geometry: DeckGeometry) -> None:
    """A grid of distances and tilts, random yaw, position, contrast and blur: every deck with
    a minor axis of at least 19 px is found and matches the dataset rule."""
    rng = np.random.default_rng(11)
    det = DeckDetector()
    checked = 0
    for dist in (3.0, 5.0, 8.0, 11.0, 14.0):
        for tilt in (0.0, 30.0, 50.0, 65.0, 72.0):
            yaw = rng.uniform(0.0, 90.0)
            centre = (rng.uniform(200.0, 440.0), rng.uniform(120.0, 240.0))
            frame = render(
                dist,
                tilt,
                yaw,
                centre,
                geometry=geometry,
                rng=rng,
                white=int(rng.uniform(170, 250)),
                black=int(rng.uniform(20, 90)),
                blur_px=rng.uniform(0.0, 1.2),
            )
            if min(frame.outer[1]) < 19.0:
                continue
            checked += 1
            d = det.detect(frame.image)
            assert d is not None, (dist, tilt, frame.outer)
            label = EllipseLabel("f", LabelKind.ELLIPSE, *frame.outer)
            guess = EllipseGuess(tuple(d.center_px), tuple(d.axes_px), d.angle_deg)
            assert matches(label, guess), (dist, tilt, frame.outer, d.center_px, d.axes_px)
    assert checked >= 15


@pytest.mark.parametrize("width_px", [14, 24, 34])
def test_leg_across_the_ring(width_px: int) -> None:
    """A dark bar (a leg) from outside the deck over the ring into the disk: it joins the ring
    to the square's dark edge, so the ring's outer contour is lost; the disk's white holes
    still give the inner edge and the outer edge is found from there."""
    frame = render(3.0, 20.0, 10.0, (320.0, 180.0), rng=np.random.default_rng(3))
    img = frame.image.copy()
    (cx, cy), (a, b), _ = frame.outer
    p0 = (int(cx + 0.55 * a), int(cy - 0.6 * b))
    p1 = (int(cx + 0.2 * a), int(cy - 0.25 * b))
    cv2.line(img, p0, p1, 40, width_px)
    det = DeckDetector().detect(img)
    assert det is not None
    assert_close(frame.outer, det.center_px, det.axes_px, 1.0, 0.02)


def quadcopter_shadow(
    shape: tuple[int, int], centre_px: tuple[float, float], size_px: float, yaw_rad: float
) -> np.ndarray:
    """(H, W) float mask in [0, 1] of a soft quadcopter-shaped shadow: four rotor discs and a
    body, ``size_px`` across."""
    m = np.zeros(shape, np.uint8)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    for dx, dy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        x = centre_px[0] + 0.3 * size_px * (c * dx - s * dy)
        y = centre_px[1] + 0.3 * size_px * (s * dx + c * dy)
        cv2.circle(m, (round(16 * x), round(16 * y)), round(4 * size_px), 255, -1, cv2.LINE_AA, 4)
    body = ((centre_px[0], centre_px[1]), (0.35 * size_px, 0.5 * size_px), math.degrees(yaw_rad))
    cv2.ellipse(m, body, 255, -1, cv2.LINE_AA)
    return np.asarray(cv2.GaussianBlur(m.astype(np.float32) / 255.0, (0, 0), 1.2))


@pytest.mark.parametrize(
    ("pose", "offset", "size", "light"),
    [
        ((3.0, 10.0, 0.0), (0.5, 0.0), 0.7, 0.45),  # on the ring, bulging outside it
        ((3.0, 10.0, 0.0), (0.2, 0.1), 1.0, 0.45),  # ring, cross and disk merged
        ((3.5, 25.0, 30.0), (-0.3, 0.4), 1.0, 0.6),
        ((4.0, 0.0, 60.0), (0.0, -0.55), 0.7, 0.45),
        ((2.6, 30.0, 100.0), (0.45, 0.45), 1.0, 0.6),
        ((2.6, 30.0, 100.0), (0.2, 0.1), 0.7, 0.45),
    ],
)
def test_uav_shadow_over_ring_and_disk(
    pose: tuple[float, float, float], offset: tuple[float, float], size: float, light: float
) -> None:
    """The UAV's own shadow (light = ambient share in the shadow) over the ring, the disk and
    the square: the ring stays near black, the white turns grey; the exact ellipse is found."""
    frame = render(*pose, rng=np.random.default_rng(5))
    (cx, cy), (a, b), _ = frame.outer
    mask = quadcopter_shadow(
        frame.image.shape, (cx + offset[0] * a, cy + offset[1] * b), size * a, 0.4
    )
    shade = 1.0 - (1.0 - light) * mask
    img = np.clip(frame.image.astype(np.float32) * shade, 0, 255).astype(np.uint8)
    det = DeckDetector().detect(img)
    assert det is not None
    assert_close(frame.outer, det.center_px, det.axes_px)
