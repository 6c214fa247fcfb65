"""Pixel faults: post-processes of a rendered camera frame (see :mod:`deckland.sim.faults`).

Black and overexposed frames, a second deck pattern painted on the road near the vehicle (a
distractor, drawn under the truck: the truck's boxes hide it), and a dark blob (a bird or a
cloud's shadow) crossing the deck's image. Each is decided when the frame is *prepared* (its
placement comes from the frame's truth: camera pose, truck state) and applied when the frame
is *drawn*, so a deferred frame gets the same pixels whenever it is read.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from deckland._validate import FloatArray
from deckland.sim.config import SimConfig
from deckland.sim.deck import deck_texture, texture_px_to_deck_m
from deckland.sim.faults import FaultName, FaultSpec
from deckland.sim.render import FrameJob, sun_direction_w
from deckland.sim.truck import Box, TruckState, deck_center_w, truck_boxes

#: Resolution of the painted distractor's texture, pixels per metre.
_DISTRACTOR_PX_PER_M = 100.0
#: Nearest camera depth at which a painted corner is drawn, metres.
_NEAR_M = 0.3

PixelOp = Callable[[np.ndarray], np.ndarray]


def project_px(K: FloatArray, w_R_c: FloatArray, w_t_c_m: FloatArray, points_w_m: FloatArray
               ) -> tuple[FloatArray, FloatArray]:
    """World points (N, 3) to pixels (N, 2) (camera.py convention) and depths (N,), metres."""
    pc = (np.asarray(points_w_m, dtype=np.float64) - w_t_c_m) @ w_R_c
    z = pc[:, 2]
    uv = pc @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        px = uv[:, :2] / uv[:, 2:3]
    return px, z


def plane_homography(K: FloatArray, w_R_c: FloatArray, w_t_c_m: FloatArray, w_R_p: FloatArray,
                     w_t_p_m: FloatArray) -> FloatArray:
    """(3, 3) map from plane coordinates ``(x, y, 1)`` (frame p) to pixels (camera.py)."""
    c_R_w = w_R_c.T
    cols = np.column_stack([c_R_w @ w_R_p[:, 0], c_R_w @ w_R_p[:, 1], c_R_w @ (w_t_p_m - w_t_c_m)])
    out: FloatArray = K @ cols
    return out


def truck_mask(shape: tuple[int, int], K: FloatArray, w_R_c: FloatArray, w_t_c_m: FloatArray,
               truck: TruckState, boxes: tuple[Box, ...]) -> np.ndarray:
    """uint8 mask (255 = truck) of the truck's boxes in the image (convex hull of each box)."""
    mask = np.zeros(shape, np.uint8)
    for b in boxes:
        px, z = project_px(K, w_R_c, w_t_c_m, truck.to_world(b.corners()))
        if np.any(z < _NEAR_M):
            continue
        hull = cv2.convexHull(np.round((px - 0.5) * 16).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 255, cv2.LINE_AA, 4)
    return mask


def darken_blob(img: np.ndarray, centre_px: FloatArray, axes_px: tuple[float, float],
                angle_deg: float, darkness: float) -> np.ndarray:
    """``img`` dimmed by ``darkness`` (0-1) inside a soft-edged ellipse (a new array)."""
    h, w = img.shape
    mask = np.zeros((h, w), np.uint8)
    c = (round((float(centre_px[0]) - 0.5) * 16), round((float(centre_px[1]) - 0.5) * 16))
    ax = (max(1, round(axes_px[0] * 8)), max(1, round(axes_px[1] * 8)))
    if abs(c[0]) > 1 << 24 or abs(c[1]) > 1 << 24:
        return img.copy()
    cv2.ellipse(mask, c, ax, angle_deg, 0, 360, 255, -1, cv2.LINE_AA, 4)
    k = max(3, 2 * round(0.1 * min(axes_px)) + 1)
    soft = cv2.GaussianBlur(mask, (k, k), 0).astype(np.float32)
    keep = (255 - np.rint(darkness * soft)).astype(np.uint8)
    out: np.ndarray = cv2.multiply(img, keep, scale=1.0 / 255.0)
    return out


