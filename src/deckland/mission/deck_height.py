"""Height above the deck: the down lidar's, the ring's apparent size's, the odometry's.

:class:`DeckHeightEstimator` is the belief's height estimator (split from
:class:`deckland.mission.belief.MissionBelief`, which composes it). Per tick:

* :meth:`DeckHeightEstimator.sense`, before the frame's detection: the down lidar's range of
  this tick (:func:`deckland.mission.odometry.down_height_m`: the body-fixed down laser
  corrected for the attitude) and whether it sees the deck (a return well above the road);
* :meth:`DeckHeightEstimator.exposure_body_z_w_m`, per detection: the body's ENU height at the
  exposure that back-projects it. Over the deck the lidar's (``lidar_backprojection``; the
  GPS height's error would scale every measured offset); off it, with ``ring_size_height``,
  the one the ring's known diameter gives (its apparent size and the camera's attitude,
  :func:`deckland.control.circle_pose.circle_center_from_ellipse`), whose difference from the
  odometry's is kept as the odometry height's error;
* :meth:`DeckHeightEstimator.update`, after it: the height above the deck (the lidar's over
  the deck; else the odometry's, corrected by the ring's measured error while that is at most
  ``feature_hold_s`` old) and the lidar's streaks: consecutive *new* readings at the landing
  height (consistent with the odometry's height) and beyond the abort range.

The belief tells :meth:`~DeckHeightEstimator.sense` when the down lidar's spot falls beyond
the deck's edge (the UAV tilted beside the deck: the body-fixed beam then reaches the cab's
roof or the chassis, 0.15-0.5 m below the deck, and reads that much too long). The range is
then no height above the deck: for up to ``lidar_hold_s`` the lidar's last height over it,
carried by the odometry's vertical velocity, stands in for it, for the height and for the
detections' back-projection; later, the odometry's height corrected by the lidar's bias over
the deck (the average difference of its consistent readings from the odometry's).

The detection's own sigma and consistency gates read :attr:`height_above_deck_m` before
:meth:`update`, i.e. the last tick's height.
"""

from __future__ import annotations

import math

import numpy as np

from deckland._validate import FloatArray
from deckland.camera import PinholeCamera
from deckland.control.circle_pose import circle_center_from_ellipse
from deckland.control.deck_geometry import camera_pose_world, ellipse_leaves_frame, lidar_body_z_w_m
from deckland.messages import DeckDetection, GimbalAngles, Odometry
from deckland.mission.config import MissionConfig
from deckland.mission.odometry import down_height_m

__all__ = ["DeckHeightEstimator"]

#: Weight of a new consistent reading in the lidar's bias average (30 Hz: about 0.3 s).
_BIAS_GAIN = 0.1


