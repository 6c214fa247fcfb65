"""fly --connect tells the mission the recognised autopilot's velocity response ([site])."""

from __future__ import annotations

import dataclasses

import pytest

from deckland.adapters.fly_connect import with_dialect_response
from deckland.adapters.mavlink.dialect import Autopilot, Dialect
from deckland.adapters.site import SiteConfig
from deckland.mission.config import MissionConfig


@pytest.mark.parametrize(
    ("autopilot", "tau_s", "gain"),
    [(Autopilot.PX4, 0.95, 0.94), (Autopilot.ARDUPILOT, 0.86, 1.0)],
)
def test_dialect_response_replaces_the_mission_model(
    autopilot: Autopilot, tau_s: float, gain: float
) -> None:
    base = MissionConfig()
    cfg = with_dialect_response(base, Dialect(autopilot))
    assert cfg.velocity_response_tau_s == pytest.approx(tau_s)
    assert cfg.velocity_response_gain == pytest.approx(gain)
    # nothing else changes: the servo keeps its depth-scheduled gains (the mission scales them
    # for the slower response, as in simulated trials with the same preset)
    assert cfg.hover_height_m == base.hover_height_m
    assert cfg.guidance_response_tau_s == base.guidance_response_tau_s
    assert cfg.servo_horizontal_gain_per_s == base.servo_horizontal_gain_per_s > 0.0
    assert cfg.servo_vertical_gain_per_s == base.servo_vertical_gain_per_s > 0.0
    assert dataclasses.replace(cfg, velocity_response_tau_s=base.velocity_response_tau_s,
                               velocity_response_gain=base.velocity_response_gain) == base


def test_site_autopilot_response_parsed_and_checked() -> None:
    assert SiteConfig().autopilot_response == "auto"
    assert SiteConfig.from_mapping({"autopilot_response": "mission"}).autopilot_response == (
        "mission"
    )
    with pytest.raises(ValueError, match=r"site\.autopilot_response"):
        SiteConfig.from_mapping({"autopilot_response": "fast"})
    with pytest.raises(TypeError, match="autopilot_response"):
        SiteConfig.from_mapping({"autopilot_response": 3})
