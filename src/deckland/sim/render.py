"""Planar-scene renderer: exact homographies of the ground and deck, shaded truck boxes, effects.

A scene of planes renders exactly by homographies: the ground albedo (one large image, see
:func:`deckland.sim.world.build_ground`) is warped into the camera with ``cv2.warpPerspective``,
the deck texture with a second warp into the deck's region only (a transparent border
composites it over what is drawn with its edge's coverage in the same pass), and the truck body
is drawn as flat-shaded box faces in painter's order (separating-axis ordering, exact for the
disjoint boxes of :func:`deckland.sim.truck.truck_boxes`). From above the deck, what its image
hides (ground, ground shadows, the boxes and faces below it) is not drawn at all
(:meth:`Renderer._deck_cover_px`); the pixels are the same.

:class:`Renderer` composes the frame's passes; the truck's boxes and the deck's top are drawn by
:class:`deckland.sim.truck_painter.TruckPainter`, the shadows by
:class:`deckland.sim.shadows.ShadowPainter`, both into the
:class:`deckland.sim.raster.FrameCanvas` the renderer owns (its albedo and light buffers, with
the anti-aliased fills of :mod:`deckland.sim.raster`).

Image formation: ``pixel = albedo * light / 255 * exposure * 1.1`` where ``light`` is Lambert
shading (``ambient + (1 - ambient) * max(0, n . sun)``, with the ground in shadow at
``ambient``); shadows of the truck and the UAV are cast onto the ground and deck along the sun;
then an optional specular glare spot on the deck, vignetting, motion blur along the image motion
during the exposure, and sensor noise.

Pixel convention (as :mod:`deckland.camera`): pixel ``(i, j)`` covers ``[i, i+1) x [j, j+1)``
so its centre is ``(i + 0.5, j + 0.5)``; a world point projects where
:meth:`deckland.camera.PinholeCamera.project` says. Lens distortion is not rendered.

Usage (controller-independent, e.g. in tests)::

    r = Renderer(config, np.random.default_rng(0))
    w_R_c, w_t_c = camera_pose_w(uav_pos, w_R_b, yaw, GimbalAngles(pitch_rad=pi/2), b_t_c)
    image = r.render(w_R_c, w_t_c, truck_state, uav_position_w_m=uav_pos)   # (360, 640) uint8
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from deckland._validate import FloatArray, as_float_array
from deckland.frames import body_R_camera, rot_z
from deckland.messages import CameraFrame, GimbalAngles
from deckland.sim import raster
from deckland.sim.config import SimConfig
from deckland.sim.raster import FrameCanvas
from deckland.sim.shadows import ShadowPainter
from deckland.sim.truck import Box, TruckState
from deckland.sim.truck_painter import DECK_PX_PER_M, TruckPainter
from deckland.sim.world import GroundMap, build_ground

__all__ = ["DECK_PX_PER_M", "IMAGE_GAIN", "DeferredFrame", "FrameJob", "Renderer",
           "camera_pose_w", "sun_direction_w"]

_SKY_VALUE = 215
#: Camera response: grey level = albedo * light / 255 * exposure * IMAGE_GAIN (white deck
#: in full sun saturates, as on the real outdoor frames).
IMAGE_GAIN = 1.1


def camera_pose_w(
    uav_position_w_m: FloatArray,
    w_R_b: FloatArray,
    yaw_rad: float,
    gimbal: GimbalAngles,
    b_t_c_m: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Camera pose in the world from the UAV pose and the gimbal angles.

    Args:
        uav_position_w_m: (3,) body origin, ENU metres.
        w_R_b: (3, 3) body attitude (FLU in ENU).
        yaw_rad: Body yaw (the heading frame ``H`` is ``Rz(yaw)``).
        gimbal: Camera angles relative to ``H`` (positive pitch looks down).
        b_t_c_m: (3,) optical centre in the body frame, metres.

    Returns:
        ``(w_R_c, w_t_c_m)``: optical-frame orientation and centre in the world.
    """
    w_R_c = rot_z(yaw_rad) @ body_R_camera(gimbal.roll_rad, gimbal.pitch_rad, gimbal.yaw_rad)
    w_t_c = np.asarray(uav_position_w_m, dtype=np.float64) + w_R_b @ np.asarray(b_t_c_m, float)
    return w_R_c, w_t_c