class DeckHeightEstimator:
    """The height above the deck and the down lidar's streaks (module docstring).

    Args:
        config: Mission parameters.
        camera: The camera's intrinsics (the ring's back-projection).
        b_t_c_m: (3,) camera optical centre in the body frame FLU, metres.
    """

    def __init__(self, config: MissionConfig, camera: PinholeCamera, b_t_c_m: FloatArray
                 ) -> None:
        self.config = config
        self.camera = camera
        self.b_t_c_m = b_t_c_m
        self.reset()

    def reset(self) -> None:
        """Forget the readings, the streaks and the ring's height error."""
        self._odom: Odometry | None = None
        self.laser_t_s = math.nan
        self.down_m = math.nan
        self.height_above_deck_m = math.nan
        # the height is the odometry's alone: the lidar's spot off the deck for longer than
        # lidar_hold_s (the GPS height, however corrected, errs by a few tenths of a metre)
        self.height_from_odometry = False
        self.landing_streak = 0
        self.far_streak = 0
        self._lidar_t_s: float | None = None
        self.spot_off_deck = False
        # the odometry height's error over the deck, as the lidar measures it (lidar body z
        # minus the odometry's, an average of the consistent readings), m; None: not yet
        self._lidar_bias_m: float | None = None
        self._bias_t_s = math.nan
        # the down lidar's last height over the deck, carried by the odometry's vertical
        # velocity while its spot is off the deck (m, odometry time s, mission clock s)
        self._held: tuple[float, float, float] | None = None
        # off the deck, the odometry height's error the ring's size measured (m, mission clock)
        self._ring_height: tuple[float, float] | None = None

    def sense(self, ranges: FloatArray, odom: Odometry | None, laser_t_s: float,
              spot_off_deck: bool = False) -> None:
        """This tick's lidar: the down range (m, NaN: none) and its time stamp (s, NaN: none).

        ``spot_off_deck``: the belief places the down lidar's spot beyond the deck's edge (the
        UAV tilted beside it: the range reaches the truck's lower parts or the road).
        """
        self._odom = odom
        self.laser_t_s = laser_t_s
        self.down_m = down_height_m(ranges, odom)
        self.spot_off_deck = bool(spot_off_deck)

    @property
    def lidar_over_deck(self) -> bool:
        """Whether the down lidar sees something well above the road (the deck)."""
        down_m, odom, cfg = self.down_m, self._odom, self.config
        if not math.isfinite(down_m) or self.spot_off_deck:
            return False
        if odom is None:
            return down_m < cfg.hover_height_m - cfg.ground_height_w_m - cfg.trigger_drop_m
        above_ground = float(odom.position_w_m[2]) - cfg.ground_height_w_m
        return down_m < above_ground - 0.5 * cfg.deck_height_m

    def exposure_body_z_w_m(
        self, det: DeckDetection, camera_gimbal: GimbalAngles, odom: Odometry,
        p_exp: FloatArray, yaw_rad: float, clock_s: float,
    ) -> float:
        """The body's ENU z at the exposure to back-project ``det`` from, metres.

        Args:
            det: The detection (camera pixels).
            camera_gimbal: The optical axis's angles of its frame (mount offset included).
            odom: This tick's odometry.
            p_exp: (3,) the body's position at the exposure (odometry), ENU metres.
            yaw_rad: Its yaw then.
            clock_s: Mission clock (stamps the ring's height error).

        Returns:
            The lidar's (over the deck) or the ring's (off it) height when enabled and within
            ``lidar_height_tolerance_m`` of the odometry's; else the odometry's ``p_exp[2]``.
        """
        cfg = self.config
        z_odom = float(p_exp[2])
        held = self._held_height_m(clock_s)
        if math.isfinite(held):  # the lidar's spot off the deck: its last height, carried
            return cfg.deck_plane_z_w_m + held - cfg.laser_mount_z_m
        if self.spot_off_deck and self._lidar_bias_m is not None:  # ... later: the odometry's,
            return z_odom + self._lidar_bias_m  # corrected by the lidar's bias over the deck
        over = self.lidar_over_deck
        z_out = z_odom
        if cfg.ring_size_height and not over:
            z = self._ring_body_z_w_m(det, camera_gimbal, odom, p_exp, yaw_rad)
            if math.isfinite(z):
                # kept as the odometry height's error, which drifts slowly (the UAV may not)
                self._ring_height = (z - z_odom, clock_s)
                z_out = z
        if cfg.lidar_backprojection and over:
            # over the deck, the lidar's height, not the GPS's, scales the measured offset
            z = lidar_body_z_w_m(cfg.deck_plane_z_w_m, self.down_m, cfg.laser_mount_z_m,
                                 float(odom.velocity_w_mps[2]),
                                 min(max(float(det.t_s) - self.laser_t_s, -0.2), 0.2))
            if math.isfinite(z) and self._consistent_body_z(z, z_odom):
                z_out = z
        return z_out

    def _consistent_body_z(self, z_m: float, z_odom_m: float) -> bool:
        """Whether a body z the lidar gives agrees with the odometry's (corrected).

        Within ``lidar_height_tolerance_m`` of the odometry's once corrected by the lidar's
        measured bias over the deck: the GPS height drifts by tenths of a metre within a
        landing, and uncorrected, a drift past the tolerance would reject every true reading
        and hand the back-projection to the drifted height.
        """
        bias = self._lidar_bias_m or 0.0
        return abs(z_m - (z_odom_m + bias)) <= self.config.lidar_height_tolerance_m

    def _lidar_body_z_m(self) -> float:
        """The body's ENU z this tick's down range gives over the deck, metres (NaN: none)."""
        cfg = self.config
        return lidar_body_z_w_m(cfg.deck_plane_z_w_m, self.down_m, cfg.laser_mount_z_m, 0.0, 0.0)

    def _ring_body_z_w_m(
        self, det: DeckDetection, camera_gimbal: GimbalAngles, odom: Odometry,
        p_exp: FloatArray, yaw_rad: float,
    ) -> float:
        """The body's ENU z at the exposure from the ring's apparent size; NaN if not usable.

        The ring's outer diameter is known: its image and the camera's attitude give the
        ring's centre relative to the camera, height included, whatever the GPS height. Not
        for a ring cut by the frame's border and not continued from its arc (its fitted size
        is not the ring's), nor farther than ``lidar_height_tolerance_m`` from the odometry's
        height (a wrong fit).
        """
        cfg = self.config
        if not det.arc_fit and ellipse_leaves_frame(
            det.center_px, det.axes_px, det.angle_deg, self.camera.width_px,
            self.camera.height_px,
        ):
            return math.nan
        try:
            pose = camera_pose_world(p_exp, odom.roll_rad, odom.pitch_rad, yaw_rad,
                                     camera_gimbal, self.b_t_c_m)
            rel = circle_center_from_ellipse(
                self.camera, pose.w_R_c, det.center_px, det.axes_px, det.angle_deg,
                0.5 * cfg.deck_circle_diameter_m,
            )
        except ValueError:
            return math.nan
        if rel is None or not np.all(np.isfinite(rel)) or rel[2] >= 0.0:
            return math.nan
        # the body sits where the camera sits above the ring, plus the camera's offset
        z = cfg.deck_plane_z_w_m + float(p_exp[2]) - float(pose.w_t_c_m[2] + rel[2])
        if not self._consistent_body_z(z, float(p_exp[2])):
            return math.nan
        return z

    def update(self, odom: Odometry | None, clock_s: float) -> None:
        """After this tick's detection: the height above the deck and the lidar's streaks."""
        self._odom = odom
        self.height_above_deck_m = self._height_above_deck_m(odom, clock_s)
        self.height_from_odometry = (self.spot_off_deck
                                     and not math.isfinite(self._held_height_m(clock_s)))
        self._update_lidar_streaks(odom)

    def _height_above_deck_m(self, odom: Odometry | None, clock_s: float) -> float:
        """Height above the deck, m: the lidar's, else the ring's, else the odometry's.

        While the lidar's spot is off the deck, its last height over the deck, carried.
        """
        if self.lidar_over_deck:
            z_lidar = self._lidar_body_z_m()
            if odom is not None and self._consistent_body_z(z_lidar, float(odom.position_w_m[2])):
                # (a spurious short return the odometry contradicts is neither held nor
                # averaged into the bias)
                self._held = (self.down_m, float(odom.t_s), clock_s)
                if math.isfinite(self.laser_t_s) and self.laser_t_s != self._bias_t_s:
                    e = z_lidar - float(odom.position_w_m[2])
                    b = self._lidar_bias_m
                    self._lidar_bias_m = e if b is None else b + _BIAS_GAIN * (e - b)
                    self._bias_t_s = self.laser_t_s
            return self.down_m
        held = self._held
        if self.spot_off_deck and held is not None and odom is not None:
            dt = float(odom.t_s) - held[1]
            if 0.0 <= dt <= 0.5:
                self._held = (held[0] + float(odom.velocity_w_mps[2]) * dt, float(odom.t_s),
                              held[2])
        h = self._held_height_m(clock_s)
        if math.isfinite(h):
            return h
        if odom is None:
            return math.nan
        h = float(odom.position_w_m[2]) - self.config.deck_plane_z_w_m
        if self.spot_off_deck and self._lidar_bias_m is not None:
            # held longer than lidar_hold_s: the odometry's, corrected by the lidar's bias
            return h + self._lidar_bias_m + self.config.laser_mount_z_m
        ring = self._ring_height
        if ring is not None and clock_s - ring[1] <= self.config.feature_hold_s:
            return h + ring[0]
        return h

    def _held_height_m(self, clock_s: float) -> float:
        """The lidar's last height over the deck, carried, m (NaN: none).

        Only while its spot is off the deck and that height is at most ``lidar_hold_s`` old.
        """
        held = self._held
        if not self.spot_off_deck or held is None or not (
                clock_s - held[2] <= self.config.lidar_hold_s):
            return math.nan
        return held[0]

    def _update_lidar_streaks(self, odom: Odometry | None) -> None:
        """Count consecutive *new* down-lidar readings at landing height / beyond abort range.

        One spurious short return must not start TOUCHDOWN, so both need
        ``lidar_confirm_readings`` consecutive readings; dropouts (NaN) are neutral.
        """
        t_l = self.laser_t_s
        if not math.isfinite(t_l) or (self._lidar_t_s is not None and t_l == self._lidar_t_s):
            return
        self._lidar_t_s = t_l
        down_m = self.down_m
        if not math.isfinite(down_m):
            return
        cfg = self.config
        # a reading the odometry's height above the deck contradicts (a spike, a stuck laser)
        # does not count toward the landing height
        consistent = odom is None or self._consistent_body_z(self._lidar_body_z_m(),
                                                             float(odom.position_w_m[2]))
        if self.lidar_over_deck and down_m <= cfg.lidar_landing_height_m and consistent:
            self.landing_streak += 1
        else:
            self.landing_streak = 0
        self.far_streak = self.far_streak + 1 if down_m > cfg.touchdown_abort_range_m else 0
