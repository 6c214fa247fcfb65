"""MissionConfig: defaults, TOML loading, validation naming the field."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from deckland.mission.config import MissionConfig, SwitchMode, load_mission_config

REPO = Path(__file__).resolve().parents[2]


def test_shipped_toml_equals_the_defaults() -> None:
    loaded = load_mission_config(REPO / "configs" / "mission.toml")
    default = MissionConfig()
    for f in dataclasses.fields(MissionConfig):
        a, b = getattr(loaded, f.name), getattr(default, f.name)
        if isinstance(b, float):
            assert a == pytest.approx(b, rel=1e-12), f.name
        else:
            assert a == b, f.name


def test_units_are_converted_once() -> None:
    cfg = MissionConfig.from_mapping(
        {"map": {"road_direction_deg": 90.0, "hover_point_w_m": [3, -4]},
         "estimator": {"truck_speed_prior_kmh": 36.0},
         "limits": {"max_yaw_rate_degps": 180.0},
         "catch_up": {"switch_mode": "time"}}
    )
    assert cfg.road_direction_rad == pytest.approx(math.pi / 2)
    assert cfg.truck_speed_prior_mps == pytest.approx(10.0)
    assert cfg.max_yaw_rate_radps == pytest.approx(math.pi)
    assert cfg.hover_point_w_m == (3.0, -4.0)
    assert cfg.switch_mode is SwitchMode.TIME
    assert cfg.estimator_config().prior_velocity_w_mps == pytest.approx([0.0, 10.0], abs=1e-12)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"servo": {"ibvs_gian": 1.0}}, "ibvs_gian"),
        ({"a": {"ibvs_gain": 1.0}, "b": {"ibvs_gain": 2.0}}, "ibvs_gain"),
        ({"road_direction_deg": 1.0, "road_direction_rad": 1.0}, "road_direction_rad"),
        ({"ibvs_gain": -1.0}, "ibvs_gain"),
        ({"switch_mode": "sometimes"}, "switch_mode"),
        ({"trigger_drop_m": 2.0}, "trigger_drop_m"),
        ({"hover_height_m": 2.0}, "hover_height_m"),
        ({"contact_range_m": 0.9}, "contact_range_m"),
        ({"max_retries": -1}, "max_retries"),
        ({"gimbal_gain": 1.5}, "gimbal_gain"),
        ({"velocity_response_gain": 2.0}, "velocity_response_gain"),
        ({"velocity_response_gain": 0.0}, "velocity_response_gain"),
        ({"velocity_response_tau_s": -0.5}, "velocity_response_tau_s"),
        ({"guidance_response_tau_s": 0.0}, "guidance_response_tau_s"),
    ],
)
def test_bad_values_name_the_field(data: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MissionConfig.from_mapping(data)


@pytest.mark.parametrize(
    ("data", "match"),
    [({"camera_trigger": 1}, "camera_trigger"), ({"trigger_confirm_readings": 2.5},
                                                  "trigger_confirm_readings"),
     ({"ibvs_gain": "fast"}, "ibvs_gain"), ({"hover_point_w_m": [1.0]}, "hover_point_w_m"),
     ({"compensate_latency": "yes"}, "compensate_latency"),
     ({"precompensate_response": 1}, "precompensate_response")],
)
def test_bad_types_name_the_field(data: dict, match: str) -> None:
    with pytest.raises(TypeError, match=match):
        MissionConfig.from_mapping(data)


def test_invalid_toml_is_a_value_error(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[map\nhover_height_m = 5", encoding="utf-8")
    with pytest.raises(ValueError, match="invalid TOML"):
        load_mission_config(p)


def test_optional_numbers_are_read_from_toml(tmp_path: Path) -> None:
    """A field that may be None (off) is set in TOML as a number (TOML has no null); a
    non-number there names the key."""
    p = tmp_path / "m.toml"
    p.write_text("[estimator]\nestimator_jerk_sigma_mps3 = 2\n", encoding="utf-8")
    assert load_mission_config(p).estimator_jerk_sigma_mps3 == 2.0
    assert MissionConfig().estimator_jerk_sigma_mps3 is None
    with pytest.raises(TypeError, match="estimator_jerk_sigma_mps3"):
        MissionConfig.from_mapping({"estimator_jerk_sigma_mps3": "fast"})
    with pytest.raises(ValueError, match="estimator_jerk_sigma_mps3"):
        MissionConfig.from_mapping({"estimator_jerk_sigma_mps3": -1.0})
