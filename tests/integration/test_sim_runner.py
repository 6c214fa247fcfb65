"""Closed-loop runner: determinism, sensor timing, a passing truck, touchdown outcomes."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from deckland.messages import Command, GimbalCommand, Observation, VelocityCommand
from deckland.sim.config import SimConfig, load_sim_config
from deckland.sim.contact import ContactOutcome, CrashCause
from deckland.sim.knowledge import static_knowledge
from deckland.sim.runner import run_simulation
from deckland.sim.world import Track


class Recorder:
    """Hover (or descend) and remember what was observed."""

    def __init__(self, vz_mps: float = 0.0, pitch_rad: float = math.pi / 2) -> None:
        self.vz = vz_mps
        self.pitch = pitch_rad
        self.obs: list[Observation] = []

    def update(self, observation: Observation) -> Command:
        self.obs.append(observation)
        return Command(VelocityCommand(0.0, 0.0, self.vz), GimbalCommand(self.pitch))


def test_same_seed_same_dataframe_and_different_seed_differs() -> None:
    cfg = load_sim_config(wind__steady_speed_mps=3.0, wind__gust_sigma_mps=1.0)
    a = run_simulation(cfg, Recorder(), 7, 2.0).to_dataframe()
    b = run_simulation(cfg, Recorder(), 7, 2.0).to_dataframe()
    c = run_simulation(cfg, Recorder(), 8, 2.0).to_dataframe()
    pd.testing.assert_frame_equal(a, b)
    assert not a["odom_x_m"].equals(c["odom_x_m"])
    assert len(a) == round(2.0 * cfg.control_hz) + 1
    assert {"t_s", "uav_z_m", "truck_speed_mps", "laser_down_m", "cmd_vx_mps",
            "frame_arrived"} <= set(a.columns)


def test_sensor_rates_latencies_and_truth_separation() -> None:
    cfg = load_sim_config()
    rec = Recorder()
    res = run_simulation(cfg, rec, 1, 3.0)
    frames = [o.frame for o in rec.obs if o.frame is not None]
    # 30 Hz camera into a 30 Hz controller: one frame per tick after the latency
    assert len(frames) == pytest.approx(3.0 * cfg.camera.rate_hz, abs=2)
    lat = [o.t_s - o.frame.t_s for o in rec.obs if o.frame is not None]
    assert min(lat) >= cfg.camera.latency_s - 1e-9
    assert max(lat) < cfg.camera.latency_s + 1.0 / cfg.control_hz + 1e-9
    assert all(f.image.shape == (360, 640) and f.image.dtype == np.uint8 for f in frames)
    assert [f.seq for f in frames] == list(range(frames[0].seq, frames[0].seq + len(frames)))
    df = res.to_dataframe()
    # odometry is not truth: metre-level offset, but the same motion
    err = np.hypot(df["odom_x_m"] - df["uav_x_m"], df["odom_y_m"] - df["uav_y_m"])
    assert err.iloc[-1] > 0.01
    assert df["odom_valid"].iloc[-1]
    assert res.frames_rendered == round(3.0 * cfg.camera.rate_hz) + 1


def test_passing_truck_drops_the_down_laser_when_predicted() -> None:
    # UAV hovers 6 m above the road, 30 m ahead of the truck along the first straight
    tr = Track(18.0, 24.0)
    p, h = tr.point_at(12.0)
    cfg = load_sim_config(
        truck__start_s_m=0.0, truck__speed_variation_frac=0.0, truck__lateral_wander_m=0.0,
        lasers__dropout_probability=0.0, lasers__spurious_probability=0.0,
        multirotor__initial_position_w_m=[float(p[0]), float(p[1]), 6.0],
        multirotor__initial_yaw_rad=h, odometry__position_drift_sigma_m=0.0)
    res = run_simulation(cfg, Recorder(), 3, 5.0)
    df = res.to_dataframe()
    down = df["laser_down_m"].to_numpy()
    t = df["t_s"].to_numpy()
    drop = np.flatnonzero(down < 6.0 - 0.10 - 1.0)
    assert len(drop) > 0
    # the laser (at the body centre) is first over the truck's front when s_front = 12 m
    v = cfg.truck.speed_mps
    t_front = (12.0 - 0.5 * cfg.truck.length_m) / v
    assert t[drop[0]] == pytest.approx(t_front, abs=2.0 / cfg.control_hz + 0.05)
    # over the deck the range is height - deck height - laser offset
    t_deck = (12.0 - cfg.truck.deck_center_x_m) / v + cfg.lasers.latency_s
    over_deck = down[(t > t_deck - 0.1) & (t < t_deck + 0.1)]
    assert len(over_deck) >= 5
    np.testing.assert_allclose(over_deck, 6.0 - 0.10 - cfg.truck.deck.height_m, atol=0.25)


def stationary_over_deck(offset_left_m: float, z_m: float = 4.0, **kw: object) -> SimConfig:
    tr = Track(18.0, 24.0)
    s0 = 50.0
    p, h = tr.point_at(s0)
    base = load_sim_config(**kw)  # type: ignore[arg-type]
    dx = base.truck.deck_center_x_m
    x = p[0] + dx * math.cos(h) - offset_left_m * math.sin(h)
    y = p[1] + dx * math.sin(h) + offset_left_m * math.cos(h)
    return load_sim_config(truck__speed_mps=0.0, truck__start_s_m=s0,
                           truck__lateral_wander_m=0.0,
                           multirotor__initial_position_w_m=[float(x), float(y), z_m],
                           multirotor__initial_yaw_rad=h, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("offset", "vz", "outcome", "cause"),
    [
        (0.0, -1.0, ContactOutcome.LANDED, CrashCause.NONE),
        (0.0, -4.0, ContactOutcome.CRASHED, CrashCause.HARD_TOUCHDOWN),
        (0.9, -0.8, ContactOutcome.CRASHED, CrashCause.DECK_EDGE),
        (4.0, -0.5, ContactOutcome.LANDED_OFF_DECK, CrashCause.NONE),
        (4.0, -3.0, ContactOutcome.CRASHED, CrashCause.GROUND_IMPACT),
    ],
)
def test_closed_loop_touchdown_outcomes(offset: float, vz: float, outcome: ContactOutcome,
                                        cause: CrashCause) -> None:
    cfg = stationary_over_deck(offset)
    res = run_simulation(cfg, Recorder(vz), 0, 12.0)
    assert res.outcome is outcome and res.cause is cause
    assert res.touchdown_offset_m == pytest.approx(offset, abs=0.05)
    assert res.sim_time_s < 12.0  # stopped on contact


def test_landed_uav_rides_on_the_moving_deck() -> None:
    cfg = stationary_over_deck(0.0, z_m=3.0)
    cfg = load_sim_config(**{**_flat(cfg), "truck__speed_mps": 0.0})
    res = run_simulation(cfg, Recorder(-0.8), 0, 6.0, stop_on_contact=False)
    assert res.outcome is ContactOutcome.LANDED
    df = res.to_dataframe()
    after = df[df["t_s"] > res.touchdown_t_s + 0.5]
    assert len(after) > 10
    np.testing.assert_allclose(after["uav_x_m"], after["deck_x_m"], atol=0.1)
    np.testing.assert_allclose(after["uav_z_m"] - after["deck_z_m"],
                               cfg.multirotor.leg_depth_m, atol=1e-9)


def _flat(cfg: SimConfig) -> dict[str, object]:
    return {
        "truck__start_s_m": cfg.truck.start_s_m,
        "truck__lateral_wander_m": 0.0,
        "multirotor__initial_position_w_m": list(cfg.multirotor.initial_position_w_m),
        "multirotor__initial_yaw_rad": cfg.multirotor.initial_yaw_rad,
    }


def test_static_knowledge_is_calibration_and_map_only() -> None:
    cfg = load_sim_config()
    k = static_knowledge(cfg)
    assert k.camera == cfg.camera.camera
    assert k.track.length_m == pytest.approx(Track.from_config(cfg.world).length_m)
    np.testing.assert_allclose(np.linalg.norm(k.laser_directions_b, axis=1), 1.0)
    assert k.laser_directions_b[1, 1] > 0 > k.laser_directions_b[2, 1]  # left, right


@pytest.mark.parametrize(("seed", "duration"), [(-1, 1.0), (0, 0.0), (0, math.nan)])
def test_run_rejects_bad_arguments(seed: int, duration: float) -> None:
    with pytest.raises(ValueError, match=r"seed|duration_s"):
        run_simulation(load_sim_config(), Recorder(), seed, duration)
