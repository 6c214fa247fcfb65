"""Faults injected in the closed loop: only the faulted stream changes, and as specified."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from deckland.messages import Command, GimbalCommand, Observation, VelocityCommand
from deckland.sim.config import load_sim_config
from deckland.sim.fault_images import PixelFaults, darken_blob, project_px
from deckland.sim.faults import FaultAnchor, FaultSpec
from deckland.sim.plant import SimWorld
from deckland.sim.runner import run_simulation

SIM0 = FaultAnchor.SIM_START
CFG = load_sim_config(wind__steady_speed_mps=0.0, wind__gust_sigma_mps=0.0)


class Pilot:
    """Hover, fly forward at ``vx`` from ``t_go`` on, keep every observation and read images."""

    def __init__(self, vx: float = 0.0, t_go: float = math.inf, pitch: float = math.pi / 2,
                 read_images: bool = False) -> None:
        self.vx, self.t_go, self.pitch, self.read = vx, t_go, pitch, read_images
        self.obs: list[Observation] = []
        self.images: list[tuple[float, np.ndarray]] = []

    def update(self, observation: Observation) -> Command:
        self.obs.append(observation)
        if self.read and observation.frame is not None:
            self.images.append((observation.frame.t_s, observation.frame.image))
        go = observation.t_s >= self.t_go
        pitch = self.pitch if go or (self.vx == 0.0 and math.isinf(self.t_go)) else math.pi / 2
        return Command(VelocityCommand(self.vx if go else 0.0, 0.0, 0.0), GimbalCommand(pitch))


def fly(fault: FaultSpec | None, pilot: Pilot | None = None, seconds: float = 3.0,
        seed: int = 5) -> tuple[pd.DataFrame, Pilot]:
    p = pilot or Pilot()
    res = run_simulation(CFG, p, seed, seconds, fault=fault)
    if fault is not None:
        assert (res.fault_start_s, res.fault_end_s) == (fault.start_s,
                                                        fault.start_s + fault.duration_s)
    return res.to_dataframe(), p


def test_a_fault_changes_nothing_before_it_starts_and_is_deterministic() -> None:
    jump = FaultSpec.make("odom_position_jump", 1.5, 1.0, SIM0, jump_m=4.0, direction_rad=0.0)
    clean, _ = fly(None)
    a, _ = fly(jump)
    b, _ = fly(jump)
    pd.testing.assert_frame_equal(a, b)
    lat = CFG.odometry.latency_s + 1.0 / CFG.control_hz
    before = a["t_s"] < 1.5
    pd.testing.assert_frame_equal(a[before], clean[before])
    inside = (a["t_s"] >= 1.5 + lat) & (a["t_s"] < 2.5)
    dx = (a["odom_x_m"] - clean["odom_x_m"])[inside]
    np.testing.assert_allclose(dx, 4.0, atol=1e-9)  # the jump, exactly, on the same noise
    np.testing.assert_allclose((a["odom_y_m"] - clean["odom_y_m"])[inside], 0.0, atol=1e-9)
    after = a["t_s"] >= 2.5 + lat
    np.testing.assert_allclose((a["odom_x_m"] - clean["odom_x_m"])[after], 0.0, atol=1e-9)
    pd.testing.assert_series_equal(a["uav_x_m"], clean["uav_x_m"])  # truth untouched


def test_odometry_dropout_leaves_the_last_message_stale() -> None:
    df, pilot = fly(FaultSpec.make("odom_dropout", 1.0, 1.0, SIM0))
    stamps = np.array([o.odometry.t_s if o.odometry else np.nan for o in pilot.obs])
    t = df["t_s"].to_numpy()
    lat = CFG.odometry.latency_s
    inside = (t >= 1.0 + lat + 0.04) & (t < 2.0 + lat)
    assert np.all(stamps[inside] < 1.0)  # nothing sampled in the window arrived
    assert np.all(t[inside] - stamps[inside] > 0.0)
    late = t >= 2.1
    assert np.all(t[late] - stamps[late] < 0.05)


def test_frame_drop_burst_and_black_frames() -> None:
    _, pilot = fly(FaultSpec.make("frame_drop_burst", 1.0, 0.5, SIM0))
    exposed = [o.frame.t_s for o in pilot.obs if o.frame is not None]
    assert not [s for s in exposed if 1.0 <= s < 1.5]
    assert len([s for s in exposed if 0.5 <= s < 1.0]) == 15  # 30 Hz elsewhere
    _, pilot = fly(FaultSpec.make("black_frames", 1.0, 0.5, SIM0, grey_level=3.0),
                  Pilot(read_images=True), seconds=2.0)
    for t, img in pilot.images:
        assert np.all(img == 3) == (1.0 <= t < 1.5)


def test_command_latency_spike_delays_the_response() -> None:
    spike = FaultSpec.make("command_latency_spike", 0.9, 1.0, SIM0, extra_latency_s=0.3)
    go = Pilot(vx=2.0, t_go=1.0)
    clean, _ = fly(None, go, seconds=2.0)
    late, _ = fly(spike, Pilot(vx=2.0, t_go=1.0), seconds=2.0)

    def moving_from(df: pd.DataFrame) -> float:
        v = np.hypot(df["uav_vx_mps"], df["uav_vy_mps"])
        return float(df["t_s"][v > 0.05].iloc[0])

    assert moving_from(late) - moving_from(clean) == pytest.approx(0.3, abs=1.5 / CFG.control_hz)


def test_wind_gust_pushes_the_hovering_uav_downwind() -> None:
    gust = FaultSpec.make("wind_gust_burst", 0.5, 1.5, SIM0, gust_mps=8.0,
                          direction_rad=math.pi / 2)
    clean, _ = fly(None, seconds=2.0)
    blown, _ = fly(gust, seconds=2.0)
    dx = blown["uav_x_m"].iloc[-1] - clean["uav_x_m"].iloc[-1]
    dy = blown["uav_y_m"].iloc[-1] - clean["uav_y_m"].iloc[-1]
    assert dy > 0.3 and abs(dx) < 0.2 * dy
    inside = (blown["t_s"] >= 0.5) & (blown["t_s"] < 2.0)
    np.testing.assert_allclose((blown["wind_y_mps"] - clean["wind_y_mps"])[inside], 8.0,
                               atol=1e-9)  # the recorded truth shows the gust
    np.testing.assert_allclose((blown["wind_y_mps"] - clean["wind_y_mps"])[~inside], 0.0,
                               atol=1e-9)


def test_stuck_gimbal_holds_its_pitch() -> None:
    stuck = FaultSpec.make("gimbal_stuck", 0.5, 2.0, SIM0)
    turn = Pilot(pitch=0.6, t_go=1.0)  # 0.6 rad commanded from 1 s on
    df, _ = fly(stuck, turn, seconds=3.0)
    clean, _ = fly(None, Pilot(pitch=0.6, t_go=1.0), seconds=3.0)
    t, g = df["t_s"].to_numpy(), df["gimbal_pitch_rad"].to_numpy()
    inside = (t > 0.55) & (t < 2.5)
    assert np.ptp(g[inside]) < 1e-12
    assert clean["gimbal_pitch_rad"].iloc[-1] == pytest.approx(0.6, abs=1e-6)
    assert abs(g[inside][-1] - 0.6) > 0.3  # the clean gimbal reached 0.6 long before 2.5 s
    assert abs(g[-1] - 0.6) < abs(g[inside][-1] - 0.6) - 0.05  # moves again after it


def test_distractor_deck_is_painted_where_specified_and_hidden_by_the_truck() -> None:
    world = SimWorld(CFG, 1)
    truck = world.truck.state
    heading = truck.heading_rad
    spec = FaultSpec.make("distractor_deck", 0.0, 3.0, SIM0, along_m=3.0, lateral_m=2.5)
    deck_c = world.truck.state.to_world(np.array([CFG.truck.deck_center_x_m, 0.0, 0.0]))
    d = np.array([math.cos(heading), math.sin(heading), 0.0])
    n = np.array([-d[1], d[0], 0.0])
    centre = deck_c + 3.0 * d + 2.5 * n
    centre[2] = 0.0
    # a camera 6 m above the painted deck, looking straight down, image x along the road
    w_R_c = np.column_stack([-n, -d, [0.0, 0.0, -1.0]])
    w_t_c = centre + np.array([0.0, 0.0, 6.0])
    job = dataclasses.replace(world.renderer.prepare(w_R_c, w_t_c, truck), gain=1.0)
    op = PixelFaults(spec, CFG).prepare(0.5, 0.0, 3.0, job)
    assert op is not None
    grey = np.full((360, 640), 120, np.uint8)
    out = op(grey)
    K = CFG.camera.camera.K
    (c_px,), _ = project_px(K, w_R_c, w_t_c, centre[np.newaxis])
    u, v = int(c_px[0]), int(c_px[1])
    light = PixelFaults(spec, CFG)._ground_light
    assert out[v, u] == pytest.approx(30 * light, abs=3)  # the black cross at the centre
    # between the ring and the square's border: white (0.45 m from the centre along the road)
    (w_px,), _ = project_px(K, w_R_c, w_t_c, (centre + 0.45 * d + 0.45 * n)[np.newaxis])
    assert out[int(w_px[1]), int(w_px[0])] == pytest.approx(min(255, 250 * light), abs=3)
    (far,), _ = project_px(K, w_R_c, w_t_c, (centre + 2.0 * d)[np.newaxis])
    assert out[int(far[1]), int(far[0])] == 120
    # moved under the truck: the truck's boxes hide it
    hidden = FaultSpec.make("distractor_deck", 0.0, 3.0, SIM0, along_m=2.0, lateral_m=0.0)
    pf = PixelFaults(hidden, CFG)
    op2 = pf.prepare(0.5, 0.0, 3.0, job)
    assert op2 is not None and pf.distractor_pose is not None
    x, y, _ = pf.distractor_pose
    (h_px,), _ = project_px(K, w_R_c, w_t_c, np.array([[x, y, 0.0]]))
    assert 0 <= h_px[0] < 640 and 0 <= h_px[1] < 360
    assert op2(grey)[int(h_px[1]), int(h_px[0])] == 120


def test_darken_blob_dims_its_centre_by_darkness_only() -> None:
    img = np.full((100, 200), 200, np.uint8)
    out = darken_blob(img, np.array([100.5, 50.5]), (40.0, 20.0), 0.0, 0.6)
    assert out[50, 100] == pytest.approx(200 * 0.4, abs=2)
    assert out[5, 5] == 200 and out[50, 170] == 200
    assert img[50, 100] == 200  # input untouched