class PixelFaults:
    """Prepares the pixel post-process of each frame for one pixel fault.

    Args:
        spec: The fault (black, overexposed, distractor deck or moving occluder).
        config: The scenario (camera intrinsics, deck and truck geometry, sun).
    """

    def __init__(self, spec: FaultSpec, config: SimConfig) -> None:
        self.spec = spec
        self.config = config
        self.K = config.camera.camera.K
        self.shape = (config.camera.camera.height_px, config.camera.camera.width_px)
        self.boxes = truck_boxes(config.truck)
        geo = config.truck.deck
        self._texture = deck_texture(geo, _DISTRACTOR_PX_PER_M, white=250, black=30)
        self._A_tex = texture_px_to_deck_m(geo, _DISTRACTOR_PX_PER_M)
        im = config.imaging
        sun = sun_direction_w(im.sun_elevation_rad, im.sun_azimuth_rad)
        a = im.ambient_fraction
        self._ground_light = a + (1.0 - a) * max(0.0, float(sun[2]))  # fraction of 255
        #: Where the distractor is painted: (x, y) ENU metres and its heading, radians.
        self.distractor_pose: tuple[float, float, float] | None = None

    def prepare(self, t_s: float, start_t_s: float, end_t_s: float, job: FrameJob
                ) -> PixelOp | None:
        """The post-process of the frame exposed at ``t_s`` (None: leave it as rendered)."""
        f = self.spec.name
        if f is FaultName.BLACK_FRAMES:
            level = round(self.spec.param("grey_level"))
            return lambda img: np.full_like(img, level)
        if f is FaultName.OVEREXPOSED_FRAMES:
            gain = self.spec.param("gain")
            return lambda img: np.asarray(cv2.convertScaleAbs(img, alpha=gain, beta=40.0))
        truck = job.truck
        if truck is None:
            return None
        if f is FaultName.DISTRACTOR_DECK:
            return self._prepare_distractor(job, truck)
        if f is FaultName.MOVING_OCCLUDER:
            u = (t_s - start_t_s) / max(end_t_s - start_t_s, 1e-9)
            return self._prepare_occluder(job, truck, u)
        return None

    def _prepare_distractor(self, job: FrameJob, truck: TruckState) -> PixelOp | None:
        if self.distractor_pose is None:  # painted where the deck was at the fault's start
            c = deck_center_w(truck, self.config.truck)
            h = truck.heading_rad
            al, lat = self.spec.param("along_m"), self.spec.param("lateral_m")
            self.distractor_pose = (float(c[0]) + al * math.cos(h) - lat * math.sin(h),
                                    float(c[1]) + al * math.sin(h) + lat * math.cos(h), h)
        x, y, h = self.distractor_pose
        R, t = job.w_R_c, job.w_t_c_m
        w_R_p = np.array([[math.cos(h), -math.sin(h), 0.0], [math.sin(h), math.cos(h), 0.0],
                          [0.0, 0.0, 1.0]])
        hs = 0.5 * self.config.truck.deck.side_m
        corners = np.array([[x, y, 0.0]]) + np.array(
            [[hs, hs, 0.0], [-hs, hs, 0.0], [-hs, -hs, 0.0], [hs, -hs, 0.0]]) @ w_R_p.T
        px, z = project_px(self.K, R, t, corners)
        h_img, w_img = self.shape
        if np.any(z < _NEAR_M) or (px[:, 0].max() < 0 or px[:, 0].min() > w_img
                                   or px[:, 1].max() < 0 or px[:, 1].min() > h_img):
            return None
        T_half = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
        M = T_half @ plane_homography(self.K, R, t, w_R_p, np.array([x, y, 0.0])) @ self._A_tex
        occ = truck_mask(self.shape, self.K, R, t, truck, self.boxes)
        level = self._ground_light * job.gain
        tex, ones = self._texture, np.full_like(self._texture, 255)

        def paint(img: np.ndarray) -> np.ndarray:
            size = (w_img, h_img)
            lit = cv2.warpPerspective(tex, M, size, flags=cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            alpha = cv2.warpPerspective(ones, M, size, flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            alpha = cv2.multiply(alpha, cv2.bitwise_not(occ), scale=1.0 / 255.0)
            a = np.asarray(alpha, dtype=np.float32) / 255.0
            lit = np.asarray(lit, dtype=np.float32)
            out = img.astype(np.float32) * (1.0 - a) + np.minimum(lit * level, 255.0) * a
            res: np.ndarray = np.clip(np.rint(out), 0, 255).astype(np.uint8)
            return res

        return paint

    def _prepare_occluder(self, job: FrameJob, truck: TruckState, u: float) -> PixelOp | None:
        c_w = deck_center_w(truck, self.config.truck)
        px, z = project_px(self.K, job.w_R_c, job.w_t_c_m, c_w[np.newaxis, :])
        if z[0] < _NEAR_M:
            return None
        fx = float(self.K[0, 0])
        deck_px = fx * 2.0 * self.config.truck.deck.circle_outer_radius_m / float(z[0])
        size = self.spec.param("size_frac") * deck_px
        a = self.spec.param("direction_rad")
        d = np.array([math.cos(a), math.sin(a)])
        path = 2.0 * deck_px + 2.0 * size  # enters and leaves the deck's neighbourhood
        centre = px[0] + (u - 0.5) * path * d
        darkness = self.spec.param("darkness")
        axes = (size, 0.5 * size)  # a bird's (or a cloud's) elongated silhouette
        return lambda img: darken_blob(img, centre, axes, math.degrees(a), darkness)


def deck_in_view(config: SimConfig, job: FrameJob) -> bool:
    """Whether the deck's centre projects inside the image of ``job`` (truth)."""
    if job.truck is None:
        return False
    c = deck_center_w(job.truck, config.truck)
    px, z = project_px(config.camera.camera.K, job.w_R_c, job.w_t_c_m, c[np.newaxis, :])
    cam = config.camera.camera
    return bool(z[0] > _NEAR_M and 0.0 <= px[0, 0] <= cam.width_px
                and 0.0 <= px[0, 1] <= cam.height_px)
