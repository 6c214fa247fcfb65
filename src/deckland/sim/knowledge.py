"""Static knowledge a mission may be given: calibration, the track map, sensor mounting.

None of this is live truth: it is what a team knows before the flight (camera calibration and
mount, where the road is, how the lasers are mounted, the deck's published dimensions, the
vehicle's limits). ``eval`` hands it to the mission; the simulator never passes truth.
"""

from __future__ import annotations

from dataclasses import dataclass

from deckland._validate import FloatArray
from deckland.camera import PinholeCamera
from deckland.sim.config import GimbalMode, SimConfig
from deckland.sim.deck import DeckGeometry
from deckland.sim.sensors import laser_directions_b
from deckland.sim.velocity_response import RESPONSE_FIGURES
from deckland.sim.world import Track


@dataclass(frozen=True)
class StaticKnowledge:
    """Calibration and map.

    Attributes:
        camera: Camera intrinsics.
        b_t_c_m: (3,) camera optical centre in the body frame, metres.
        gimbal_mode: Stabilised gimbal or fixed camera.
        fixed_pitch_rad: Mount pitch of a fixed camera (positive down), radians.
        laser_directions_b: (3, 3) unit directions (rows: down, left, right) in the body frame.
        laser_tilt_rad: Roll of the side lasers, radians.
        b_t_l_m: (3,) laser origin in the body frame, metres.
        track: The road map (centreline of the figure 8).
        road_width_m: Road width, metres.
        deck: Published deck dimensions (height above ground included).
        control_hz: Rate at which the controller is called.
        camera_hz: Camera frame rate.
        max_horizontal_speed_mps: Vehicle limit, m/s.
        max_vertical_speed_mps: Vehicle limit, m/s.
        max_yaw_rate_radps: Vehicle limit, rad/s.
        velocity_response_tau_s: 63 % rise time of the vehicle's velocity-step response, s.
        velocity_response_gain: Settled velocity per unit set-point of that response.
    """

    camera: PinholeCamera
    b_t_c_m: tuple[float, float, float]
    gimbal_mode: GimbalMode
    fixed_pitch_rad: float
    laser_directions_b: FloatArray
    laser_tilt_rad: float
    b_t_l_m: tuple[float, float, float]
    track: Track
    road_width_m: float
    deck: DeckGeometry
    control_hz: float
    camera_hz: float
    max_horizontal_speed_mps: float
    max_vertical_speed_mps: float
    max_yaw_rate_radps: float
    velocity_response_tau_s: float = 0.49
    velocity_response_gain: float = 1.0


#: Spacing of the road map's points handed to a mission, metres (on the figure 8's 18 m curves
#: the chords are within 7 mm of the arcs).
ROAD_MAP_SPACING_M = 1.0


def road_map_points(track: Track) -> tuple[tuple[float, float], ...]:
    """The track's centreline as a mission's road map (``MissionConfig.road_map_w_m``), ENU.

    Only a closed track (the figure 8, the MBZIRC arena's known map) is handed over; on the
    endless highway the mission follows the deck's own track (empty: no map).
    """
    if not track.closed:
        return ()
    pts = track.sample(ROAD_MAP_SPACING_M)
    return tuple((float(x), float(y)) for x, y in pts[:, :2])


def static_knowledge(config: SimConfig) -> StaticKnowledge:
    """What the mission may know about a simulated scenario before it flies."""
    return StaticKnowledge(
        camera=config.camera.camera,
        b_t_c_m=config.camera.b_t_c_m,
        gimbal_mode=config.gimbal.mode,
        fixed_pitch_rad=config.gimbal.fixed_pitch_rad,
        laser_directions_b=laser_directions_b(config.lasers.tilt_rad),
        laser_tilt_rad=config.lasers.tilt_rad,
        b_t_l_m=config.lasers.b_t_l_m,
        track=Track.from_config(config.world),
        road_width_m=config.world.road_width_m,
        deck=config.truck.deck,
        control_hz=config.control_hz,
        camera_hz=config.camera.rate_hz,
        max_horizontal_speed_mps=config.multirotor.max_horizontal_speed_mps,
        max_vertical_speed_mps=config.multirotor.max_vertical_speed_mps,
        max_yaw_rate_radps=config.multirotor.max_yaw_rate_radps,
        velocity_response_tau_s=RESPONSE_FIGURES[config.multirotor.velocity_response].rise_time_s,
        velocity_response_gain=RESPONSE_FIGURES[config.multirotor.velocity_response].steady_gain,
    )
