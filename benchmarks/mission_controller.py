"""Per-tick cost of MissionController.update (the controller's share of a control period).

Runs the kinematic closed-loop mission of tests/unit/test_mission_closed_loop.py (noisy world,
geometric tracker) and times only ``MissionController.update``. Prints ticks/s overall and per
state. Run: ``.venv/bin/python benchmarks/mission_controller.py``.
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit"))

from test_mission_closed_loop import (
    B_T_C_M,
    CAM,
    GeometricTracker,
    NoisyWorld,
)

from deckland.messages import CameraFrame, GimbalAngles, Observation
from deckland.mission.config import MissionConfig
from deckland.mission.controller import MissionController, MissionState


def main() -> None:
    cv2.setNumThreads(1)
    per_state: dict[MissionState, list[float]] = defaultdict(list)
    k = 0
    for seed in range(5):
        world = NoisyWorld(seed=seed)
        mc = MissionController(MissionConfig(), CAM, B_T_C_M, GeometricTracker(world))
        while world.t_s < 40.0:
            odom, ranges = world.observe()
            t_exp, pitch = world.exposure()
            k += 1  # a new picture every frame (an identical one is a frozen camera)
            image = np.full((2, 2), k % 251, np.uint8)
            obs = Observation(world.t_s, odom, ranges, world.t_s,
                              CameraFrame(image, t_exp, GimbalAngles(0.0, pitch, 0.0)),
                              GimbalAngles(0.0, world.gimbal_pitch_rad, 0.0))
            state_before = mc.state
            t0 = time.perf_counter()
            state, v, g = mc.update(obs)
            per_state[state_before].append(time.perf_counter() - t0)
            world.step(v.vx_mps, v.vy_mps, v.vz_mps, v.yaw_rate_radps, g.pitch_rad, v.motors_off)
            if state is MissionState.LANDED and world.landed:
                break
    # the geometric tracker's projection is inside update(): subtract it
    world = NoisyWorld(seed=0)
    world.p_w_m = np.array([-2.0, 0.0, 5.0])
    world.observe()
    t0 = time.perf_counter()
    for _ in range(2000):
        world.detect()
    tracker_s = (time.perf_counter() - t0) / 2000
    all_s = [x for xs in per_state.values() for x in xs]
    print(f"ticks: {len(all_s)}; fake-tracker projection per call: {tracker_s * 1e6:.0f} us")
    mean_us, p99_us = np.mean(all_s) * 1e6, np.percentile(all_s, 99) * 1e6
    print(f"update() mean {mean_us:.0f} us, p99 {p99_us:.0f} us"
          f" -> {1.0 / np.mean(all_s):.0f} ticks/s (includes the fake tracker)")
    for st, xs in per_state.items():
        print(f"  {st.name:18s} n={len(xs):5d} mean {np.mean(xs) * 1e6:6.0f} us"
              f"  p99 {np.percentile(xs, 99) * 1e6:6.0f} us")


if __name__ == "__main__":
    main()
