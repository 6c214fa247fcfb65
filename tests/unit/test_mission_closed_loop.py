"""Whole mission on a kinematic world (pure geometry, no renderer, no simulator).

A truck drives along the road under the hover point; the UAV follows its velocity commands with
a first-order lag, the gimbal follows its pitch command with a rate limit, the lasers see the
truck's top, and a geometric "tracker" projects the deck's circle exactly. This validates the
sign conventions of the whole chain (heading frame, gimbal angles, c_R_b, feed-forward,
estimator) before the simulator exists.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deckland.camera import PinholeCamera
from deckland.control.deck_geometry import camera_pose_world, project_circle
from deckland.frames import rot_z
from deckland.messages import (
    CameraFrame,
    DeckDetection,
    GimbalAngles,
    Observation,
    Odometry,
)
from deckland.mission.config import MissionConfig, SwitchMode
from deckland.mission.controller import MissionController, MissionState
from deckland.vision.features import Ellipse, ellipse_features_px

CAM = PinholeCamera.from_diagonal_fov()
B_T_C_M = np.array([0.10, 0.0, -0.12])
LIDAR_Z_B_M = -0.10
LEG_DEPTH_M = 0.25
LIDAR_MIN_RANGE_M = 0.2
DT_S = 1.0 / 30.0


@dataclasses.dataclass
class KinematicWorld:
    truck_speed_mps: float = 15.0 / 3.6
    truck_x0_m: float = -25.0
    truck_y_m: float = 0.0
    deck_height_m: float = 1.5
    deck_offset_x_m: float = -0.4  # deck centre behind the truck's centre
    truck_length_m: float = 3.6
    truck_width_m: float = 1.5
    circle_diameter_m: float = 1.0
    velocity_tau_s: float = 0.3
    gimbal_rate_radps: float = math.radians(120.0)
    t_s: float = 0.0
    landed: bool = False

    def __post_init__(self) -> None:
        self.p_w_m = np.array([3.0, -2.0, 6.0])
        self.v_w_mps = np.zeros(3)
        self.yaw_rad = 0.3
        self.gimbal_pitch_rad = math.pi / 2.0
        self.touchdown_rel_m: np.ndarray | None = None

    def truck_center_w(self) -> np.ndarray:
        return np.array([self.truck_x0_m + self.truck_speed_mps * self.t_s, self.truck_y_m])

    def deck_center_w(self) -> np.ndarray:
        c = self.truck_center_w()
        return np.array([c[0] + self.deck_offset_x_m, c[1], self.deck_height_m])

    def surface_z(self, x: float, y: float) -> float:
        c = self.truck_center_w()
        inside = (
            abs(x - c[0]) <= self.truck_length_m / 2 and abs(y - c[1]) <= self.truck_width_m / 2
        )
        return self.deck_height_m if inside else 0.0

    def laser_ranges(self) -> np.ndarray:
        """Down, left, right (30 deg about the body x axis) ranges to the truck top or road."""
        z_l = self.p_w_m[2] + LIDAR_Z_B_M
        out = []
        for tilt in (0.0, math.radians(30.0), -math.radians(30.0)):
            d = rot_z(self.yaw_rad) @ np.array([0.0, math.sin(tilt), -math.cos(tilt)])
            r = math.nan
            for surf in (self.deck_height_m, 0.0):
                s = (z_l - surf) / -d[2]
                if s <= 0.0:
                    continue
                hit = self.p_w_m[:2] + s * d[:2]
                if self.surface_z(hit[0], hit[1]) >= surf:
                    r = s
                    break
            out.append(r if r >= LIDAR_MIN_RANGE_M else math.nan)
        return np.array(out)

    def observe(self) -> tuple[Odometry, np.ndarray]:
        odom = Odometry(
            t_s=self.t_s,
            position_w_m=self.p_w_m.copy(),
            velocity_w_mps=self.v_w_mps.copy(),
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=self.yaw_rad,
        )
        return odom, self.laser_ranges()

    def detect(self) -> DeckDetection | None:
        g = GimbalAngles(0.0, self.gimbal_pitch_rad, 0.0)
        pose = camera_pose_world(self.p_w_m, 0.0, 0.0, self.yaw_rad, g, B_T_C_M)
        ell = project_circle(CAM, pose, self.deck_center_w(), self.circle_diameter_m)
        if ell is None:
            return None
        cx, cy = ell.center_px
        if not (0 <= cx <= CAM.width_px and 0 <= cy <= CAM.height_px):
            return None
        if max(ell.axes_px) > 1.5 * CAM.width_px or min(ell.axes_px) < 8.0:  # too big or small
            return None
        e = Ellipse((float(cx), float(cy)), (float(ell.axes_px[0]), float(ell.axes_px[1])),
                    float(ell.angle_deg))
        return DeckDetection(
            t_s=self.t_s,
            center_px=np.array([cx, cy]),
            axes_px=np.array(ell.axes_px),
            angle_deg=float(ell.angle_deg),
            confidence=0.9,
            features_px=ellipse_features_px(e),
            gimbal=g,
        )

    def step(self, vx: float, vy: float, vz: float, wz: float, pitch_cmd: float,
             motors_off: bool) -> None:
        if self.landed:
            self.t_s += DT_S
            self.p_w_m[:2] = self.deck_center_w()[:2] + self.touchdown_rel_m[:2]
            return
        cmd_w = rot_z(self.yaw_rad) @ np.array([vx, vy, vz])
        if motors_off:
            cmd_w = np.array([self.v_w_mps[0], self.v_w_mps[1], -4.0])
        self.v_w_mps += (cmd_w - self.v_w_mps) * min(1.0, DT_S / self.velocity_tau_s)
        self.p_w_m += self.v_w_mps * DT_S
        self.yaw_rad += wz * DT_S
        dp = pitch_cmd - self.gimbal_pitch_rad
        lim = self.gimbal_rate_radps * DT_S
        self.gimbal_pitch_rad += min(max(dp, -lim), lim)
        self.t_s += DT_S
        feet_z = self.p_w_m[2] - LEG_DEPTH_M
        surf = self.surface_z(self.p_w_m[0], self.p_w_m[1])
        if feet_z <= surf:
            self.p_w_m[2] = surf + LEG_DEPTH_M
            if surf > 0.0:
                self.landed = True
                self.touchdown_rel_m = self.p_w_m - self.deck_center_w()
                self.touchdown_rel_speed_mps = float(np.linalg.norm(
                    self.v_w_mps[:2] - np.array([self.truck_speed_mps, 0.0])))
                self.v_w_mps = np.array([self.truck_speed_mps, 0.0, 0.0])
            else:
                self.v_w_mps[2] = max(self.v_w_mps[2], 0.0)


@dataclasses.dataclass
class NoisyWorld(KinematicWorld):
    """The kinematic world with the simulator's sensor imperfections (configs/mbzirc2017.toml).

    Camera latency 50 ms, 0.5 px ellipse noise, odometry with a 1 m GPS offset, 0.1 m position
    noise, 0.05 m/s velocity noise and a 2 deg compass bias, lasers with 5 cm noise, 2 %
    dropouts and 0.5 % spurious returns, one control tick of command latency, 0.4 s velocity
    loop.
    """

    seed: int = 0
    velocity_tau_s: float = 0.4

    def __post_init__(self) -> None:
        super().__post_init__()
        self.rng = np.random.default_rng(self.seed)
        self.gps_offset = np.array([*self.rng.normal(0.0, 1.0, 2), self.rng.normal(0.0, 0.3)])
        self.yaw_bias = math.radians(self.rng.normal(0.0, 2.0))
        self.past: list[tuple[float, np.ndarray, float, float, float]] = []
        self.pending = np.zeros(4)
        self.pending_pitch = math.pi / 2
        self.pending_off = False

    def observe(self) -> tuple[Odometry, np.ndarray]:
        odom = Odometry(
            t_s=self.t_s,
            position_w_m=self.p_w_m + self.gps_offset + self.rng.normal(0.0, 0.1, 3),
            velocity_w_mps=self.v_w_mps + self.rng.normal(0.0, 0.05, 3),
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=self.yaw_rad + self.yaw_bias,
        )
        r = self.laser_ranges() + self.rng.normal(0.0, 0.05, 3)
        u = self.rng.random(3)
        r[u < 0.02] = math.nan
        spurious = (u >= 0.02) & (u < 0.025)
        r[spurious] = self.rng.uniform(0.2, 3.0, int(spurious.sum()))
        self.past.append((self.t_s, self.p_w_m.copy(), self.yaw_rad, self.gimbal_pitch_rad,
                          self.deck_center_w()[0]))
        return odom, r

    def exposure(self) -> tuple[float, float]:
        """Exposure time and gimbal pitch of the frame delivered now (50 ms old)."""
        t_exp = self.t_s - 0.05
        best = min(self.past, key=lambda e: abs(e[0] - t_exp)) if self.past else None
        if best is None:
            return self.t_s, self.gimbal_pitch_rad
        return best[0], best[3]

    def detect(self) -> DeckDetection | None:
        t_exp = self.t_s - 0.05
        if not self.past:
            return None
        t_e, p, yaw, pitch, _ = min(self.past, key=lambda e: abs(e[0] - t_exp))
        g = GimbalAngles(0.0, pitch, 0.0)
        pose = camera_pose_world(p, 0.0, 0.0, yaw, g, B_T_C_M)
        deck = np.array([self.truck_x0_m + self.truck_speed_mps * t_e + self.deck_offset_x_m,
                         self.truck_y_m, self.deck_height_m])
        ell = project_circle(CAM, pose, deck, self.circle_diameter_m)
        if ell is None:
            return None
        cx, cy = ell.center_px + self.rng.normal(0.0, 0.5, 2)
        if not (0 <= cx <= CAM.width_px and 0 <= cy <= CAM.height_px):
            return None
        axes = np.asarray(ell.axes_px) * (1.0 + self.rng.normal(0.0, 0.005, 2))
        if max(axes) > 1.5 * CAM.width_px or min(axes) < 8.0:
            return None
        e = Ellipse((float(cx), float(cy)), (float(axes[0]), float(axes[1])),
                    float(ell.angle_deg))
        return DeckDetection(t_e, np.array([cx, cy]), axes, float(ell.angle_deg), 0.9,
                             ellipse_features_px(e), g)

    def step(self, vx: float, vy: float, vz: float, wz: float, pitch_cmd: float,
             motors_off: bool) -> None:
        # one tick of command latency
        cmd, pitch, off = self.pending, self.pending_pitch, self.pending_off
        self.pending, self.pending_pitch, self.pending_off = (
            np.array([vx, vy, vz, wz]), pitch_cmd, motors_off)
        super().step(cmd[0], cmd[1], cmd[2], cmd[3], pitch, off)


class GeometricTracker:
    def __init__(self, world: KinematicWorld) -> None:
        self.world = world
        self.resets = 0

    def update(self, image: np.ndarray, t_s: float) -> DeckDetection | None:
        return self.world.detect()

    def reset(self) -> None:
        self.resets += 1


def run_mission(config: MissionConfig, world: KinematicWorld, t_max_s: float = 60.0):
    tracker = GeometricTracker(world)
    mc = MissionController(config, CAM, B_T_C_M, tracker)
    states: list[MissionState] = []
    cmds = []
    image = np.zeros((2, 2), dtype=np.uint8)
    while world.t_s < t_max_s:
        odom, ranges = world.observe()
        t_exp, pitch_exp = (world.exposure() if isinstance(world, NoisyWorld)
                            else (world.t_s, world.gimbal_pitch_rad))
        image = np.full((2, 2), (int(image[0, 0]) + 1) % 251, dtype=np.uint8)  # a new picture
        frame = CameraFrame(image, t_exp, GimbalAngles(0.0, pitch_exp, 0.0))
        obs = Observation(world.t_s, odom, ranges, world.t_s, frame,
                          GimbalAngles(0.0, world.gimbal_pitch_rad, 0.0))
        state, v, g = mc.update(obs)
        states.append(state)
        cmds.append((v, g))
        world.step(v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps, g.pitch_rad, v.motors_off)
        if state is MissionState.LANDED and world.landed:
            break
    return mc, states, cmds


@pytest.mark.parametrize("mode", [SwitchMode.VISION, SwitchMode.TIME])
def test_mission_lands_on_moving_truck(mode: SwitchMode) -> None:
    config = MissionConfig(switch_mode=mode)
    world = KinematicWorld()
    mc, states, cmds = run_mission(config, world)
    assert world.landed, f"did not land; states visited {sorted({s.name for s in states})}"
    assert states[-1] is MissionState.LANDED
    seen = [s for i, s in enumerate(states) if i == 0 or states[i - 1] is not s]
    assert seen[:4] == [MissionState.GOTO_HOVER, MissionState.WAIT_FOR_VEHICLE,
                        MissionState.CATCH_UP, MissionState.SERVO]
    assert MissionState.ABORT not in seen
    assert mc.tries == 1
    assert world.touchdown_rel_m is not None
    offset = float(np.hypot(*world.touchdown_rel_m[:2]))
    assert offset < 0.25
    assert world.touchdown_rel_speed_mps < 1.0
    assert mc.first_detection_t_s is not None
    # motors stop only once the feet are on the deck
    first_off = next(i for i, (v, _) in enumerate(cmds) if v.motors_off)
    assert states[first_off] is MissionState.LANDED
    limits = config.vehicle_limits()
    for v, g in cmds:
        a = v.as_array()
        assert np.all(np.isfinite(a))
        assert math.hypot(a[0], a[1]) <= limits.max_horizontal_speed_mps + 1e-9
        assert abs(a[2]) <= limits.max_vertical_speed_mps + 1e-9
        assert 0.0 <= g.pitch_rad <= math.pi / 2 + 1e-12


@pytest.mark.parametrize("seed", range(10))
def test_mission_lands_with_sensor_noise_and_latency(seed: int) -> None:
    config = MissionConfig()
    world = NoisyWorld(seed=seed)
    mc, states, _ = run_mission(config, world)
    assert world.landed, f"seed {seed}: states {sorted({s.name for s in states})}"
    assert world.touchdown_rel_m is not None
    assert float(np.hypot(*world.touchdown_rel_m[:2])) < 0.3
    assert world.touchdown_rel_speed_mps < 1.0
    assert mc.tries == 1
    # the compass bias was learnt during catch-up and servoing (a 3.5-4 s landing leaves the
    # estimator less steady flight than the 5 s one did: within 1.5 deg)
    assert abs(mc.heading_bias.bias_rad - world.yaw_bias) < math.radians(1.5)
    assert mc.first_detection_t_s is not None
    assert world.t_s - mc.first_detection_t_s < 6.5  # the paper: 5.8-6.5 s


def test_without_heading_bias_estimation_a_compass_bias_offsets_the_landing() -> None:
    # 3 deg compass bias: the feed-forward is rotated, the UAV drifts sideways (the reason for
    # control/heading.py); with the estimate it lands on the centre
    offsets = {}
    for on in (False, True):
        world = NoisyWorld(seed=4)
        world.yaw_bias = math.radians(3.0)
        world.gps_offset = np.zeros(3)
        run_mission(MissionConfig(estimate_heading_bias=on), world)
        assert world.landed and world.touchdown_rel_m is not None
        offsets[on] = float(np.hypot(*world.touchdown_rel_m[:2]))
    assert offsets[True] < 0.15
    # (the blind final's and touchdown's steering toward the predicted deck take part of the
    # drift out even without the estimate)
    assert offsets[False] > 1.5 * offsets[True]
