"""``touchdown_response_s`` against the simulated vehicle's vertical response.

The mission predicts the touchdown point over ``h / touchdown_descent_mps`` plus
``touchdown_response_s``. Here the simulator's multirotor (the oracle, never read by the
mission) descends at SERVO's 0.5 m/s, is commanded TOUCHDOWN's descent at the landing height,
and its feet (``leg_depth_m`` below the body) reach the deck: the time that adds to the
kinematic ``h / v`` must bracket the default for the simulator's command latencies. And a climb
commanded in TOUCHDOWN still sinks before it rises: ``touchdown_abort_loss_m``, the height
below which TOUCHDOWN no longer aborts, must cover that loss on the same plant.
"""

from __future__ import annotations

import collections

import pytest

from deckland.mission.config import MissionConfig
from deckland.sim.config import load_sim_config
from deckland.sim.dynamics import Multirotor

_DT_S = 0.005


def _contact_time_s(height_m: float, latency_s: float, descent_mps: float) -> float:
    """Time from TOUCHDOWN's command until the feet reach the deck, s."""
    cfg = load_sim_config().multirotor
    uav = Multirotor(cfg)
    delay = collections.deque([-0.5] * round(latency_s / _DT_S))
    t = 0.0
    for _ in range(round(2.0 / _DT_S)):  # settle in SERVO's descent
        delay.append(-0.5)
        uav.step(_DT_S, (0.0, 0.0, delay.popleft(), 0.0), False, (0.0, 0.0, 0.0))
    z0 = uav.p[2]
    while z0 - uav.p[2] < height_m - cfg.leg_depth_m:
        delay.append(-descent_mps)
        uav.step(_DT_S, (0.0, 0.0, delay.popleft(), 0.0), False, (0.0, 0.0, 0.0))
        t += _DT_S
        assert t < 3.0
    return t


@pytest.mark.parametrize("latency_s", [0.04, 0.10, 0.15])
def test_vertical_response_adds_about_the_configured_time(latency_s: float) -> None:
    cfg = MissionConfig()
    v = cfg.touchdown_descent_mps
    for h in (0.6, 0.7):  # the body's height when the lidar's landing range is reached
        extra = _contact_time_s(h, latency_s, v) - h / v
        # the default lies within the plant's spread (0.07-0.15 s over these latencies)
        assert 0.05 < extra < 0.17
        assert abs(extra - cfg.touchdown_response_s) < 0.06


def _abort_loss_m(latency_s: float, touchdown_s: float, climb_mps: float) -> float:
    """Height lost from a climb command given after ``touchdown_s`` of TOUCHDOWN, metres."""
    cfg = load_sim_config().multirotor
    v = MissionConfig().touchdown_descent_mps
    uav = Multirotor(cfg)
    delay = collections.deque([-0.5] * round(latency_s / _DT_S))
    for cmd_vz, seconds in ((-0.5, 2.0), (-v, touchdown_s)):
        for _ in range(round(seconds / _DT_S)):
            delay.append(cmd_vz)
            uav.step(_DT_S, (0.0, 0.0, delay.popleft(), 0.0), False, (0.0, 0.0, 0.0))
    z0 = z_min = uav.p[2]
    for _ in range(round(2.0 / _DT_S)):
        delay.append(climb_mps)
        uav.step(_DT_S, (0.0, 0.0, delay.popleft(), 0.0), False, (0.0, 0.0, 0.0))
        z_min = min(z_min, uav.p[2])
    assert uav.p[2] > z0 + 1.0  # it does climb
    return z0 - z_min


def test_touchdown_abort_loss_covers_the_climbs_sink() -> None:
    cfg = MissionConfig()
    losses = [_abort_loss_m(lat, t, cfg.abort_climb_mps)
              for lat in (0.04, 0.10, 0.15) for t in (0.1, 0.2, 0.3)]
    # above contact_range_m + the loss every climb clears the deck (0.19-0.38 m here) ...
    assert max(losses) < cfg.touchdown_abort_loss_m
    # ... and the bound is the slowest response's, not a blanket ban on aborting
    assert max(losses) > cfg.touchdown_abort_loss_m - 0.05
    assert min(losses) > 0.15
