"""The servo's integral action (the feed-forward trim of :mod:`deckland.mission.deck_track`).

At highway speed the residual compass bias ``delta`` rotates the deck's velocity fed forward
in the heading frame: a sideways disturbance ``v * delta`` of the velocity loop that a
proportional servo of metric gain ``k`` holds as a steady offset ``v * delta / k``. The trim's
offset term integrates the offset away. Closed-loop toy: the UAV's velocity answers its set-point
through a first-order lag (the M100's 0.49 s), the servo is ``v_ff + trim + k * rel``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deckland.mission.config import MissionConfig
from deckland.mission.deck_track import _MAX_TRIM_MPS, _TRIM_MAX_ERROR_MPS, trim_step_w

TAU_S = 0.49  # velocity response of the simulated M100
DT_S = 1.0 / 30.0


def _toy_offsets(
    k_per_s: float, k_v_per_s: float, k_i_per_s2: float, v_mps: float, bias_rad: float,
    rel0_m: tuple[float, float], t_end_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and |rel| (m) of the toy loop: a deck at ``v`` east, ff rotated by the bias."""
    v_deck = np.array([v_mps, 0.0])
    c, s = math.cos(bias_rad), math.sin(bias_rad)
    ff_true = np.array([[c, -s], [s, c]]) @ v_deck  # what the loop executes of the ff
    rel = np.array(rel0_m, dtype=np.float64)  # deck minus UAV
    v_uav = v_deck.copy()
    trim = np.zeros(2)
    ts, offs = [], []
    for i in range(round(t_end_s / DT_S)):
        if k_v_per_s > 0.0:
            trim = trim_step_w(trim, v_deck - v_uav, rel, DT_S, k_v_per_s, k_i_per_s2)
        cmd = ff_true + trim + k_per_s * rel
        v_uav = v_uav + (DT_S / TAU_S) * (cmd - v_uav)
        rel = rel + DT_S * (v_deck - v_uav)
        ts.append((i + 1) * DT_S)
        offs.append(float(np.hypot(*rel)))
    return np.array(ts), np.array(offs)


def test_proportional_servo_holds_the_bias_offset_v_delta_over_k() -> None:
    v, bias, k = 10.0, math.radians(2.0), 1.0
    _, off = _toy_offsets(k, 0.0, 0.0, v, bias, (0.0, 0.0), 20.0)
    # the analytic steady offset v * sin(bias) / k (0.35 m at 36 km/h and 2 deg)
    assert off[-1] == pytest.approx(v * math.sin(bias) / k, rel=1e-3)
    assert off[-1] > 0.3


@pytest.mark.parametrize(("v_mps", "bias_deg"), [(8.3, 2.0), (13.9, 2.0), (16.7, -3.0)])
def test_offset_trim_removes_the_steady_offset_within_4_s(v_mps: float, bias_deg: float) -> None:
    # the highway's gains (trial.ENDLESS_ROAD_MISSION): velocity trim 1/s, offset trim 1/s^2
    t, off = _toy_offsets(1.0, 1.0, 1.0, v_mps, math.radians(bias_deg), (0.0, 0.4), 12.0)
    assert off[t >= 4.0].max() < 0.05  # from 0.4 m to within 5 cm in 4 s
    assert off[-1] < 0.005  # and to zero
    # the velocity trim alone integrates rel' (a second proportional term, k_v (rel - rel0)):
    # from rel0 = 0 it leaves the analytic v sin(delta) / (k + k_v)
    _, off_v = _toy_offsets(1.0, 1.0, 0.0, v_mps, math.radians(bias_deg), (0.0, 0.0), 12.0)
    assert off_v[-1] == pytest.approx(v_mps * abs(math.sin(math.radians(bias_deg))) / 2.0,
                                      rel=1e-3)


def test_offset_trim_loop_is_stable_below_k_over_tau() -> None:
    # tau s^3 + s^2 + (k + k_v) s + k_i (from rel'' = -v_uav'): Hurwitz iff (k + k_v) > tau k_i
    k, k_v = 1.0, 1.0
    for k_i, stable in ((1.0, True), (3.0, True), (1.5 * (k + k_v) / TAU_S, False)):
        roots = np.roots([TAU_S, 1.0, k + k_v, k_i])
        assert bool(max(roots.real) < 0.0) is stable
    # the toy agrees: the highway's gains settle, a gain beyond the bound oscillates (only the
    # trim's bound and gate keep it finite)
    t, off = _toy_offsets(k, k_v, 1.0, 10.0, 0.0, (0.0, 0.1), 20.0)
    assert off[t >= 5.0].max() < 3e-3
    t, off = _toy_offsets(k, k_v, 1.5 * (k + k_v) / TAU_S, 10.0, 0.0, (0.0, 0.1), 20.0)
    assert off[t >= 10.0].max() > 0.3


def test_trim_step_is_gated_bounded_and_safe() -> None:
    z = np.zeros(2)
    # one step: dt * (k_v e + k_i rel)
    out = trim_step_w(np.array([0.1, 0.0]), np.array([0.2, -0.1]), np.array([0.5, 0.3]), 0.1,
                      1.0, 2.0)
    assert out == pytest.approx([0.1 + 0.1 * (0.2 + 1.0), 0.1 * (-0.1 + 0.6)])
    # a transient (|e| above the gate) leaves the trim unchanged
    big = np.array([_TRIM_MAX_ERROR_MPS + 0.01, 0.0])
    assert trim_step_w(np.array([0.3, 0.0]), big, np.ones(2), 0.1, 1.0, 1.0) == pytest.approx(
        [0.3, 0.0])
    # bounded in norm
    out = trim_step_w(np.array([0.0, 0.9]), z, np.array([0.0, 100.0]), 1.0, 1.0, 1.0)
    assert float(np.hypot(*out)) == pytest.approx(_MAX_TRIM_MPS)
    # no offset (deck unseen), NaN inputs, negative dt: no step from them
    assert trim_step_w(z, z, None, 0.1, 1.0, 1.0) == pytest.approx(z)
    assert trim_step_w(z, np.array([math.nan, 0.0]), np.ones(2), 0.1, 1.0, 1.0) == pytest.approx(z)
    assert trim_step_w(z, z, np.array([math.inf, 0.0]), 0.1, 1.0, 1.0) == pytest.approx(z)
    assert trim_step_w(z, z, np.ones(2), -1.0, 1.0, 1.0) == pytest.approx(z)


def test_offset_trim_needs_the_velocity_trim() -> None:
    with pytest.raises(ValueError, match="offset_trim_gain_per_s2"):
        dataclasses.replace(MissionConfig(), offset_trim_gain_per_s2=1.0)
    with pytest.raises(ValueError, match="offset_trim_gain_per_s2"):
        dataclasses.replace(MissionConfig(), velocity_trim_gain_per_s=1.0,
                            offset_trim_gain_per_s2=-0.5)
    cfg = dataclasses.replace(MissionConfig(), velocity_trim_gain_per_s=1.0,
                              offset_trim_gain_per_s2=1.0)
    assert cfg.offset_trim_gain_per_s2 == 1.0