def sun_direction_w(elevation_rad: float, azimuth_rad: float) -> FloatArray:
    """(3,) unit vector from the scene towards the sun (ENU)."""
    ce = math.cos(elevation_rad)
    return np.array([ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad),
                     math.sin(elevation_rad)])


@dataclass(frozen=True)
class FrameJob:
    """One frame to draw: its camera pose and scene, with its random draws already made.

    Made by :meth:`Renderer.prepare`, drawn by :meth:`Renderer.draw`.

    Attributes:
        w_R_c: (3, 3) optical-frame orientation in ENU.
        w_t_c_m: (3,) optical centre in ENU, metres.
        truck: Truck truth state (None: no truck).
        uav_position_w_m: (3,) UAV body position for its shadow, or None.
        uav_yaw_rad: UAV yaw for the shadow.
        blur_px: Image motion during the exposure, pixels.
        effects: False for the clean image.
        gain: Exposure gain of this frame (with its random variation).
        noise_offset_px: ``(row, col)`` offset into the noise pattern, or None (no noise).
        paint_order: Far-to-near order of the truck's boxes (None: the truck is not in view).
    """

    w_R_c: FloatArray
    w_t_c_m: FloatArray
    truck: TruckState | None
    uav_position_w_m: FloatArray | None
    uav_yaw_rad: float
    blur_px: tuple[float, float]
    effects: bool
    gain: float
    noise_offset_px: tuple[int, int] | None
    paint_order: list[int] | None = None


class DeferredFrame(CameraFrame):
    """A :class:`~deckland.messages.CameraFrame` whose pixels are drawn when first read.

    The simulator hands these to controllers: a frame the mission skips (the detector runs on
    every third frame while waiting for the vehicle) is never drawn, and one that is read gets
    exactly the pixels an eager render would have given (its random draws were made in
    :meth:`Renderer.prepare`, in order).

    Args:
        draw: Makes the image, e.g. ``functools.partial(renderer.draw, job)``; called once.
        t_s: Exposure time stamp, seconds.
        gimbal: Gimbal angles at the exposure.
        seq: Frame counter.
    """

    def __init__(self, draw: Callable[[], np.ndarray], t_s: float, gimbal: GimbalAngles,
                 seq: int = 0) -> None:
        object.__setattr__(self, "_draw", draw)
        object.__setattr__(self, "_pixels", None)
        object.__setattr__(self, "t_s", t_s)
        object.__setattr__(self, "gimbal", gimbal)
        object.__setattr__(self, "seq", seq)

    @property
    def image(self) -> np.ndarray:
        """(H, W) uint8 image, drawn on first access."""
        img: np.ndarray | None = self.__dict__["_pixels"]
        if img is None:
            img = self.__dict__["_draw"]()
            object.__setattr__(self, "_pixels", img)
            object.__setattr__(self, "_draw", None)
        return img

    @property
    def drawn(self) -> bool:
        """Whether the pixels have been drawn."""
        return self.__dict__["_pixels"] is not None


