"""The landing mission: state machine, vehicle-passing trigger, abort and retry."""

from deckland.mission.config import MissionConfig, SwitchMode, load_mission_config
from deckland.mission.controller import (
    DeckTrackerLike,
    MissionController,
    MissionPilot,
    MissionState,
    MissionTelemetry,
)
from deckland.mission.landing_pose import LandingPose, landing_pose

__all__ = [
    "DeckTrackerLike",
    "LandingPose",
    "MissionConfig",
    "MissionController",
    "MissionPilot",
    "MissionState",
    "MissionTelemetry",
    "SwitchMode",
    "landing_pose",
    "load_mission_config",
]
