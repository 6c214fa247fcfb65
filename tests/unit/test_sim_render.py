"""Renderer geometry against pinhole projection and an independent per-pixel ray cast."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from deckland.frames import rotation_from_rpy
from deckland.messages import GimbalAngles
from deckland.sim.config import SimConfig, load_sim_config
from deckland.sim.deck import pattern_reflectance
from deckland.sim.render import IMAGE_GAIN, Renderer, camera_pose_w
from deckland.sim.truck import TruckState
from deckland.sim.world import GroundMap


def flat_ground(value: int = 40) -> GroundMap:
    img = np.full((64, 64), value, np.uint8)
    return GroundMap(img, 0.5, -64.0, 64.0, value)


def truck_at(x: float, y: float, heading: float) -> TruckState:
    return TruckState(0.0, 0.0, np.array([x, y, 0.0]), heading, np.zeros(3), 0.0, 0.0)


def config(**kw: object) -> SimConfig:
    return load_sim_config(imaging__sun_elevation_deg=90.0, **kw)  # type: ignore[arg-type]


def deck_corners_w(cfg: SimConfig, truck: TruckState) -> np.ndarray:
    c = cfg.truck.deck.corners_d_m() + np.array([cfg.truck.deck_center_x_m, 0.0,
                                                  cfg.truck.deck.height_m])
    return truck.to_world(c)


def bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Sample img at continuous camera.py pixel coordinates (centre of pixel i at i + 0.5)."""
    mx = (pts[..., 0] - 0.5).astype(np.float32)
    my = (pts[..., 1] - 0.5).astype(np.float32)
    out = cv2.remap(img.astype(np.float32), mx, my, cv2.INTER_LINEAR)
    return np.asarray(out, dtype=np.float64)


