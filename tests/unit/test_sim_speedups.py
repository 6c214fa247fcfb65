"""Speed-ups that must not change results: disk cache, batched polygon shrink, face culling,
stage timing (same seed, same frames and dataframe with or without them)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import deckland.sim.raster as raster
import deckland.sim.render as render_mod
import deckland.sim.truck_painter as truck_painter
from deckland.eval.stage_profile import TOTAL, stage_frame, stage_table
from deckland.messages import (
    CameraFrame,
    Command,
    GimbalAngles,
    GimbalCommand,
    Observation,
    VelocityCommand,
)
from deckland.sim import cache
from deckland.sim.config import WorldConfig, load_sim_config
from deckland.sim.render import DeferredFrame, Renderer, camera_pose_w
from deckland.sim.runner import run_simulation
from deckland.sim.stages import STAGES, Stage, StageTimer
from deckland.sim.truck import Truck
from deckland.sim.world import Track, _base_ground_image


def _image(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(7, 9), dtype=np.uint8)


def test_cache_builds_once_then_reads_the_identical_image(tmp_path: Path) -> None:
    calls = []

    def build() -> np.ndarray:
        calls.append(1)
        return _image()

    a = cache.cached_image("t", ("cfg", 1), (), build, directory=tmp_path)
    b = cache.cached_image("t", ("cfg", 1), (), build, directory=tmp_path)
    np.testing.assert_array_equal(a, _image())
    np.testing.assert_array_equal(b, _image())
    assert len(calls) == 1
    assert not b.flags.writeable
    # another configuration is another file
    cache.cached_image("t", ("cfg", 2), (), build, directory=tmp_path)
    assert len(calls) == 2
    assert len(list(tmp_path.glob("t-*.npy"))) == 2


def test_cache_key_follows_config_sources_and_kind(tmp_path: Path) -> None:
    src = tmp_path / "code.py"
    src.write_text("a = 1\n")
    k1 = cache.cache_key("ground", WorldConfig(), (str(src),))
    assert k1 == cache.cache_key("ground", WorldConfig(), (str(src),))
    assert k1 != cache.cache_key("deck", WorldConfig(), (str(src),))
    assert k1 != cache.cache_key("ground", WorldConfig(texture_seed=1), (str(src),))
    src2 = tmp_path / "code2.py"
    src2.write_text("a = 2\n")
    assert k1 != cache.cache_key("ground", WorldConfig(), (str(src2),))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong_dtype"])
def test_corrupt_cache_file_is_rebuilt(tmp_path: Path, damage: str) -> None:
    cache.cached_image("t", "k", (), _image, directory=tmp_path)
    (path,) = tmp_path.glob("t-*.npy")
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[:40])
    elif damage == "garbage":
        path.write_bytes(b"not a numpy file at all")
    else:
        np.save(path, np.zeros((3, 3), np.float64))
    out = cache.cached_image("t", "k", (), _image, directory=tmp_path)
    np.testing.assert_array_equal(out, _image())
    np.testing.assert_array_equal(np.load(path), _image())  # rewritten


def test_cache_off_and_unwritable_fall_back_to_building(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cache.CACHE_ENV, "off")
    assert cache.cache_dir() is None
    np.testing.assert_array_equal(cache.cached_image("t", "k", (), _image), _image())
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where the folder should be: cannot write below it
    monkeypatch.setenv(cache.CACHE_ENV, str(blocker / "sub"))
    np.testing.assert_array_equal(cache.cached_image("t", "k", (), _image), _image())


def test_cached_ground_equals_a_fresh_build(tmp_path: Path) -> None:
    world = WorldConfig(ground_px_per_m=4.0, distractor_count=0)
    fresh = _base_ground_image(world)
    a = cache.cached_image("ground", world, (render_mod.__file__,),
                           lambda: _base_ground_image(world), directory=tmp_path)
    b = cache.cached_image("ground", world, (render_mod.__file__,),
                           lambda: np.zeros((1, 1), np.uint8), directory=tmp_path)
    np.testing.assert_array_equal(a, fresh)
    np.testing.assert_array_equal(b, fresh)


def test_batched_quad_shrink_equals_the_scalar_one() -> None:
    rng = np.random.default_rng(3)
    for trial in range(200):
        k = 12
        c = rng.uniform(-100.0, 700.0, (k, 1, 2))
        q = c + rng.normal(0.0, rng.uniform(0.3, 200.0), (k, 4, 2))
        m = q.mean(axis=1, keepdims=True)
        order = np.argsort(np.arctan2(q[..., 1] - m[..., 1], q[..., 0] - m[..., 0]), axis=1)
        if trial % 2:
            order = order[:, ::-1]
        q = np.take_along_axis(q, order[..., None], axis=1)
        q[0, 1] = q[0, 0]  # repeated vertex
        q[1, 2] = 0.5 * (q[1, 1] + q[1, 3])  # collinear corner
        q[2] = q[2, 0] + rng.normal(0.0, 0.2, (4, 2))  # vanishes when shrunk
        got = raster.fixed_quads(q)
        for i in range(k):
            ref = raster.fixed([q[i]])
            if not ref:
                assert got[i] is None
            else:
                assert got[i] is not None
                np.testing.assert_array_equal(got[i], ref[0])


def _views() -> list[tuple[tuple[float, float, float], float, float]]:
    return [((-0.6, 0.0, 2.5), 0.0, 80.0), ((-6.0, 0.0, 4.0), 0.0, 45.0),
            ((-10.0, -3.0, 3.0), 0.3, 20.0), ((-2.0, 0.3, 1.2), 0.1, 10.0),
            ((3.0, 2.0, 2.0), 2.5, 60.0), ((0.0, 0.0, 6.0), 0.0, 90.0)]


def test_offscreen_face_culling_changes_no_pixel(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_sim_config(imaging__glare_probability=1.0)
    b_t_c = np.array(cfg.camera.b_t_c_m)

    def frames() -> list[np.ndarray]:
        r = Renderer(cfg, np.random.default_rng(0))
        truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
        out = []
        for off, dyaw, pitch in _views():
            for _ in range(3):
                truck.step(0.1)
                st = truck.state
                c, s = math.cos(st.heading_rad), math.sin(st.heading_rad)
                p = st.position_w_m + np.array([c * off[0] - s * off[1],
                                                s * off[0] + c * off[1], off[2]])
                w_R_c, w_t_c = camera_pose_w(p, np.eye(3), st.heading_rad + dyaw,
                                             GimbalAngles(0.0, math.radians(pitch), 0.0), b_t_c)
                out.append(r.render(w_R_c, w_t_c, st, uav_position_w_m=p,
                                    uav_yaw_rad=st.heading_rad + dyaw))
        return out

    culled = frames()
    monkeypatch.setattr(truck_painter, "_OFFSCREEN_MARGIN_PX", math.inf)
    for a, b in zip(culled, frames(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_stage_timer_charges_laps_to_stages_and_closes_ticks() -> None:
    now = [0.0]
    timer = StageTimer(clock=lambda: now[0])
    now[0] = 1.0
    timer.lap(Stage.RENDER)
    now[0] = 1.5
    timer.lap(Stage.DETECT)
    now[0] = 1.75
    timer.lap(Stage.RENDER)
    timer.end_tick()
    now[0] = 2.0
    timer.lap(Stage.PHYSICS)
    timer.end_tick()
    assert timer.ticks[0][Stage.RENDER] == 1.25
    assert timer.ticks[0][Stage.DETECT] == 0.5
    assert timer.ticks[1][Stage.PHYSICS] == 0.25
    assert set(timer.ticks[1]) == set(STAGES)
    assert timer.totals_s()[Stage.RENDER] == 1.25


class _Descend:
    def update(self, observation: Observation) -> Command:
        return Command(VelocityCommand(0.2, 0.0, -0.1), GimbalCommand(math.pi / 2))


def test_timed_run_gives_the_same_dataframe_and_one_row_per_tick() -> None:
    cfg = load_sim_config(wind__gust_sigma_mps=1.0)
    plain = run_simulation(cfg, _Descend(), 5, 1.5)
    timer = StageTimer()
    timed = run_simulation(cfg, _Descend(), 5, 1.5, stage_timer=timer)
    pd.testing.assert_frame_equal(plain.to_dataframe(), timed.to_dataframe())
    assert len(timer.ticks) == len(timed.ticks)
    totals = timer.totals_s()
    assert totals[Stage.RENDER] > 0.0 and totals[Stage.PHYSICS] > 0.0
    assert all(v >= 0.0 for row in timer.ticks for v in row.values())


def test_stage_table_percentiles_and_shares() -> None:
    now = [0.0]
    timer = StageTimer(clock=lambda: now[0])
    rng = np.random.default_rng(0)
    for _ in range(50):
        for stage in STAGES:
            now[0] += float(rng.uniform(0.001, 0.002))
            timer.lap(stage)
        timer.end_tick()
    states = ["a"] * 20 + ["b"] * 30
    frame = stage_frame(timer, states)
    table = stage_table(frame, scale=0.5)
    render_b = np.array([row[Stage.RENDER] for row in timer.ticks[20:]]) * 1e3 * 0.5
    assert table.loc[("b", "p50_ms"), "render"] == pytest.approx(np.percentile(render_b, 50))
    assert table.loc[("b", "p99_ms"), "render"] == pytest.approx(np.percentile(render_b, 99))
    assert table.loc[("all", "ticks"), TOTAL] == 50
    shares = table.xs(("a", "share")).drop(TOTAL)
    assert float(shares.sum()) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="states"):
        stage_frame(timer, ["a"])


def test_world_config_repr_is_a_stable_cache_key() -> None:
    w = WorldConfig(distractor_count=0)
    assert repr(w) == repr(dataclasses.replace(w))


def test_report_decimation_keeps_state_changes_and_ends() -> None:
    from deckland.eval.flight_report import _decimate

    n = 10_000
    states = np.array(["a"] * 3001 + ["b"] * 7 + ["c"] * (n - 3008))
    df = pd.DataFrame({"t_s": np.arange(n) / 30.0, "mission_state": states})
    out = _decimate(df, 500)
    assert len(out) <= 520
    assert out["t_s"].iloc[0] == 0.0 and out["t_s"].iloc[-1] == df["t_s"].iloc[-1]
    # the state timeline (first tick of each state) is unchanged
    first = out.groupby("mission_state", sort=False)["t_s"].min()
    assert first.to_dict() == df.groupby("mission_state", sort=False)["t_s"].min().to_dict()
    short = df.iloc[:100]
    assert _decimate(short, 500) is short


class _KeepFrames:
    """Descend slowly over the road and keep every frame (reading none of them)."""

    def __init__(self) -> None:
        self.frames: list[CameraFrame] = []

    def update(self, observation: Observation) -> Command:
        if observation.frame is not None:
            self.frames.append(observation.frame)
        return Command(VelocityCommand(0.5, 0.0, -0.2), GimbalCommand(math.pi / 2))


def test_deferred_frames_draw_the_eager_pixels_in_any_order() -> None:
    cfg = load_sim_config(imaging__glare_probability=1.0)
    eager, lazy = _KeepFrames(), _KeepFrames()
    a = run_simulation(cfg, eager, 11, 1.0, record_video=True)
    b = run_simulation(cfg, lazy, 11, 1.0)
    pd.testing.assert_frame_equal(a.to_dataframe(), b.to_dataframe())
    assert a.frames_rendered == b.frames_rendered == len(a.video)
    assert all(isinstance(f, DeferredFrame) and not f.drawn for f in lazy.frames)
    assert len(lazy.frames) == len(eager.frames) > 10
    # read the lazy frames backwards and skip every other one: each equals its eager twin
    for i in range(len(lazy.frames) - 1, -1, -2):
        np.testing.assert_array_equal(lazy.frames[i].image, eager.frames[i].image)
        assert lazy.frames[i].t_s == eager.frames[i].t_s
        assert lazy.frames[i].seq == eager.frames[i].seq
    assert lazy.frames[-1].drawn and not lazy.frames[-2].drawn
    assert lazy.frames[-1].image is lazy.frames[-1].image  # drawn once


def test_prepare_then_draw_equals_render() -> None:
    cfg = load_sim_config()
    r1, r2 = Renderer(cfg, np.random.default_rng(4)), Renderer(cfg, np.random.default_rng(4))
    truck = Truck(cfg.truck, Track.from_config(cfg.world), np.random.default_rng(1))
    st = truck.state
    b_t_c = np.array(cfg.camera.b_t_c_m)
    poses = [camera_pose_w(st.position_w_m + np.array([-1.0 * i, 0.0, 3.0]), np.eye(3),
                           st.heading_rad, GimbalAngles(0.0, math.radians(70.0), 0.0), b_t_c)
             for i in range(4)]
    want = [r1.render(R, t, st) for R, t in poses]
    jobs = [r2.prepare(R, t, st) for R, t in poses]
    got = [r2.draw(j) for j in reversed(jobs)][::-1]
    for x, y in zip(want, got, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="w_R_c"):
        r2.prepare(np.full((3, 3), np.nan), np.zeros(3), st)
