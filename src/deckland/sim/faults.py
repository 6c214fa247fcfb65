"""Fault injection in the simulator's sensor and actuator models (never in the mission).

A :class:`FaultSpec` names one fault (:class:`FaultName`), when it starts, how long it lasts and
its parameters (units in their names). A :class:`FaultInjector` applies it inside the simulator:
to the odometry and laser readings the sensors produce, to the camera frames (drop, freeze,
time stamps, pixel post-processes), to the command delay line, to the wind the multirotor flies
in and to the gimbal's motion. The mission sees only the faulty observations.

When a fault starts (:class:`FaultAnchor`): by default ``start_s`` seconds after the deck's
centre first projects inside the camera image (the simulator knows the truth; the mission's
first detection follows within a frame or two), so that a fault sampled with ``start_s`` in
``[0, START_DELAY_MAX_S]`` falls between the first detection and the touchdown of a typical
landing (4.8 s median). ``SIM_START`` makes ``start_s`` an absolute simulated time (tests).

Every random draw of a fault (its parameters in :func:`sample_fault`, the time-stamp jitter and
laser spikes while it is active) comes from an injected generator derived from the trial seed,
and the draws made while the fault is active are made whatever the mission reads, so a trial
stays a pure function of ``(scenario, fault, seed)``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from deckland._validate import FloatArray
from deckland.messages import CameraFrame, Odometry

log = logging.getLogger(__name__)

#: Largest sampled delay of a fault's start after its anchor, seconds.
START_DELAY_MAX_S = 4.0


class FaultName(Enum):
    """The injectable faults (the ``fault_name`` column and ``--fault`` values)."""

    CAMERA_FREEZE = "camera_freeze"
    BLACK_FRAMES = "black_frames"
    OVEREXPOSED_FRAMES = "overexposed_frames"
    FRAME_DROP_BURST = "frame_drop_burst"
    FRAME_TIME_JITTER = "frame_time_jitter"
    LASER_STUCK = "laser_stuck"
    LASER_SPIKES = "laser_spikes"
    LASER_DEAD = "laser_dead"
    ODOM_POSITION_JUMP = "odom_position_jump"
    ODOM_VELOCITY_BIAS = "odom_velocity_bias"
    ODOM_DROPOUT = "odom_dropout"
    ODOM_SLOW_DRIFT = "odom_slow_drift"
    COMPASS_STEP = "compass_step"
    COMMAND_LATENCY_SPIKE = "command_latency_spike"
    WIND_GUST_BURST = "wind_gust_burst"
    DISTRACTOR_DECK = "distractor_deck"
    MOVING_OCCLUDER = "moving_occluder"
    GIMBAL_STUCK = "gimbal_stuck"


class FaultAnchor(Enum):
    """What a fault's ``start_s`` counts from."""

    DECK_IN_VIEW = "deck_in_view"  # the deck's centre first inside the camera image (truth)
    SIM_START = "sim_start"  # simulated time zero


class Detectability(Enum):
    """Whether the mission's inputs let it notice the fault (the report's column)."""

    DETECTABLE = "detectable"  # the observations show it plainly (missing, NaN, absurd)
    OBSERVABLE = "observable"  # consistent-looking values; only a cross-check can reveal it
    UNDETECTABLE = "undetectable"  # indistinguishable from a valid reading


@dataclass(frozen=True)
class FaultInfo:
    """The catalog entry of one fault.

    Attributes:
        description: What the fault does, with its units.
        duration_s: Allowed (and sampled) duration range, seconds.
        params: Allowed (and sampled) range of each parameter (units in the names).
        detectability: What the mission can know of it.
        detect_note: How (or why not), one short phrase for the report.
    """

    description: str
    duration_s: tuple[float, float]
    params: dict[str, tuple[float, float]] = field(default_factory=dict)
    detectability: Detectability = Detectability.OBSERVABLE
    detect_note: str = ""


