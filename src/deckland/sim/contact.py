"""Touchdown and collision rules.

Each physics step the four landing-gear feet and the body disc (propellers) are checked:

* a foot reaching a surface ends the flight: if all four feet are over the deck and the
  velocity relative to the deck is below ``max_vertical_speed_mps`` vertically and
  ``max_horizontal_speed_mps`` horizontally -> ``LANDED`` (magnets hold); on the deck but faster
  -> ``CRASHED`` (``HARD_TOUCHDOWN``); some feet over the deck's edge -> ``CRASHED``
  (``DECK_EDGE``: it tips over); on the cab or chassis -> ``CRASHED`` (``TRUCK_BODY``); on the
  ground slower than ``max_ground_speed_mps`` -> ``LANDED_OFF_DECK``, faster -> ``CRASHED``
  (``GROUND_IMPACT``);
* the body disc (radius ``body_radius_m``, +-0.1 m thick) touching a truck box other than the
  deck plate -> ``CRASHED`` (``TRUCK_BODY``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from deckland._validate import FloatArray
from deckland.sim.config import ContactConfig, MultirotorConfig, TruckConfig
from deckland.sim.truck import Box, TruckState


class ContactOutcome(Enum):
    """How a flight ended."""

    NONE = "none"
    LANDED = "landed"
    CRASHED = "crashed"
    LANDED_OFF_DECK = "landed_off_deck"


class CrashCause(Enum):
    """Why a flight ended in a crash (``NONE`` otherwise)."""

    NONE = "none"
    GROUND_IMPACT = "ground_impact"
    TRUCK_BODY = "truck_body"
    HARD_TOUCHDOWN = "hard_touchdown"
    DECK_EDGE = "deck_edge"


@dataclass(frozen=True)
class ContactEvent:
    """A touchdown or collision.

    Attributes:
        outcome: Landed, crashed or landed off the deck.
        cause: Crash cause (``NONE`` unless crashed).
        offset_m: Horizontal distance from the UAV centre to the deck centre, metres.
        rel_vertical_speed_mps: Vertical speed relative to the surface (positive down), m/s.
        rel_horizontal_speed_mps: Horizontal speed relative to the surface, m/s.
    """

    outcome: ContactOutcome
    cause: CrashCause
    offset_m: float
    rel_vertical_speed_mps: float
    rel_horizontal_speed_mps: float

    @property
    def rel_speed_mps(self) -> float:
        """Magnitude of the relative velocity at contact, m/s."""
        return math.hypot(self.rel_vertical_speed_mps, self.rel_horizontal_speed_mps)


def _feet_b(cfg: MultirotorConfig) -> FloatArray:
    s, d = cfg.leg_half_span_m, cfg.leg_depth_m
    return np.array([[s, s, -d], [-s, s, -d], [-s, -s, -d], [s, -s, -d]])


class ContactChecker:
    """Evaluates the contact rules each physics step.

    Args:
        contact: Speed limits.
        vehicle: UAV geometry (feet, body radius).
        truck: Truck geometry (deck position).
        boxes: Truck boxes (:func:`deckland.sim.truck.truck_boxes`).
    """

    def __init__(self, contact: ContactConfig, vehicle: MultirotorConfig, truck: TruckConfig,
                 boxes: tuple[Box, ...]) -> None:
        self.contact = contact
        self.vehicle = vehicle
        self.truck_cfg = truck
        self.boxes = boxes
        self.feet_b = _feet_b(vehicle)
        self._body_boxes = tuple(b for b in boxes if b.name != "deck")
        self._reach = vehicle.body_radius_m + vehicle.leg_depth_m + 3.0

    def check(self, position_w_m: FloatArray, velocity_w_mps: FloatArray, w_R_b: FloatArray,
              truck: TruckState | None) -> ContactEvent | None:
        """The contact event at this state, or None while flying freely."""
        p = position_w_m
        lowest = p[2] - self.vehicle.leg_depth_m - self.vehicle.leg_half_span_m
        near_truck = truck is not None and math.hypot(
            p[0] - truck.position_w_m[0], p[1] - truck.position_w_m[1]) < self._reach
        if lowest > 0.05 and (not near_truck or lowest > self.truck_cfg.deck.height_m + 0.05):
            return None  # fast path: well clear of everything
        feet = p + self.feet_b @ w_R_b.T
        deck = self.truck_cfg.deck
        if truck is not None and near_truck:
            ft = truck.to_truck(feet)
            ct = truck.to_truck(p)
            dx = self.truck_cfg.deck_center_x_m
            offset = math.hypot(ct[0] - dx, ct[1])
            # body disc against the chassis/cab/posts/wheels
            r = self.vehicle.body_radius_m
            for box in self._body_boxes:
                qx = min(max(ct[0], box.lo_t_m[0]), box.hi_t_m[0])
                qy = min(max(ct[1], box.lo_t_m[1]), box.hi_t_m[1])
                if (math.hypot(ct[0] - qx, ct[1] - qy) < r and ct[2] - 0.1 < box.hi_t_m[2]
                        and ct[2] + 0.1 > box.lo_t_m[2]):
                    return self._event(ContactOutcome.CRASHED, CrashCause.TRUCK_BODY, offset,
                                       velocity_w_mps, truck.point_velocity_w(p))
            on_deck = [deck.contains_d(f[0] - dx, f[1]) for f in ft]
            touching_deck = any(
                od and f[2] <= deck.height_m and f[2] >= deck.height_m - 0.5
                for od, f in zip(on_deck, ft, strict=True))
            if touching_deck:
                rel_v = truck.point_velocity_w(p)
                if not all(on_deck):
                    return self._event(ContactOutcome.CRASHED, CrashCause.DECK_EDGE, offset,
                                       velocity_w_mps, rel_v)
                ev = self._event(ContactOutcome.LANDED, CrashCause.NONE, offset,
                                 velocity_w_mps, rel_v)
                if (ev.rel_vertical_speed_mps > self.contact.max_vertical_speed_mps
                        or ev.rel_horizontal_speed_mps > self.contact.max_horizontal_speed_mps):
                    return self._event(ContactOutcome.CRASHED, CrashCause.HARD_TOUCHDOWN, offset,
                                       velocity_w_mps, rel_v)
                return ev
            for f in ft:
                for box in self._body_boxes:
                    if (box.lo_t_m[0] <= f[0] <= box.hi_t_m[0]
                            and box.lo_t_m[1] <= f[1] <= box.hi_t_m[1]
                            and box.lo_t_m[2] <= f[2] <= box.hi_t_m[2]):
                        return self._event(ContactOutcome.CRASHED, CrashCause.TRUCK_BODY,
                                           offset, velocity_w_mps, truck.point_velocity_w(p))
        if float(np.min(feet[:, 2])) <= 0.0:
            offset = math.nan
            if truck is not None:
                ct = truck.to_truck(p)
                offset = math.hypot(ct[0] - self.truck_cfg.deck_center_x_m, ct[1])
            ev = self._event(ContactOutcome.LANDED_OFF_DECK, CrashCause.NONE, offset,
                             velocity_w_mps, np.zeros(3))
            lim = self.contact.max_ground_speed_mps
            if ev.rel_vertical_speed_mps > lim or ev.rel_horizontal_speed_mps > lim:
                return self._event(ContactOutcome.CRASHED, CrashCause.GROUND_IMPACT, offset,
                                   velocity_w_mps, np.zeros(3))
            return ev
        return None

    @staticmethod
    def _event(outcome: ContactOutcome, cause: CrashCause, offset: float, v: FloatArray,
               v_surface: FloatArray) -> ContactEvent:
        rel = np.asarray(v, float) - np.asarray(v_surface, float)
        return ContactEvent(outcome, cause, offset, float(-rel[2]), float(math.hypot(rel[0],
                                                                                     rel[1])))