class Renderer:
    """Renders grayscale camera frames of the arena, the truck and the deck.

    Args:
        config: Simulator configuration (world, truck, camera intrinsics, imaging).
        rng: Random generator for per-frame noise, exposure variation and the per-trial glare
            decision.
        ground: Ground albedo map; default :func:`build_ground` of ``config.world`` (cached).
    """

    def __init__(
        self, config: SimConfig, rng: np.random.Generator, ground: GroundMap | None = None
    ) -> None:
        self.config = config
        self._rng = rng
        cam = config.camera.camera
        self.camera = cam
        self.width_px, self.height_px = cam.width_px, cam.height_px
        self.K = cam.K
        self.K_inv = np.linalg.inv(self.K)
        self.ground = ground if ground is not None else build_ground(config.world)
        self._A_ground = self.ground.texture_px_to_world_m()
        im = config.imaging
        self.sun_w = sun_direction_w(im.sun_elevation_rad, im.sun_azimuth_rad)
        self._ambient = im.ambient_fraction
        # the frame's buffers and projection, shared with the painters
        self.canvas = FrameCanvas(cam, self.sun_w, self._ambient)
        self._albedo, self._light = self.canvas.albedo, self.canvas.light
        self.truck_painter = TruckPainter(config, self.canvas)
        self.boxes: tuple[Box, ...] = self.truck_painter.boxes
        self.shadows = ShadowPainter(config, self.canvas, self.boxes)
        g = np.arange(-48, 49, dtype=np.float32) / 16.0  # +-3 sigma in 97 samples
        gauss = np.exp(-0.5 * (g[:, None] ** 2 + g[None, :] ** 2))
        self._glare_template = np.clip(
            np.rint(config.imaging.glare_strength * gauss), 0, 255).astype(np.uint8)
        self._glare_spots: dict[int, np.ndarray] = {}
        hs = 0.5 * config.truck.deck.side_m
        dc, dz = config.truck.deck_center_x_m, config.truck.deck.height_m
        self._deck_top_t = np.array([[dc + hs, hs, dz], [dc - hs, hs, dz],
                                     [dc - hs, -hs, dz], [dc + hs, -hs, dz]])
        h, w = self.height_px, self.width_px
        self._mask = np.zeros((h, w), np.uint8)  # the deck's coverage (see _deck_mask)
        self._deck_mask_box: tuple[int, int, int, int] | None = None
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx + 0.5 - cam.cx_px) ** 2 + (yy + 0.5 - cam.cy_px) ** 2) / (
            cam.cx_px**2 + cam.cy_px**2
        )
        self._vignette = np.clip(255.0 * (1.0 - im.vignetting * r2), 0, 255).astype(np.uint8)
        self._noise_pad = 32
        if im.noise_sigma > 0:
            nz = rng.normal(0.0, im.noise_sigma, size=(h + self._noise_pad, w + self._noise_pad))
            nz = np.rint(nz)
            self._noise_pos = np.clip(nz, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-nz, 0, 255).astype(np.uint8)
        self.glare_active = bool(rng.random() < im.glare_probability)
        self._exposure_x = 0.0
        self._ground_light = self.canvas.lambert(np.array([0.0, 0.0, 1.0]))
        fr = np.array([[cam.fx_px, 0.0, cam.cx_px], [-cam.fx_px, 0.0, cam.width_px - cam.cx_px],
                       [0.0, cam.fy_px, cam.cy_px], [0.0, -cam.fy_px, cam.height_px - cam.cy_px]])
        self._frustum_normals = fr / np.linalg.norm(fr, axis=1, keepdims=True)
        # bounding sphere of the truck and its shadow: body half-diagonal plus shadow length
        tc = config.truck
        top = tc.deck.height_m
        shadow_len = top / max(math.tan(im.sun_elevation_rad), 0.05)
        self._shadow_shift = 0.5 * shadow_len * np.array([self.sun_w[0], self.sun_w[1], 0.0]) / (
            max(1e-9, math.hypot(self.sun_w[0], self.sun_w[1])))
        self._truck_radius = (math.sqrt((0.5 * tc.length_m + abs(tc.deck_center_x_m)) ** 2
                                        + (0.5 * max(tc.width_m, tc.deck.side_m)) ** 2
                                        + (0.5 * top + 0.1) ** 2) + 0.5 * shadow_len + 0.2)

    # ------------------------------------------------------------------ helpers
    def project_w(self, points_w_m: FloatArray, c_R_w: FloatArray, w_t_c: FloatArray
                  ) -> FloatArray:
        """(N, 3) world points to (N, 2) pixel coordinates (camera.py convention), no clipping."""
        pc = (np.asarray(points_w_m, dtype=np.float64) - w_t_c) @ c_R_w.T
        uv = pc @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def motion_blur_px(self, w_R_c0: FloatArray, w_t_c0: FloatArray, w_R_c1: FloatArray,
                       w_t_c1: FloatArray) -> tuple[float, float]:
        """Image motion (du, dv) of the ground point under the principal point between poses.

        Pass the camera pose at the start and end of the exposure.
        """
        ray = w_R_c1 @ np.array([0.0, 0.0, 1.0])
        if ray[2] > -1e-3:
            dist = 50.0
        else:
            dist = min(200.0, -w_t_c1[2] / ray[2])
        p = w_t_c1 + dist * ray
        uv0 = self.project_w(p[np.newaxis], w_R_c0.T, w_t_c0)[0]
        uv1 = self.project_w(p[np.newaxis], w_R_c1.T, w_t_c1)[0]
        d = uv1 - uv0
        if not np.all(np.isfinite(d)):
            return 0.0, 0.0
        return float(d[0]), float(d[1])

    def _truck_sphere_centre(self, truck: TruckState) -> FloatArray:
        c: FloatArray = truck.position_w_m + np.array([0.0, 0.0, 0.75]) - self._shadow_shift
        return c

    def _sphere_visible(self, centre_w: FloatArray, radius_m: float, c_R_w: FloatArray,
                        w_t_c: FloatArray) -> bool:
        """Whether a sphere may intersect the view frustum (conservative)."""
        pc = c_R_w @ (np.asarray(centre_w, float) - w_t_c)
        if pc[2] < -radius_m:
            return False
        return bool((self._frustum_normals @ pc >= -radius_m).all())

    # ------------------------------------------------------------------ rendering
    def render_view(
        self,
        uav_position_w_m: FloatArray,
        w_R_b: FloatArray,
        yaw_rad: float,
        gimbal: GimbalAngles,
        truck: TruckState | None,
        **kwargs: object,
    ) -> np.ndarray:
        """Render from a UAV pose and gimbal angles (composes :func:`camera_pose_w`).

        Args:
            uav_position_w_m: (3,) body origin, ENU metres.
            w_R_b: (3, 3) body attitude.
            yaw_rad: Body yaw (heading frame), radians.
            gimbal: Camera angles relative to the heading frame.
            truck: Truck truth state or None.
            **kwargs: Passed to :meth:`render` (``blur_px``, ``effects``).

        Returns:
            (height, width) uint8 image; the UAV's own shadow is included.
        """
        w_R_c, w_t_c = camera_pose_w(uav_position_w_m, w_R_b, yaw_rad, gimbal,
                                     np.asarray(self.config.camera.b_t_c_m, dtype=np.float64))
        return self.render(w_R_c, w_t_c, truck, uav_position_w_m=uav_position_w_m,
                           uav_yaw_rad=yaw_rad, **kwargs)  # type: ignore[arg-type]

    def deck_outer_ellipse_px(
        self, w_R_c: FloatArray, w_t_c_m: FloatArray, truck: TruckState
    ) -> tuple[FloatArray, FloatArray, float] | None:
        """Image ellipse of the deck's outer black circle (the dataset's label), exact.

        Returns:
            ``(center_px (2,), axes_px (2,) full lengths, angle_deg)`` in OpenCV RotatedRect
            convention, in :mod:`deckland.camera` pixel coordinates (pixel centres at
            ``i + 0.5``; subtract 0.5 for ``cv2.ellipse``'s integer-centre convention), or None
            if part of the circle is behind the camera.
        """
        cfg = self.config.truck
        a = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
        rad = cfg.deck.circle_outer_radius_m
        pts_t = np.column_stack([cfg.deck_center_x_m + rad * np.cos(a), rad * np.sin(a),
                                 np.full(a.shape, cfg.deck.height_m)])
        pc = (truck.to_world(pts_t) - np.asarray(w_t_c_m, float)) @ np.asarray(w_R_c, float)
        if np.any(pc[:, 2] <= raster.NEAR_M):
            return None
        uv = self.project_w(truck.to_world(pts_t), np.asarray(w_R_c, float).T,
                            np.asarray(w_t_c_m, float))
        # the projection of a circle is an ellipse: fit exact points (cv2's RotatedRect
        # convention, as the dataset labels), centred for float32 precision
        m = uv.mean(axis=0)
        (cx, cy), (ax, ay), ang = cv2.fitEllipse((uv - m).astype(np.float32))
        return np.array([cx + m[0], cy + m[1]]), np.array([ax, ay]), float(ang)

    def render(
        self,
        w_R_c: FloatArray,
        w_t_c_m: FloatArray,
        truck: TruckState | None,
        *,
        uav_position_w_m: FloatArray | None = None,
        uav_yaw_rad: float = 0.0,
        blur_px: tuple[float, float] = (0.0, 0.0),
        effects: bool = True,
    ) -> np.ndarray:
        """Render one grayscale frame.

        Args:
            w_R_c: (3, 3) optical-frame orientation in ENU.
            w_t_c_m: (3,) optical centre in ENU, metres.
            truck: Truck truth state (None: no truck in the scene).
            uav_position_w_m: (3,) UAV body position for its shadow (None: no UAV shadow).
            uav_yaw_rad: UAV yaw for the shadow's orientation.
            blur_px: Image motion during the exposure, pixels (see :meth:`motion_blur_px`).
            effects: False renders the clean image: no noise, vignetting, blur, glare or
                exposure variation (geometry tests).

        Returns:
            (height, width) uint8 image (a new array).
        """
        return self.draw(self.prepare(w_R_c, w_t_c_m, truck, uav_position_w_m=uav_position_w_m,
                                      uav_yaw_rad=uav_yaw_rad, blur_px=blur_px,
                                      effects=effects))

    def prepare(
        self,
        w_R_c: FloatArray,
        w_t_c_m: FloatArray,
        truck: TruckState | None,
        *,
        uav_position_w_m: FloatArray | None = None,
        uav_yaw_rad: float = 0.0,
        blur_px: tuple[float, float] = (0.0, 0.0),
        effects: bool = True,
    ) -> FrameJob:
        """The first half of :meth:`render`: check the pose and make the frame's random draws.

        Everything random about a frame (exposure variation, the noise pattern's offset) is
        drawn here, in the order :meth:`render` draws it, so that :meth:`draw` can make the
        pixels later, or never, without changing any other frame (see :class:`DeferredFrame`).
        Arguments as :meth:`render`; the arrays are copied.
        """
        R = np.array(w_R_c, dtype=np.float64)
        t = np.array(w_t_c_m, dtype=np.float64)
        if R.shape != (3, 3) or t.shape != (3,) or not math.isfinite(
                float(R.sum()) + float(t.sum())):  # (a NaN or inf anywhere makes the sum so)
            as_float_array(R, "w_R_c", (3, 3))  # raises with the precise message
            as_float_array(t, "w_t_c_m", (3,))
        im = self.config.imaging
        gain = IMAGE_GAIN * im.exposure
        if effects and im.exposure_variation_frac > 0:
            self._exposure_x = 0.97 * self._exposure_x + math.sqrt(1 - 0.97**2) * float(
                self._rng.standard_normal())
            gain *= 1.0 + im.exposure_variation_frac * self._exposure_x
        noise: tuple[int, int] | None = None
        if effects and im.noise_sigma > 0:
            oy, ox = self._rng.integers(0, self._noise_pad, size=2)
            noise = (int(oy), int(ox))
        uav_p = None if uav_position_w_m is None else np.array(uav_position_w_m, np.float64)
        order = None
        if truck is not None and self._sphere_visible(
                self._truck_sphere_centre(truck), self._truck_radius, R.T, t):
            order = self.truck_painter.paint_order(truck, t)
        return FrameJob(R, t, truck, uav_p, float(uav_yaw_rad),
                        (float(blur_px[0]), float(blur_px[1])), bool(effects), gain, noise,
                        order)

    def draw(self, job: FrameJob) -> np.ndarray:
        """The second half of :meth:`render`: the pixels of a prepared frame (a new array)."""
        R, t, truck = job.w_R_c, job.w_t_c_m, job.truck
        uav_position_w_m, uav_yaw_rad = job.uav_position_w_m, job.uav_yaw_rad
        blur_px, effects = job.blur_px, job.effects
        c_R_w = R.T
        w, h = self.width_px, self.height_px
        im = self.config.imaging
        alb, light = self._albedo, self._light
        # ground plane z = 0: texture index -> ground (x, y) -> pixel -> dst index
        order = job.paint_order
        if order is None:  # not in view (decided in prepare)
            truck = None
        # the deck's top, where it hides everything below it (None: it hides nothing)
        cover = None if truck is None else self._deck_cover_px(truck, c_R_w, t)
        self._deck_mask_box = None  # the deck's anti-aliased mask, drawn when first needed
        H = raster.T_HALF @ self.canvas.plane_homography(c_R_w, t, np.eye(3), np.zeros(3))
        self._warp_ground(H @ self._A_ground, cover)
        light.fill(self._ground_light)
        # sky: pixels whose ray does not descend
        self._fill_sky(R, t)
        # shadows on the ground (skip what cannot be in view)
        if truck is not None:
            self.shadows.truck_shadows(truck, c_R_w, t, cover)
        deck_plane = truck is not None and self.shadows.uav_shadow_on_deck(uav_position_w_m,
                                                                              truck)
        if uav_position_w_m is not None and not deck_plane and uav_position_w_m[2] > 0.0:
            s_w = self.sun_w
            centre = np.asarray(uav_position_w_m, float) - (uav_position_w_m[2] / s_w[2]) * s_w
            if self._sphere_visible(centre, 0.8, c_R_w, t):
                self.shadows.uav_shadow(uav_position_w_m, uav_yaw_rad, 0.0, c_R_w, t, None)
        deck_quad: np.ndarray | None = None
        if truck is not None:
            deck_quad = self.truck_painter.draw(truck, c_R_w, t, order or [], cover)
            if uav_position_w_m is not None and deck_plane and deck_quad is not None:
                self.shadows.uav_shadow(uav_position_w_m, uav_yaw_rad,
                                        self.config.truck.deck.height_m, c_R_w, t, truck, cover)
        out = cv2.multiply(alb, light, scale=job.gain / 255.0)  # a new array, returned
        if not effects:
            return out
        if self.glare_active and truck is not None and deck_quad is not None:
            self._glare(truck, c_R_w, t, out, cover)
        if im.vignetting > 0:
            cv2.multiply(out, self._vignette, dst=out, scale=1.0 / 255.0)
        if im.motion_blur:
            bl = math.hypot(blur_px[0], blur_px[1])
            if bl >= 1.5:
                out = self._blur(out, blur_px)
        if job.noise_offset_px is not None:
            oy, ox = job.noise_offset_px
            cv2.add(out, self._noise_pos[oy:oy + h, ox:ox + w], dst=out)
            cv2.subtract(out, self._noise_neg[oy:oy + h, ox:ox + w], dst=out)
        return out

    def _deck_cover_px(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray
                       ) -> FloatArray | None:
        """The deck top's pixel quad (dst index coordinates) when it hides what is below it.

        From above the deck's plane, the deck plate is the truck's topmost box and drawn last
        (painter's order), so its top face overwrites every pixel inside its image (the deck
        texture's warp writes each pixel whose bilinear footprint lies on the texture); the
        ground, the ground shadows and the lower boxes need not be drawn there.

        Returns:
            (4, 2) convex quad, or None (camera at or below the deck's plane, or a corner
            behind the camera).
        """
        cfg = self.config.truck
        cam_t = truck.to_truck(w_t_c)
        if cam_t[2] <= cfg.deck.height_m + 1e-3:
            return None
        pc = (truck.to_world(self._deck_top_t) - w_t_c) @ c_R_w.T
        if not bool((pc[:, 2] >= raster.NEAR_M).all()):
            return None
        uvw = pc @ self.K.T
        quad: FloatArray = uvw[:, :2] / uvw[:, 2:3] - 0.5
        return quad

    def _warp_ground(self, M: FloatArray, cover: FloatArray | None) -> None:
        """Warp the ground albedo into ``self._albedo``, except where ``cover`` hides it.

        The image is cut into bands of rows; in each band the pixels whose centres lie inside
        the convex ``cover`` (by :data:`deckland.sim.raster.COVER_MARGIN_PX`) on every row of
        the band are skipped, the rest warped band by band (the same homography, translated to
        each piece).
        """
        w, h = self.width_px, self.height_px
        img, alb, mean = self.ground.image, self._albedo, self.ground.mean_value
        border = cv2.BORDER_WRAP if self.ground.wrap else cv2.BORDER_CONSTANT  # endless roads
        pieces = raster.uncovered_pieces(cover, w, h) if cover is not None else [(0, 0, w, h)]
        for x0, y0, x1, y1 in pieces:
            Mp = M if x0 == 0 and y0 == 0 else np.array(
                [[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ M
            cv2.warpPerspective(img, Mp, (x1 - x0, y1 - y0), dst=alb[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderMode=border, borderValue=mean)

    def _fill_sky(self, w_R_c: FloatArray, w_t_c: FloatArray) -> None:
        # d_z(u, v) = row 2 of (w_R_c @ K^-1) . (u, v, 1), with u = i + 0.5
        a, b, c = (w_R_c @ self.K_inv)[2]
        c = c + 0.5 * a + 0.5 * b  # in dst index coordinates
        w, h = self.width_px, self.height_px
        corners = np.array([[-1.0, -1.0], [w + 1.0, -1.0], [w + 1.0, h + 1.0], [-1.0, h + 1.0]])

        def f(p: FloatArray) -> float:
            return float(a * p[0] + b * p[1] + c)

        vals = [f(p) for p in corners]
        if all(v < 0 for v in vals):
            return
        poly: list[FloatArray] = []
        for i in range(4):
            p, q = corners[i], corners[(i + 1) % 4]
            fp, fq = vals[i], vals[(i + 1) % 4]
            if fp >= 0:
                poly.append(p)
            if (fp >= 0) != (fq >= 0):
                s = fp / (fp - fq)
                poly.append(p + s * (q - p))
        if len(poly) < 3:
            return
        fx = raster.fixed([np.array(poly)])
        if fx:
            cv2.fillPoly(self._albedo, fx, _SKY_VALUE, cv2.LINE_AA, raster.SHIFT)
            cv2.fillPoly(self._light, fx, 255, cv2.LINE_AA, raster.SHIFT)

    def _deck_mask(self, cover: FloatArray) -> tuple[np.ndarray, int, int, int, int]:
        """The deck top's anti-aliased coverage (255 inside) over its bounding box, once a frame.

        Returns:
            ``(mask, x0, y0, x1, y1)``: ``mask`` is the (H, W) buffer, valid (and zero outside
            the deck) on ``[y0:y1, x0:x1]``, an empty box if the deck is not in the image.
        """
        box = self._deck_mask_box
        if box is None:
            w, h = self.width_px, self.height_px
            lo, hi = cover.min(axis=0), cover.max(axis=0)
            x0, y0 = max(0, math.floor(lo[0]) - 2), max(0, math.floor(lo[1]) - 2)
            x1, y1 = min(w, math.ceil(hi[0]) + 3), min(h, math.ceil(hi[1]) + 3)
            x1, y1 = max(x0, x1), max(y0, y1)
            roi = self._mask[y0:y1, x0:x1]
            roi.fill(0)
            if x1 > x0 and y1 > y0:
                raster.fill(roi, [cover - np.array([x0, y0])], 255)
            box = self._deck_mask_box = (x0, y0, x1, y1)
        return (self._mask, *box)

    def _glare(self, truck: TruckState, c_R_w: FloatArray, w_t_c: FloatArray,
               out: np.ndarray, cover: FloatArray | None = None) -> None:
        """Specular sun reflection on the deck (Gaussian spot, saturating).

        ``cover``: the deck top's pixel quad if known (see :meth:`_deck_cover_px`).
        """
        cfg = self.config.truck
        hgt = cfg.deck.height_m
        s = self.sun_w
        if w_t_c[2] <= hgt:
            return
        tpar = (w_t_c[2] - hgt) / s[2]
        p = np.array([w_t_c[0] + tpar * s[0], w_t_c[1] + tpar * s[1], hgt])
        pt = truck.to_truck(p)
        rad = self.config.imaging.glare_radius_m
        if not cfg.deck.contains_d(pt[0] - cfg.deck_center_x_m, pt[1], -2.0 * rad):
            return
        pc = c_R_w @ (p - w_t_c)
        if pc[2] < raster.NEAR_M:
            return
        uv = self.K @ pc
        u, v = uv[0] / uv[2] - 0.5, uv[1] / uv[2] - 0.5
        sig = max(1.0, rad * self.camera.fx_px / pc[2])
        r = int(3 * sig) + 1
        w, h = self.width_px, self.height_px
        x0, x1 = max(0, int(u) - r), min(w, int(u) + r + 1)
        y0, y1 = max(0, int(v) - r), min(h, int(v) + r + 1)
        if x1 <= x0 or y1 <= y0:
            return
        # Gaussian spot: the precomputed template (3 sigma wide) resized and placed
        size = 2 * r + 1
        spot = self._glare_spots.get(size)
        if spot is None:  # the resized template, memoised per size (a pure function of it)
            spot = cv2.resize(self._glare_template, (size, size), interpolation=cv2.INTER_LINEAR)
            if len(self._glare_spots) >= 8:
                self._glare_spots.pop(next(iter(self._glare_spots)))
            self._glare_spots[size] = spot
        sx0, sy0 = x0 - (int(u) - r), y0 - (int(v) - r)
        if cover is not None:
            box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64) - 0.5
            if bool(raster.inside_convex(cover, box, raster.COVER_MARGIN_PX).all()):
                roi = out[y0:y1, x0:x1]  # the spot's square lies on the deck: no mask needed
                cv2.add(roi, spot[sy0:sy0 + (y1 - y0), sx0:sx0 + (x1 - x0)], dst=roi)
                return
            poly = cover
        else:
            wall = cfg.deck.corners_d_m() + np.array([cfg.deck_center_x_m, 0.0, hgt])
            clipped = self.canvas.poly_px(truck.to_world(wall), c_R_w, w_t_c)
            if clipped is None:
                return
            poly = clipped
            self._deck_mask_box = None  # (a polygon clipped by the near plane: not cached)
        # only on the deck: its coverage as a mask (zero outside its bounding box)
        mask, mx0, my0, mx1, my1 = self._deck_mask(poly)
        if cover is None:
            self._deck_mask_box = None
        ox0, oy0 = x0, y0
        x0, y0, x1, y1 = max(x0, mx0), max(y0, my0), min(x1, mx1), min(y1, my1)
        if x1 <= x0 or y1 <= y0:
            return
        sx0, sy0 = sx0 + x0 - ox0, sy0 + y0 - oy0
        blob = spot[sy0:sy0 + (y1 - y0), sx0:sx0 + (x1 - x0)]
        roi = out[y0:y1, x0:x1]
        add = cv2.multiply(blob, mask[y0:y1, x0:x1], scale=1.0 / 255.0)
        cv2.add(roi, add, dst=roi)

    def _blur(self, img: np.ndarray, blur_px: tuple[float, float]) -> np.ndarray:
        du, dv = blur_px
        ln = math.hypot(du, dv)
        k = int(min(31.0, math.ceil(ln))) | 1
        kern = np.zeros((k, k), np.float32)
        c = k // 2
        ex, ey = du / ln, dv / ln
        n = max(2, math.ceil(min(ln, 31.0) * 2))
        for i in range(n):
            f = (i / (n - 1) - 0.5) * min(ln, 31.0)
            x, y = c + f * ex, c + f * ey
            ix, iy = round(x), round(y)
            if 0 <= ix < k and 0 <= iy < k:
                kern[iy, ix] += 1.0
        kern /= kern.sum()
        return np.asarray(cv2.filter2D(img, -1, kern, borderType=cv2.BORDER_REPLICATE))