_PI = math.pi
CATALOG: dict[FaultName, FaultInfo] = {
    FaultName.CAMERA_FREEZE: FaultInfo(
        "the camera repeats the last good frame (new time stamps, same pixels)", (0.5, 3.0),
        detectability=Detectability.OBSERVABLE,
        detect_note="identical pixels under new stamps; the deck stops moving in the image"),
    FaultName.BLACK_FRAMES: FaultInfo(
        "frames read black (grey level grey_level)", (0.2, 2.0), {"grey_level": (0.0, 20.0)},
        Detectability.DETECTABLE, "no deck in a black image: seen as the deck lost"),
    FaultName.OVEREXPOSED_FRAMES: FaultInfo(
        "frames overexposed: pixel values times gain, saturating", (0.2, 2.0),
        {"gain": (3.0, 8.0)}, Detectability.DETECTABLE,
        "the pattern saturates: seen as the deck lost"),
    FaultName.FRAME_DROP_BURST: FaultInfo(
        "no camera frame arrives", (0.2, 2.0), {}, Detectability.DETECTABLE,
        "frames stop arriving"),
    FaultName.FRAME_TIME_JITTER: FaultInfo(
        "frame time stamps get Gaussian jitter of jitter_sigma_s", (1.0, 5.0),
        {"jitter_sigma_s": (0.01, 0.1)}, Detectability.OBSERVABLE,
        "stamps out of step with arrival; non-monotonic at large jitter"),
    FaultName.LASER_STUCK: FaultInfo(
        "the down laser repeats its reading at the onset (stuck_value_m if it had none)",
        (1.0, 5.0), {"stuck_value_m": (0.5, 10.0)}, Detectability.OBSERVABLE,
        "a constant range while the barometer and odometry descend"),
    FaultName.LASER_SPIKES: FaultInfo(
        "each laser reading is a short spurious return with probability spike_probability",
        (0.5, 2.0), {"spike_probability": (0.2, 0.8)}, Detectability.OBSERVABLE,
        "ranges jump against the barometer; single spikes look like the deck edge"),
    FaultName.LASER_DEAD: FaultInfo(
        "the down laser returns nothing (NaN)", (10.0, 30.0), {}, Detectability.DETECTABLE,
        "no return at all"),
    FaultName.ODOM_POSITION_JUMP: FaultInfo(
        "GPS glitch: the odometry position jumps by jump_m horizontally (direction_rad, ENU)",
        (1.0, 5.0), {"jump_m": (1.0, 5.0), "direction_rad": (-_PI, _PI)},
        Detectability.OBSERVABLE, "a position step with no matching velocity"),
    FaultName.ODOM_VELOCITY_BIAS: FaultInfo(
        "the odometry velocity gets a horizontal bias of bias_mps (direction_rad, ENU)",
        (1.0, 5.0), {"bias_mps": (0.3, 1.0), "direction_rad": (-_PI, _PI)},
        Detectability.OBSERVABLE, "velocity disagrees with the image motion of the deck"),
    FaultName.ODOM_DROPOUT: FaultInfo(
        "no odometry message arrives", (0.3, 2.0), {}, Detectability.DETECTABLE,
        "stale odometry time stamps (timeout)"),
    FaultName.ODOM_SLOW_DRIFT: FaultInfo(
        "the odometry position drifts at drift_rate_mps horizontally (direction_rad, ENU)",
        (5.0, 30.0), {"drift_rate_mps": (0.05, 0.2), "direction_rad": (-_PI, _PI)},
        Detectability.UNDETECTABLE,
        "looks like GPS drift; no independent position reference on board"),
    FaultName.COMPASS_STEP: FaultInfo(
        "the odometry yaw steps by step_rad", (2.0, 10.0), {"step_rad": (-0.35, 0.35)},
        Detectability.OBSERVABLE, "heading disagrees with the direction of flight"),
    FaultName.COMMAND_LATENCY_SPIKE: FaultInfo(
        "commands reach the vehicle extra_latency_s later", (0.5, 3.0),
        {"extra_latency_s": (0.1, 0.5)}, Detectability.OBSERVABLE,
        "the response lags the command (no acknowledgement on the link)"),
    FaultName.WIND_GUST_BURST: FaultInfo(
        "a horizontal gust of gust_mps from direction_rad (ENU, blowing towards)", (1.0, 2.0),
        {"gust_mps": (5.0, 10.0), "direction_rad": (-_PI, _PI)}, Detectability.OBSERVABLE,
        "the vehicle drifts against its commands"),
    FaultName.DISTRACTOR_DECK: FaultInfo(
        "a second deck pattern painted on the ground along_m ahead of where the deck is at the "
        "fault's start and lateral_m to its left (beside the truck's lane: the deck passes it)",
        (2.0, 6.0), {"along_m": (2.0, 8.0), "lateral_m": (-3.0, 3.0)}, Detectability.OBSERVABLE,
        "a second deck-like ellipse; only its motion against the first tells"),
    FaultName.MOVING_OCCLUDER: FaultInfo(
        "a dark blob (bird or shadow) of size_frac deck diameters crosses the deck in the "
        "image along direction_rad, dimming by darkness", (0.5, 2.0),
        {"size_frac": (0.3, 1.5), "darkness": (0.3, 0.8), "direction_rad": (-_PI, _PI)},
        Detectability.DETECTABLE, "the pattern is partly hidden: seen as the deck lost"),
    FaultName.GIMBAL_STUCK: FaultInfo(
        "the gimbal holds its pitch whatever it is commanded (its encoder still reads true)",
        (1.0, 5.0), {}, Detectability.OBSERVABLE,
        "reported pitch stops following the command"),
}