def measure_corners(img: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """Fit lines to the four edges of a bright quad by sub-pixel edge crossings; intersect."""
    lines = []
    centre = quad.mean(axis=0)
    for i in range(4):
        a, b = quad[i], quad[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        if n @ (a - centre) < 0:
            n = -n
        offs = np.linspace(-5.0, 5.0, 201)
        pts = []
        for t in np.linspace(0.2, 0.8, 31):
            p = a + t * (b - a)
            prof = bilinear(img, (p + offs[:, None] * n)[None])[0]
            lo, hi = prof[-1], prof[0]
            mid = 0.5 * (lo + hi)
            k = np.flatnonzero((prof[:-1] - mid) * (prof[1:] - mid) <= 0)
            if len(k) == 0 or hi - lo < 50:
                continue
            j = k[0]
            f = (prof[j] - mid) / (prof[j] - prof[j + 1])
            pts.append(p + (offs[j] + f * (offs[1] - offs[0])) * n)
        pts_a = np.array(pts)
        m = pts_a.mean(axis=0)
        _, _, vt = np.linalg.svd(pts_a - m)
        lines.append((m, vt[0]))
    out = []
    for i in range(4):
        (p1, d1), (p2, d2) = lines[(i - 1) % 4], lines[i]
        s = np.linalg.solve(np.column_stack([d1, -d2]), p2 - p1)
        out.append(p1 + s[0] * d1)
    return np.array(out)


POSES = [
    # (offset from deck centre (x, y, z), yaw, gimbal pitch deg, gimbal roll deg)
    ((0.1, 0.2, 4.0), 0.3, 90.0, 0.0),
    ((-0.4, 0.3, 5.0), -1.0, 70.0, 3.0),
    ((0.3, -0.3, 3.5), 2.0, 75.0, -5.0),
]


@pytest.mark.parametrize(("offset", "yaw", "pitch_deg", "roll_deg"), POSES)
def test_deck_corners_render_at_their_pinhole_projection(
    offset: tuple[float, float, float], yaw: float, pitch_deg: float, roll_deg: float
) -> None:
    cfg = config(truck__deck__border_width_m=0.0)
    r = Renderer(cfg, np.random.default_rng(0), ground=flat_ground())
    truck = truck_at(3.0, -2.0, 0.7)
    deck_c = deck_corners_w(cfg, truck).mean(axis=0)
    uav = deck_c + np.array(offset)
    g = GimbalAngles(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    w_R_c, w_t_c = camera_pose_w(uav, np.eye(3), yaw, g, np.array(cfg.camera.b_t_c_m))
    img = r.render(w_R_c, w_t_c, truck, effects=False)
    pc = (deck_corners_w(cfg, truck) - w_t_c) @ w_R_c
    proj, front = cfg.camera.camera.project(pc)
    assert front.all()
    inside = (proj[:, 0] > 8) & (proj[:, 0] < 632) & (proj[:, 1] > 8) & (proj[:, 1] < 352)
    assert inside.all(), proj
    got = measure_corners(img, proj)
    err = np.linalg.norm(got - proj, axis=1)
    assert err.max() < 0.5, (err, got, proj)


def ray_cast_deck_pattern(cfg: SimConfig, truck: TruckState, w_R_c: np.ndarray,
                          w_t_c: np.ndarray) -> np.ndarray:
    """Second implementation: per-pixel ray/deck-plane intersection -> -1 / 0 black / 1 white."""
    cam = cfg.camera.camera
    u, v = np.meshgrid(np.arange(cam.width_px) + 0.5, np.arange(cam.height_px) + 0.5)
    rays_c = np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px,
                       np.ones_like(u)], axis=-1)
    rays_w = rays_c @ w_R_c.T
    hgt = cfg.truck.deck.height_m
    t = (hgt - w_t_c[2]) / rays_w[..., 2]
    p = w_t_c + t[..., None] * rays_w
    pt = truck.to_truck(p)
    xd, yd = pt[..., 0] - cfg.truck.deck_center_x_m, pt[..., 1]
    half = 0.5 * cfg.truck.deck.side_m
    on = (t > 0) & (np.abs(xd) < half) & (np.abs(yd) < half)
    refl = pattern_reflectance(cfg.truck.deck, xd, yd)
    return np.where(on, refl, -1.0)


@pytest.mark.parametrize("partial", [False, True])
def test_deck_pattern_matches_per_pixel_ray_cast(partial: bool) -> None:
    cfg = config()
    r = Renderer(cfg, np.random.default_rng(1), ground=flat_ground())
    truck = truck_at(-5.0, 7.0, -2.2)
    deck_c = deck_corners_w(cfg, truck).mean(axis=0)
    if partial:  # deck cut by the image's left border
        uav, yaw, g = deck_c + np.array([0.0, -2.4, 3.0]), 0.0, GimbalAngles(0.0, 1.5, 0.0)
    else:
        uav, yaw, g = deck_c + np.array([0.2, -0.1, 3.5]), 0.4, GimbalAngles(0.05, 1.45, 0.0)
    w_R_c, w_t_c = camera_pose_w(uav, rotation_from_rpy(0.05, -0.1, yaw), yaw, g,
                                 np.array(cfg.camera.b_t_c_m))
    img = r.render(w_R_c, w_t_c, truck, effects=False)
    exp = ray_cast_deck_pattern(cfg, truck, w_R_c, w_t_c)
    on = exp >= 0
    frac_on = on.mean()
    if partial:
        cols = np.flatnonzero(on.any(axis=0))
        assert cols.min() == 0 and 0.05 < frac_on < 0.9  # really cut by the border
    # pixels whose 5x5 neighbourhood has one expected value (away from pattern edges)
    k = np.ones((5, 5), np.uint8)
    white = cv2.erode((exp == 1).astype(np.uint8), k).astype(bool)
    black = cv2.erode((exp == 0).astype(np.uint8), k).astype(bool)
    assert white.sum() > 2000 and black.sum() > 1000
    thr = 0.5 * (np.median(img[white]) + np.median(img[black]))
    assert np.mean(img[white] > thr) == 1.0
    assert np.mean(img[black] < thr) == 1.0


@pytest.mark.parametrize(("pitch_deg", "roll_deg"), [(10.0, 0.0), (-5.0, 0.0), (20.0, 8.0)])
def test_horizon_is_where_horizontal_rays_project(pitch_deg: float, roll_deg: float) -> None:
    cfg = config()
    r = Renderer(cfg, np.random.default_rng(2), ground=flat_ground(40))
    g = GimbalAngles(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    w_R_c, w_t_c = camera_pose_w(np.array([0.0, 0.0, 3.0]), np.eye(3), 0.0, g, np.zeros(3))
    img = r.render(w_R_c, w_t_c, None, effects=False).astype(float)
    cam = cfg.camera.camera
    # analytic horizon: pixels whose ray has zero world z component
    c_R_w = w_R_c.T
    for col in (40, 320, 600):
        u = col + 0.5
        # solve d_z(u, v) = 0 for v (d_z linear in v)
        a = (w_R_c @ np.linalg.inv(cam.K))[2]
        v_h = -(a[0] * u + a[2]) / a[1]
        prof = img[:, col]
        sky, ground = prof.max(), prof.min()
        mid = 0.5 * (sky + ground)
        j = np.flatnonzero((prof[:-1] - mid) * (prof[1:] - mid) <= 0)
        assert len(j) == 1
        f = (prof[j[0]] - mid) / (prof[j[0]] - prof[j[0] + 1])
        v_meas = j[0] + 0.5 + f  # between pixel centres j + 0.5 and j + 1.5
        assert abs(v_meas - v_h) < 0.6, (col, v_meas, v_h)
        assert prof[0] > prof[-1]  # sky above, ground below
    del c_R_w


def test_truck_occludes_ground_and_deck_is_on_top() -> None:
    cfg = config()
    r = Renderer(cfg, np.random.default_rng(3), ground=flat_ground(40))
    truck = truck_at(0.0, 0.0, 0.0)
    # straight down from 6 m over the deck centre: deck fills the centre, chassis ahead/behind
    uav = np.array([cfg.truck.deck_center_x_m, 0.0, 6.0])
    w_R_c, w_t_c = camera_pose_w(uav, np.eye(3), 0.0, GimbalAngles(0.0, math.pi / 2, 0.0),
                                 np.zeros(3))
    img = r.render(w_R_c, w_t_c, truck, effects=False)
    cam = cfg.camera.camera

    def px(p: np.ndarray) -> tuple[int, int]:
        uv, _ = cam.project(((p - w_t_c) @ w_R_c)[None])
        return int(uv[0, 0]), int(uv[0, 1])

    u, v = px(np.array([cfg.truck.deck_center_x_m + 0.6, 0.0, 1.5]))  # white part of deck
    assert img[v, u] > 240
    u, v = px(np.array([1.2, 0.0, 1.35]))  # cab roof (ahead of the deck)
    cab = next(b for b in r.boxes if b.name == "cab")
    assert abs(int(img[v, u]) - round(cab.albedo * IMAGE_GAIN)) <= 2
    u, v = px(np.array([0.0, 3.0, 0.0]))  # bare ground beside the truck
    assert abs(int(img[v, u]) - round(40 * IMAGE_GAIN)) <= 2


def test_deck_outer_ellipse_label_matches_projection_and_pixels() -> None:
    cfg = config()
    r = Renderer(cfg, np.random.default_rng(4), ground=flat_ground())
    truck = truck_at(2.0, 1.0, 0.5)
    deck_c = deck_corners_w(cfg, truck).mean(axis=0)
    # fronto-parallel: a circle of diameter f * D / distance around the projected centre
    w_R_c, w_t_c = camera_pose_w(deck_c + np.array([0.0, 0.0, 3.0]), np.eye(3), 0.5,
                                 GimbalAngles(0.0, math.pi / 2, 0.0), np.zeros(3))
    lab = r.deck_outer_ellipse_px(w_R_c, w_t_c, truck)
    assert lab is not None
    centre, axes, _ = lab
    f = cfg.camera.camera.fx_px
    np.testing.assert_allclose(axes, [f * 1.0 / 3.0] * 2, rtol=1e-4)
    np.testing.assert_allclose(centre, [320.0, 180.0], atol=1e-3)
    # oblique: pixels just inside the label's ellipse are black ring, just outside white
    w_R_c, w_t_c = camera_pose_w(deck_c + np.array([-1.5, 0.5, 2.5]), np.eye(3), 0.3,
                                 GimbalAngles(0.05, 1.0, 0.0), np.zeros(3))
    img = r.render(w_R_c, w_t_c, truck, effects=False)
    lab = r.deck_outer_ellipse_px(w_R_c, w_t_c, truck)
    assert lab is not None
    (cx, cy), (ax, ay), ang = lab
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))

    def ring(scale: float) -> np.ndarray:
        x = 0.5 * ax * scale * np.cos(t)
        y = 0.5 * ay * scale * np.sin(t)
        return np.column_stack([cx + c * x - s * y, cy + s * x + c * y])

    inside = bilinear(img, ring(0.96)[None])[0]
    outside = bilinear(img, ring(1.04)[None])[0]
    assert inside.max() < 60 and outside.min() > 150


