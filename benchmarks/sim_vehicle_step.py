"""The simulated vehicle's answer to a 2 m/s velocity step from hover, per dialect.

Steps the MAVLink-free core (autopilot + world, fake time, set-points at 30 Hz in OFFBOARD /
GUIDED, the simulator's command latency included) and prints the true velocity after 0.5, 1,
2, 4 and 8 s beside issue 9's SITL measurements.

Run: .venv/bin/python benchmarks/sim_vehicle_step.py
"""

from __future__ import annotations

import sys

from deckland.adapters.sim_vehicle.dialect import ARDUPILOT, PX4, DialectSpec
from deckland.adapters.sim_vehicle.session import make_autopilot
from deckland.adapters.sim_vehicle.world import StartMode, VehicleWorld
from deckland.eval.trial import build_setup
from deckland.sim.config import load_sim_config

MEASURED = {"ardupilot": (0.39, 1.48, 1.90, 2.01, None), "px4": (0.62, 1.20, 1.53, 1.74, 1.88)}
TIMES_S = (0.5, 1.0, 2.0, 4.0, 8.0)


def step(spec: DialectSpec) -> list[float]:
    """True north velocity after each of :data:`TIMES_S` of a 2 m/s step, m/s."""
    setup = build_setup(load_sim_config(multirotor__velocity_response=spec.velocity_response))
    ap = make_autopilot(spec, StartMode.HOVERING)
    w = VehicleWorld(setup, 0, ap, start=StartMode.HOVERING)
    ap.hold_here(w.estimated_state())

    def fly(until_s: float, v: float) -> None:
        t = w.t_s
        while t < until_s - 1e-9:
            t = min(until_s, t + 1.0 / 30.0)
            ap.setpoint(w.t_s, 1, 1479, (v, 0.0, 0.0), 0.0, 0.0, w.estimated_state())
            w.advance_to(t)

    fly(1.2, 0.0)
    ap.set_mode(w.t_s, 6 if spec is PX4 else 4, 0, w.estimated_state())
    fly(w.t_s + 2.0, 0.0)
    t0 = w.t_s
    out = []
    for tt in TIMES_S:
        fly(t0 + tt, 2.0)
        out.append(w.sim.uav.v[1])
    return out


def main() -> int:
    print("2 m/s step from hover, true velocity (m/s) after " +
          ", ".join(f"{t:g}" for t in TIMES_S) + " s")
    for spec in (ARDUPILOT, PX4):
        got = step(spec)
        want = MEASURED[spec.dialect.value]
        print(f"  {spec.dialect.value:9s} sim-vehicle: " + " ".join(f"{v:5.2f}" for v in got))
        print(f"  {'':9s} SITL:        " + " ".join(
            "  -  " if m is None else f"{m:5.2f}" for m in want))
    return 0


if __name__ == "__main__":
    sys.exit(main())
