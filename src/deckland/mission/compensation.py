"""Latency compensation: detections propagated from their frame's exposure to the command's time.

The mission keeps a short history of its own odometry (bias-corrected yaw) and of the gimbal
angles each frame was exposed with. A detection, whenever it arrives, is then paired with the
gimbal angles *of its frame* and, for IBVS, its features are propagated to the tick's time
with the deck's estimated velocity and the UAV's own displacement since the exposure
(:func:`deckland.control.prediction.propagate_plane_features`), as ArduPilot's ``PLND_LAG``
and PX4's landing-target estimator propagate the target.

The same propagation points the gimbal: every tick, the newest detection's centre, in its own
(real) camera, is propagated to the tick and the gimbal set-point is that frame's pitch plus the
gain times the propagated row error (:attr:`deckland.mission.belief.Belief.detection_row_now`).
Without it, a detection 0.27 s old (0.2 s onboard compute + the camera's transport) points the
camera where the deck was; while the UAV closes on the deck from behind, the deck then runs off
the bottom of the frame at 2-3 m above it, the servo loses it high and the attempt aborts or
lands off-centre (outdoor family, 0.2 s, 100 trials: without compensation 93 landed, 19 of them
after a retry; with the servo features propagated alone 99 and 12; with the gimbal's pointing
propagated too 100, none after a retry).

The UAV's displacement over the lag is the integral of the odometry's *velocity*
(:meth:`LatencyCompensator.displacement_w`), not the difference of two position fixes: GPS
position noise is white at the sample rate (0.1 m per fix in the simulator), so a difference
over a 0.1-0.2 s lag has about 0.14 m of noise per axis, as much as the relative motion it is
meant to correct, while the integrated velocity (0.05 m/s noise) is off by millimetres.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections import deque

import numpy as np

from deckland._validate import FloatArray
from deckland.control.prediction import camera_displacement_w, propagate_plane_features
from deckland.messages import GimbalAngles

__all__ = ["LatencyCompensator"]

_LOG = logging.getLogger(__name__)

#: Largest lag that is propagated, s (older features are used as they are).
MAX_LAG_S = 1.0
#: How much history is kept, s.
HISTORY_S = 2.0
#: Frame times within this of each other are the same frame, s.
FRAME_MATCH_S = 1e-6


class LatencyCompensator:
    """History of the UAV's pose and the frames' gimbal angles; feature propagation.

    Args:
        b_t_c_m: (3,) camera optical centre in the body frame FLU, metres.
    """

    def __init__(self, b_t_c_m: FloatArray) -> None:
        self.b_t_c_m = np.asarray(b_t_c_m, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget the history."""
        self._odom_t: deque[float] = deque()
        self._odom_p: deque[FloatArray] = deque()
        self._odom_v: deque[FloatArray] = deque()
        self._odom_yaw: deque[float] = deque()
        self._frames: deque[tuple[float, GimbalAngles]] = deque()

    # --- recording --------------------------------------------------------------------------

    def record_odometry(self, t_s: float, position_w_m: FloatArray, velocity_w_mps: FloatArray,
                        yaw_rad: float) -> None:
        """Add one (valid) odometry sample; out-of-order or repeated samples are ignored."""
        if not math.isfinite(t_s) or (self._odom_t and t_s <= self._odom_t[-1]):
            return
        self._odom_t.append(t_s)
        self._odom_p.append(np.asarray(position_w_m, dtype=np.float64).copy())
        self._odom_v.append(np.asarray(velocity_w_mps, dtype=np.float64).copy())
        self._odom_yaw.append(float(yaw_rad))
        while self._odom_t and self._odom_t[0] < t_s - HISTORY_S:
            self._odom_t.popleft()
            self._odom_p.popleft()
            self._odom_v.popleft()
            self._odom_yaw.popleft()

    def record_frame(self, t_s: float, gimbal: GimbalAngles | None) -> None:
        """Remember the gimbal angles a frame was exposed with."""
        if gimbal is None or not math.isfinite(t_s):
            return
        if self._frames and t_s <= self._frames[-1][0]:
            return
        self._frames.append((t_s, gimbal))
        while self._frames and self._frames[0][0] < t_s - HISTORY_S:
            self._frames.popleft()

    # --- queries ----------------------------------------------------------------------------

    def gimbal_at(self, t_s: float) -> GimbalAngles | None:
        """The gimbal angles of the frame exposed at ``t_s`` (None if not remembered)."""
        for t, g in reversed(self._frames):
            if abs(t - t_s) <= FRAME_MATCH_S:
                return g
            if t < t_s:
                break
        return None

    def pose_at(self, t_s: float) -> tuple[FloatArray, float] | None:
        """``(position_w_m, yaw_rad)`` at ``t_s``: interpolated, or extrapolated by velocity.

        None without history or before it.
        """
        ts = self._odom_t
        if not ts or not math.isfinite(t_s) or t_s < ts[0] - 1e-9:
            return None
        i = bisect.bisect_right(ts, t_s)
        if i >= len(ts):  # after the newest sample: constant velocity
            dt = t_s - ts[-1]
            return self._odom_p[-1] + self._odom_v[-1] * dt, self._odom_yaw[-1]
        if i == 0:
            return self._odom_p[0].copy(), self._odom_yaw[0]
        t0, t1 = ts[i - 1], ts[i]
        a = (t_s - t0) / (t1 - t0)
        p = (1.0 - a) * self._odom_p[i - 1] + a * self._odom_p[i]
        dyaw = math.remainder(self._odom_yaw[i] - self._odom_yaw[i - 1], 2.0 * math.pi)
        return p, self._odom_yaw[i - 1] + a * dyaw

    def displacement_w(self, t0_s: float, t1_s: float) -> FloatArray | None:
        """(3,) UAV displacement from ``t0_s`` to ``t1_s``, ENU metres: the integrated velocity.

        Trapezoidal integral of the recorded velocities (linear between samples, held
        constant after the newest one). None without history, before it, or for
        non-finite or reversed times.
        """
        ts = self._odom_t
        if (not ts or not (math.isfinite(t0_s) and math.isfinite(t1_s)) or t1_s < t0_s
                or t0_s < ts[0] - 1e-9):
            return None
        vs = self._odom_v

        def vel(t: float, i: int) -> FloatArray:
            # velocity at t with ts[i - 1] <= t < ts[i] (i == len: after the newest sample)
            if i >= len(ts):
                return vs[-1]
            if i == 0:
                return vs[0]
            a = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
            v: FloatArray = (1.0 - a) * vs[i - 1] + a * vs[i]
            return v

        i0 = bisect.bisect_right(ts, t0_s)
        i1 = bisect.bisect_right(ts, t1_s)
        out = np.zeros(3)
        t_prev, v_prev = t0_s, vel(t0_s, i0)
        for j in range(i0, min(i1, len(ts))):  # the samples strictly inside (t0, t1]
            out += 0.5 * (ts[j] - t_prev) * (v_prev + vs[j])
            t_prev, v_prev = ts[j], vs[j]
        out += 0.5 * (t1_s - t_prev) * (v_prev + vel(t1_s, i1))
        return out

    def propagate(
        self,
        s: FloatArray,
        h_R_c: FloatArray,
        capture_t_s: float,
        now_t_s: float,
        deck_velocity_w_mps: FloatArray,
        height_above_deck_now_m: float,
    ) -> FloatArray:
        """Servo features of the frame exposed at ``capture_t_s``, as seen at ``now_t_s``.

        Args:
            s: (5, 2) normalized features in the camera ``h_R_c`` (fixed in the heading frame).
            h_R_c: (3, 3) that camera's orientation in the heading frame.
            capture_t_s: Exposure time of the detection's frame, s.
            now_t_s: The command's time, s.
            deck_velocity_w_mps: (2,) estimated deck velocity, ENU, m/s.
            height_above_deck_now_m: Body height above the deck now, metres.

        Returns:
            The propagated features; ``s`` itself when the lag is not positive, too long, or
            the geometry is not available (no history, unknown height, degenerate rays).
        """
        lag = now_t_s - capture_t_s
        if not (math.isfinite(lag) and 0.0 < lag <= MAX_LAG_S):
            return s
        then = self.pose_at(capture_t_s)
        now = self.pose_at(now_t_s)
        vd = np.asarray(deck_velocity_w_mps, dtype=np.float64).reshape(-1)[:2]
        if then is None or now is None or vd.shape != (2,) or not np.all(np.isfinite(vd)):
            return s
        if not math.isfinite(height_above_deck_now_m):
            return s
        body_disp = self.displacement_w(capture_t_s, now_t_s)
        if body_disp is None:
            return s
        d_cam = camera_displacement_w(body_disp, self.b_t_c_m, then[1], now[1])
        cam_height = height_above_deck_now_m - float(body_disp[2]) + float(self.b_t_c_m[2])
        if cam_height <= 0.05:
            return s
        rel = np.array([vd[0] * lag, vd[1] * lag, 0.0]) - d_cam
        try:
            out = propagate_plane_features(s, h_R_c, cam_height, rel, then[1], now[1])
        except ValueError:
            return s
        return out if np.all(np.isfinite(out)) else s
