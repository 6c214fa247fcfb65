"""The passing-vehicle trigger (hardened Algorithm 1) and the camera trigger."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deckland.messages import DeckDetection
from deckland.mission.trigger import CameraTrigger, LaserDropTrigger, LaserTriggerConfig

DT = 1.0 / 30.0
ROAD_M = 4.9  # hover 5 m, lidar 0.1 m below the body
DECK_M = ROAD_M - 1.5


def feed(trigger: LaserDropTrigger, rows: list[list[float]], t0: float = 0.0):
    """Feed rows of (down, left, right); return [(row index, event)] of firings."""
    out = []
    for i, row in enumerate(rows):
        ev = trigger.update(np.array(row, dtype=float), t0 + i * DT)
        if ev is not None:
            out.append((i, ev))
    return out


@pytest.mark.parametrize("laser", [0, 1, 2])
def test_drop_on_any_laser_fires_after_k_readings(laser: int) -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(drop_m=1.0, confirm_readings=3))
    rows = [[ROAD_M] * 3 for _ in range(10)]
    for _ in range(10):
        r = [ROAD_M] * 3
        r[laser] = DECK_M
        rows.append(r)
    fired = feed(trig, rows)
    assert fired, "no trigger"
    i, ev = fired[0]
    assert i == 12  # the third low reading (rows 10, 11, 12)
    assert ev.laser_index == laser
    assert ev.laser_name == ("down", "left", "right")[laser]
    assert ev.baseline_m == pytest.approx(ROAD_M)
    assert ev.range_m == pytest.approx(DECK_M)
    assert ev.t_s == pytest.approx(12 * DT)


def test_single_and_double_spikes_do_not_fire() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(confirm_readings=3))
    rows = [[ROAD_M] * 3 for _ in range(40)]
    rows[10][0] = 0.5  # bird
    rows[20][1] = 1.0
    rows[21][1] = 1.2  # two in a row on the left laser
    rows[30][2] = 0.3
    assert feed(trig, rows) == []


def test_upward_spikes_do_not_corrupt_the_baseline() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(confirm_readings=2, baseline_readings=5))
    rows = [[ROAD_M] * 3 for _ in range(12)]
    rows[5][0] = 40.0  # a long return (the road's far edge)
    rows[7][0] = 45.0
    rows += [[DECK_M, ROAD_M, ROAD_M]] * 3
    fired = feed(trig, rows)
    assert fired and fired[0][0] == 13 and fired[0][1].baseline_m == pytest.approx(ROAD_M)


def test_nan_dropouts_inside_the_drop_are_neutral() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(confirm_readings=3, max_gap_s=0.5))
    rows = [[ROAD_M] * 3 for _ in range(10)]
    rows += [[DECK_M, ROAD_M, ROAD_M], [math.nan] * 3, [math.inf, ROAD_M, ROAD_M],
             [DECK_M, ROAD_M, ROAD_M], [-1.0, ROAD_M, ROAD_M], [DECK_M, ROAD_M, ROAD_M]]
    fired = feed(trig, rows)
    assert [i for i, _ in fired][:1] == [15]


def test_long_dropout_resets_the_streak() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(confirm_readings=3, max_gap_s=0.3))
    rows = [[ROAD_M] * 3 for _ in range(10)]
    rows += [[DECK_M] + [ROAD_M] * 2] * 2
    rows += [[math.nan] * 3] * 12  # 0.4 s without a return
    rows += [[DECK_M] + [ROAD_M] * 2]
    assert feed(trig, rows) == []
    # two more low readings complete a fresh streak of three
    more = feed(trig, [[DECK_M] + [ROAD_M] * 2] * 2, t0=len(rows) * DT)
    assert [i for i, _ in more] == [1]


def test_slow_height_change_does_not_fire() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(drop_m=1.0, confirm_readings=2))
    # the UAV sinks 2 m over 6 s: 1.1 cm per reading, far below the threshold per window
    rows = [[ROAD_M - 0.011 * i] * 3 for i in range(180)]
    assert feed(trig, rows) == []


def test_repeated_and_backward_time_stamps() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig(confirm_readings=3, max_gap_s=0.5))
    for i in range(10):
        assert trig.update(np.full(3, ROAD_M), i * DT) is None
    low = np.array([DECK_M, ROAD_M, ROAD_M])
    t = 10 * DT
    # the same low reading re-sent with the same stamp counts once
    for _ in range(5):
        assert trig.update(low, t) is None
    # slightly older stamps are ignored
    assert trig.update(low, t - 0.1) is None
    assert trig.update(low, float("nan")) is None
    assert trig.update(low, t + DT) is None
    assert trig.update(low, t + 2 * DT) is not None
    # a clock restart (far back) resets: needs a new baseline first
    for i in range(3):
        assert trig.update(low, i * DT) is None
    assert trig.update(np.array([0.5, ROAD_M, ROAD_M]), 3 * DT) is None


def test_malformed_ranges_are_ignored() -> None:
    trig = LaserDropTrigger(LaserTriggerConfig())
    assert trig.update(np.zeros(2), 0.0) is None
    assert trig.update("bad", 1.0) is None  # type: ignore[arg-type]


def test_plain_algorithm_1_is_the_k1_case() -> None:
    # confirm 1, one-reading baseline: a drop > thr between consecutive readings fires at once
    trig = LaserDropTrigger(
        LaserTriggerConfig(confirm_readings=1, baseline_readings=1, min_baseline_readings=1)
    )
    seq = [5.0, 5.02, 4.98, 4.5, 4.4, 3.3]
    fired = feed(trig, [[r, 5.0, 5.0] for r in seq])
    assert [i for i, _ in fired] == [5]  # 4.4 -> 3.3 is the first drop above 1 m


def recorded_style_ranges(rng: np.random.Generator, n: int, arrive: int, leave: int):
    """Ranges like an SF30 over a road: noise, 2 % dropouts, 0.5 % spurious short returns."""
    rows = []
    for i in range(n):
        row = []
        for laser in range(3):
            base = ROAD_M if laser == 0 else ROAD_M / math.cos(math.radians(30))
            truck = laser == 0 and arrive <= i < leave
            r = (DECK_M if truck else base) + rng.normal(0.0, 0.05)
            u = rng.random()
            if u < 0.02:
                r = math.nan
            elif u < 0.025:
                r = rng.uniform(0.2, 3.0)
            row.append(r)
        rows.append(row)
    return rows


@pytest.mark.parametrize("seed", range(20))
def test_recorded_style_sequence_fires_once_on_time(seed: int) -> None:
    rng = np.random.default_rng(seed)
    arrive, leave = 150, 175  # the truck's top under the down laser for 0.83 s
    rows = recorded_style_ranges(rng, 220, arrive, leave)
    fired = feed(LaserDropTrigger(LaserTriggerConfig(confirm_readings=3)), rows)
    assert fired, "missed the truck"
    first = fired[0][0]
    assert arrive + 2 <= first <= arrive + 6  # within 0.2 s of the truck's arrival
    assert all(arrive <= i < leave + 3 for i, _ in fired)  # no false alarm


def _det(conf: float) -> DeckDetection:
    return DeckDetection(0.0, np.zeros(2), np.ones(2), 0.0, conf, np.zeros((5, 2)))


def test_camera_trigger_needs_consecutive_confident_detections() -> None:
    trig = CameraTrigger(confirm_detections=2, min_confidence=0.5)
    assert not trig.update(_det(0.9))
    assert not trig.update(None)
    assert not trig.update(_det(0.9))
    assert not trig.update(_det(0.2))  # low confidence breaks the streak
    assert not trig.update(_det(0.9))
    assert trig.update(_det(0.9))
    trig.reset()
    assert not trig.update(_det(0.9))