def fault_names() -> list[str]:
    """The known fault names, in catalog order (the campaign's round-robin order)."""
    return [f.value for f in FaultName]


def parse_fault_name(name: object) -> FaultName:
    """A :class:`FaultName` from its value.

    Raises:
        ValueError: If ``name`` names no fault (the message lists the known ones).
    """
    if isinstance(name, FaultName):
        return name
    try:
        return FaultName(name)
    except ValueError:
        raise ValueError(
            f"fault: unknown fault {name!r} (known: {', '.join(fault_names())})"
        ) from None


def _check_range(fault: FaultName, key: str, value: object, lo: float, hi: float) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TypeError(f"fault {fault.value}: {key} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"fault {fault.value}: {key}={value!r} outside [{lo:g}, {hi:g}]")
    return v


@dataclass(frozen=True)
class FaultSpec:
    """One fault of one trial.

    Attributes:
        name: Which fault (a string is converted; an unknown one raises).
        start_s: Start, seconds after the anchor (``[0, 120]``).
        duration_s: Duration, seconds (within the catalog's range for the fault).
        params: ``(name, value)`` pairs, exactly the catalog's parameters, each within range.
        anchor: What ``start_s`` counts from.

    Raises:
        ValueError: On an unknown fault or parameter, a missing parameter, or a value out of
            range (the message names the fault, the field and the value).
    """

    name: FaultName
    start_s: float
    duration_s: float
    params: tuple[tuple[str, float], ...] = ()
    anchor: FaultAnchor = FaultAnchor.DECK_IN_VIEW

    def __post_init__(self) -> None:
        name = parse_fault_name(self.name)
        object.__setattr__(self, "name", name)
        info = CATALOG[name]
        object.__setattr__(
            self, "start_s", _check_range(name, "start_s", self.start_s, 0.0, 120.0))
        object.__setattr__(
            self, "duration_s", _check_range(name, "duration_s", self.duration_s, *info.duration_s))
        given = dict(self.params)
        unknown = sorted(set(given) - set(info.params))
        if unknown:
            known = ", ".join(info.params) or "none"
            raise ValueError(
                f"fault {name.value}: unknown parameter {unknown[0]!r} (known: {known})")
        missing = [k for k in info.params if k not in given]
        if missing:
            raise ValueError(f"fault {name.value}: missing parameter {missing[0]!r}")
        checked = tuple(
            (k, _check_range(name, k, given[k], *info.params[k])) for k in info.params)
        object.__setattr__(self, "params", checked)
        object.__setattr__(self, "anchor", FaultAnchor(self.anchor))

    @classmethod
    def make(cls, name: str | FaultName, start_s: float, duration_s: float,
             anchor: FaultAnchor = FaultAnchor.DECK_IN_VIEW, **params: float) -> FaultSpec:
        """Build from keyword parameters.

        Example: ``make("odom_position_jump", 1.0, 2.0, jump_m=3.0, direction_rad=0.0)``.
        """
        return cls(parse_fault_name(name), start_s, duration_s, tuple(params.items()), anchor)

    def param(self, key: str) -> float:
        """The value of parameter ``key``."""
        for k, v in self.params:
            if k == key:
                return v
        raise KeyError(f"fault {self.name.value} has no parameter {key!r}")

    def params_text(self) -> str:
        """``key=value`` pairs for logs and the results table ('' if none)."""
        return ", ".join(f"{k}={v:.4g}" for k, v in self.params)


def sample_fault(name: str | FaultName, rng: np.random.Generator) -> FaultSpec:
    """A fault of kind ``name`` with its start delay, duration and parameters drawn from ``rng``.

    ``start_s`` is uniform in ``[0, START_DELAY_MAX_S]`` after the deck comes into view; the
    duration and each parameter uniform in their catalog ranges, except ``compass_step``'s
    ``step_rad`` (magnitude 0.1-0.35 rad, either sign) and ``distractor_deck``'s ``lateral_m``
    (1.8-3 m to either side: beside the truck, not under it).
    """
    fault = parse_fault_name(name)
    info = CATALOG[fault]
    start = float(rng.uniform(0.0, START_DELAY_MAX_S))
    duration = float(rng.uniform(*info.duration_s))
    params: dict[str, float] = {}
    for key, (lo, hi) in info.params.items():
        if (fault, key) == (FaultName.COMPASS_STEP, "step_rad"):
            params[key] = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.1, hi))
        elif (fault, key) == (FaultName.DISTRACTOR_DECK, "lateral_m"):
            params[key] = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.8, hi))
        else:
            params[key] = float(rng.uniform(lo, hi))
    return FaultSpec(fault, start, duration, tuple(params.items()))


