"""Real-time factor of a 30 s hover mission with 30 Hz rendering (one core).

Run: .venv/bin/python benchmarks/sim_mission.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from deckland.messages import Command, Observation
from deckland.sim.config import SimConfig, load_sim_config
from deckland.sim.dynamics import Multirotor, Wind
from deckland.sim.runner import run_simulation
from deckland.sim.truck import Truck
from deckland.sim.world import Track, build_ground


class Hover:
    """Trivial controller: hold position, camera straight down, read every frame.

    The simulator draws a frame's pixels only when its image is read (``DeferredFrame``), so
    the image is read here to time the rendering.
    """

    def update(self, observation: Observation) -> Command:
        if observation.frame is not None:
            _ = observation.frame.image
        return Command()


def physics_only(cfg: SimConfig, duration_s: float) -> float:
    """Wall time of the plant alone (truck, wind, multirotor) for ``duration_s``."""
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(0))
    uav = Multirotor(cfg.multirotor)
    wind = Wind(cfg.wind, np.random.default_rng(1))
    dt = cfg.physics_dt_s
    t0 = time.perf_counter()
    for _ in range(round(duration_s * cfg.physics_hz)):
        truck.step(dt)
        w = wind.step(dt, 0.0)
        uav.step(dt, (1.0, 0.0, 0.0, 0.1), False, w)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = load_sim_config()
    t0 = time.perf_counter()
    build_ground(cfg.world)
    print(f"ground texture build (once per process/world, cached): "
          f"{time.perf_counter() - t0:.2f} s")
    rtf = []
    for seed in range(args.repeats):
        t0 = time.perf_counter()
        res = run_simulation(cfg, Hover(), seed, args.duration)
        wall = time.perf_counter() - t0
        rtf.append(args.duration / wall)
        print(f"seed {seed}: {wall:.2f} s wall for {args.duration:.0f} s simulated, "
              f"{res.frames_rendered} frames, {len(res.ticks)} control ticks, "
              f"{round(args.duration * cfg.physics_hz)} physics steps -> "
              f"{args.duration / wall:.1f}x real time")
    wall = physics_only(cfg, args.duration)
    print(f"plant only (truck + wind + multirotor), {round(args.duration * cfg.physics_hz)} "
          f"steps: {wall:.3f} s")
    print(f"median real-time factor: {statistics.median(rtf):.1f}x "
          f"(physics {cfg.physics_hz:.0f} Hz, control {cfg.control_hz:.0f} Hz, "
          f"camera {cfg.camera.rate_hz:.0f} Hz)")


if __name__ == "__main__":
    main()