def test_motion_blur_extent_is_the_image_motion_during_exposure() -> None:
    cfg = config()
    r = Renderer(cfg, np.random.default_rng(5), ground=flat_ground())
    g = GimbalAngles(0.0, math.pi / 2, 0.0)
    w_R_c0, w_t_c0 = camera_pose_w(np.array([0.0, 0.0, 5.0]), np.eye(3), 0.0, g, np.zeros(3))
    w_R_c1, w_t_c1 = camera_pose_w(np.array([0.04, 0.0, 5.0]), np.eye(3), 0.0, g, np.zeros(3))
    du, dv = r.motion_blur_px(w_R_c0, w_t_c0, w_R_c1, w_t_c1)
    f = cfg.camera.camera.fx_px
    # moving forward (+x, image up when looking down with yaw 0): the ground moves down
    assert du == pytest.approx(0.0, abs=1e-9)
    assert dv == pytest.approx(f * 0.04 / 5.0, rel=1e-9)
    # a yaw rotation of 0.01 rad moves the image-centre ground point by f * 0 (it is on the
    # axis) but a pitch change of 0.01 rad moves it by f * tan(0.01)
    g2 = GimbalAngles(0.0, math.pi / 2 - 0.01, 0.0)
    w_R_c2, w_t_c2 = camera_pose_w(np.array([0.0, 0.0, 5.0]), np.eye(3), 0.0, g2, np.zeros(3))
    du, dv = r.motion_blur_px(w_R_c0, w_t_c0, w_R_c2, w_t_c2)
    assert math.hypot(du, dv) == pytest.approx(f * math.tan(0.01), rel=1e-6)
