"""CLI options shared by ``fly`` and ``campaign``: the autopilot's response, onboard latency."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from deckland.sim.velocity_response import VelocityResponse, parse_velocity_response


@dataclass(frozen=True)
class OnboardOptions:
    """The validated options.

    Attributes:
        velocity_response: Velocity-set-point response of the simulated autopilot.
        compute_latency_s: Fixed onboard compute time per frame, s (0: none).
        compute_slowdown: Measured detector CPU time times this, or None.
        compensate_latency: Whether the mission propagates detections to the command time.
    """

    velocity_response: VelocityResponse
    compute_latency_s: float
    compute_slowdown: float | None
    compensate_latency: bool


def add_onboard_arguments(p: argparse.ArgumentParser) -> None:
    """Add the autopilot-response, compute-latency and latency-compensation options."""
    p.add_argument(
        "--autopilot-response",
        metavar="{m100,px4,ardupilot}",
        default="m100",
        help="velocity-set-point response of the simulated autopilot (default m100)",
    )
    p.add_argument(
        "--compute-latency-s",
        type=float,
        help="onboard detector: deliver each detection this long after its frame (fixed, s)",
    )
    p.add_argument(
        "--compute-slowdown",
        type=float,
        help="onboard detector: measured CPU time per frame on a computer K times slower than "
        "the reference core (Canny of 640x360 in 1 ms); 4 = Jetson class",
    )
    p.add_argument(
        "--no-latency-compensation",
        action="store_true",
        help="do not propagate detections from their frame's time to the command's time",
    )


def onboard_options(args: argparse.Namespace) -> OnboardOptions:
    """Validate the options; errors name the option and the value.

    Raises:
        ValueError: On an unknown response, a negative or non-finite latency, a slowdown
            below 1, or both latency options at once.
    """
    response = parse_velocity_response(args.autopilot_response, "--autopilot-response")
    lat = args.compute_latency_s
    if lat is not None and not (math.isfinite(lat) and 0.0 <= lat <= 5.0):
        raise ValueError(f"--compute-latency-s: must be in [0, 5] s, got {lat}")
    k = args.compute_slowdown
    if k is not None and not (math.isfinite(k) and k >= 1.0):
        raise ValueError(f"--compute-slowdown: must be >= 1, got {k}")
    if lat is not None and k is not None:
        raise ValueError("--compute-latency-s and --compute-slowdown: give one of them, not both")
    return OnboardOptions(response, 0.0 if lat is None else float(lat), k,
                          not args.no_latency_compensation)