class FrameEffect(Enum):
    """What a camera fault does to a frame now."""

    NONE = "none"
    DROP = "drop"
    FREEZE = "freeze"
    PIXELS = "pixels"  # a post-process of the rendered image


_PIXEL_FAULTS = frozenset({FaultName.BLACK_FRAMES, FaultName.OVEREXPOSED_FRAMES,
                           FaultName.DISTRACTOR_DECK, FaultName.MOVING_OCCLUDER})


class FaultInjector:
    """Applies one fault (or none) to the simulator's sensors and actuators.

    The simulator calls :meth:`observe_deck_in_view` at camera frames until the fault is
    anchored; after that :attr:`start_t_s` / :attr:`end_t_s` hold its window in simulated time.

    Args:
        spec: The fault, or None (every method is then the identity).
        rng: Generator for the draws made while the fault is active (jitter, spikes).
    """

    def __init__(self, spec: FaultSpec | None, rng: np.random.Generator) -> None:
        self.spec = spec
        self._rng = rng
        #: Simulated start and end of the fault, seconds (NaN until anchored).
        self.start_t_s = math.nan
        self.end_t_s = math.nan
        self._stuck_m: float | None = None
        self._frozen: CameraFrame | None = None
        self._last_good: CameraFrame | None = None
        self._announced = (False, False)
        if spec is not None and spec.anchor is FaultAnchor.SIM_START:
            self._anchor(0.0)

    @property
    def name(self) -> FaultName | None:
        """The fault's name (None without a fault)."""
        return None if self.spec is None else self.spec.name

    @property
    def needs_anchor(self) -> bool:
        """Whether the fault waits for the deck to come into view."""
        return self.spec is not None and math.isnan(self.start_t_s)

    def _anchor(self, t_s: float) -> None:
        assert self.spec is not None
        self.start_t_s = t_s + self.spec.start_s
        self.end_t_s = self.start_t_s + self.spec.duration_s
        log.info("fault %s scheduled for t=%.3f-%.3f s (%s)", self.spec.name.value,
                 self.start_t_s, self.end_t_s, self.spec.params_text() or "no parameters")

    def observe_deck_in_view(self, t_s: float, in_view: bool) -> None:
        """Anchor the fault's window the first time the deck is in the camera's view."""
        if in_view and self.needs_anchor:
            self._anchor(t_s)

    def active(self, t_s: float) -> bool:
        """Whether the fault acts at simulated time ``t_s``."""
        return self.spec is not None and self.start_t_s <= t_s < self.end_t_s

    def _is(self, fault: FaultName, t_s: float) -> bool:
        return self.spec is not None and self.spec.name is fault and self.active(t_s)

    def announce(self, t_s: float) -> None:
        """Log the fault's start and end once each (call every control tick)."""
        if self.spec is None or math.isnan(self.start_t_s):
            return
        started, ended = self._announced
        if not started and t_s >= self.start_t_s:
            log.info("fault %s starts at t=%.3f s", self.spec.name.value, t_s)
            started = True
        if started and not ended and t_s >= self.end_t_s:
            log.info("fault %s ends at t=%.3f s", self.spec.name.value, t_s)
            ended = True
        self._announced = (started, ended)

    # --- odometry -------------------------------------------------------------------------

    def drops_odometry(self, t_s: float) -> bool:
        """Whether the odometry message sampled at ``t_s`` is lost."""
        return self._is(FaultName.ODOM_DROPOUT, t_s)

    def odometry(self, t_s: float, odom: Odometry) -> Odometry:
        """The odometry message with the active fault applied (jump, bias, drift, compass)."""
        spec = self.spec
        if spec is None or not self.active(t_s):
            return odom
        f = spec.name
        if f in (FaultName.ODOM_POSITION_JUMP, FaultName.ODOM_SLOW_DRIFT):
            a = spec.param("direction_rad")
            if f is FaultName.ODOM_POSITION_JUMP:
                d = spec.param("jump_m")
            else:
                d = spec.param("drift_rate_mps") * (t_s - self.start_t_s)
            shift = np.array([d * math.cos(a), d * math.sin(a), 0.0])
            return replace(odom, position_w_m=np.asarray(odom.position_w_m) + shift)
        if f is FaultName.ODOM_VELOCITY_BIAS:
            a, b = spec.param("direction_rad"), spec.param("bias_mps")
            bias = np.array([b * math.cos(a), b * math.sin(a), 0.0])
            return replace(odom, velocity_w_mps=np.asarray(odom.velocity_w_mps) + bias)
        if f is FaultName.COMPASS_STEP:
            yaw = math.remainder(odom.yaw_rad + spec.param("step_rad"), 2.0 * math.pi)
            return replace(odom, yaw_rad=yaw)
        return odom

    # --- lasers ---------------------------------------------------------------------------

    def lasers(self, t_s: float, ranges_m: FloatArray, min_range_m: float) -> FloatArray:
        """The laser reading (3,) with the active fault applied (stuck, spikes, dead)."""
        spec = self.spec
        if spec is None:
            return ranges_m
        f = spec.name
        if f is FaultName.LASER_STUCK:
            if not self.active(t_s):
                return ranges_m
            if self._stuck_m is None:
                r0 = float(ranges_m[0])
                self._stuck_m = r0 if math.isfinite(r0) else spec.param("stuck_value_m")
            out = ranges_m.copy()
            out[0] = self._stuck_m
            return out
        if not self.active(t_s):
            return ranges_m
        if f is FaultName.LASER_DEAD:
            out = ranges_m.copy()
            out[0] = math.nan
            return out
        if f is FaultName.LASER_SPIKES:
            u = self._rng.random(6)  # drawn at every reading of the window: deterministic
            out = ranges_m.copy()
            p = spec.param("spike_probability")
            for i in range(3):
                if u[i] < p:
                    out[i] = min_range_m + u[3 + i] * 1.0  # a return within 1 m of the laser
            return out
        return ranges_m

    # --- camera ---------------------------------------------------------------------------

    def frame_effect(self, t_s: float) -> FrameEffect:
        """What happens to the frame exposed at ``t_s``."""
        spec = self.spec
        if spec is None or not self.active(t_s):
            return FrameEffect.NONE
        if spec.name is FaultName.FRAME_DROP_BURST:
            return FrameEffect.DROP
        if spec.name is FaultName.CAMERA_FREEZE:
            return FrameEffect.FREEZE
        if spec.name in _PIXEL_FAULTS:
            return FrameEffect.PIXELS
        return FrameEffect.NONE

    def frame_stamp(self, t_s: float) -> float:
        """The time stamp the camera puts on the frame exposed at ``t_s`` (jitter)."""
        if not self._is(FaultName.FRAME_TIME_JITTER, t_s):
            return t_s
        assert self.spec is not None
        return t_s + float(self._rng.normal(0.0, self.spec.param("jitter_sigma_s")))

    def frozen_frame(self, t_s: float, frame: CameraFrame) -> CameraFrame:
        """``frame`` as the camera delivers it: frozen to the last good frame while frozen."""
        if self.frame_effect(t_s) is FrameEffect.FREEZE:
            if self._frozen is None:
                self._frozen = self._last_good if self._last_good is not None else frame
            return _SameImage(self._frozen, frame)
        self._last_good = frame
        return frame

    # --- command link, wind, gimbal --------------------------------------------------------

    def extra_command_delay_s(self, t_s: float) -> float:
        """Extra delay of a command sent at ``t_s``, seconds."""
        if not self._is(FaultName.COMMAND_LATENCY_SPIKE, t_s):
            return 0.0
        assert self.spec is not None
        return self.spec.param("extra_latency_s")

    def wind(self, t_s: float, wind_w_mps: tuple[float, float, float]
             ) -> tuple[float, float, float]:
        """The wind (ENU, m/s) the multirotor flies in at ``t_s``, with a gust burst."""
        if not self._is(FaultName.WIND_GUST_BURST, t_s):
            return wind_w_mps
        assert self.spec is not None
        g, a = self.spec.param("gust_mps"), self.spec.param("direction_rad")
        return (wind_w_mps[0] + g * math.cos(a), wind_w_mps[1] + g * math.sin(a), wind_w_mps[2])

    def gimbal_stuck(self, t_s: float) -> bool:
        """Whether the gimbal ignores its command at ``t_s``."""
        return self._is(FaultName.GIMBAL_STUCK, t_s)


class _SameImage(CameraFrame):
    """A frame with another frame's pixels (read lazily) and its own stamp and counter."""

    def __init__(self, source: CameraFrame, frame: CameraFrame) -> None:
        object.__setattr__(self, "_source", source)
        object.__setattr__(self, "t_s", frame.t_s)
        object.__setattr__(self, "gimbal", frame.gimbal)
        object.__setattr__(self, "seq", frame.seq)

    @property
    def image(self) -> np.ndarray:
        """The source frame's pixels."""
        src: CameraFrame = self.__dict__["_source"]
        return src.image
