"""Artifacts of one flight: ``report.png``, ``camera.mp4`` and the per-tick Parquet log."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from deckland.eval.trial import TrialRun
from deckland.messages import DeckDetection

log = logging.getLogger(__name__)

#: Mission states in timeline order (colours follow this order).
_STATE_ORDER = (
    "goto_hover",
    "wait_for_vehicle",
    "catch_up",
    "servo",
    "blind_final",
    "touchdown",
    "landed",
    "abort",
    "failed",
)


def write_log(run: TrialRun, path: str | Path) -> Path:
    """The per-tick log (truth, observations, commands, mission telemetry) as Parquet."""
    p = Path(path)
    run.to_dataframe().to_parquet(p, index=False)
    return p


def write_report_png(run: TrialRun, path: str | Path) -> Path:
    """Top view, altitude, commanded vs actual velocity, feature error and state timeline.

    Drawn on a bare Agg :class:`~matplotlib.figure.Figure` (no pyplot state, no backend
    switch) with fixed margins instead of ``tight_layout`` (whose text-extent passes cost as
    much as the drawing), series longer than :data:`MAX_PLOT_POINTS` decimated.
    """
    from deckland.sim.world import Track

    df = _decimate(run.to_dataframe(), MAX_PLOT_POINTS)
    t = df["t_s"].to_numpy()
    fig, axes = _report_figure()
    ax = axes[0, 0]
    track = Track.from_config(run.setup.sim.world)
    pts = track.sample(0.5)
    ax.plot(pts[:, 0], pts[:, 1], color="0.8", lw=6, label="road")
    ax.plot(df["truck_x_m"], df["truck_y_m"], color="tab:orange", label="vehicle")
    ax.plot(df["uav_x_m"], df["uav_y_m"], color="tab:blue", label="UAV")
    hp = run.setup.mission.hover_point_w_m
    ax.plot(*hp, "k+", ms=12, label="hover point")
    xs = np.concatenate([df["uav_x_m"], df["truck_x_m"]])
    ys = np.concatenate([df["uav_y_m"], df["truck_y_m"]])
    pad = 8.0
    ax.set_xlim(xs.min() - pad, xs.max() + pad)
    ax.set_ylim(ys.min() - pad, ys.max() + pad)
    ax.set_aspect("equal")
    _labels(ax, "top view (ENU)", "x east (m)", "y north (m)")

    ax = axes[0, 1]
    ax.plot(t, df["uav_z_m"], label="UAV height (truth)")
    ax.plot(t, df["deck_z_m"], label="deck height")
    ax.plot(t, df["odom_z_m"], ls=":", label="UAV height (odometry)")
    _labels(ax, "altitude", "t (s)", "z (m)")

    _plot_velocity(axes[1, 0], t, df, df["uav_yaw_rad"].to_numpy(), df["uav_vx_mps"].to_numpy(),
                   df["uav_vy_mps"].to_numpy(), df["uav_vz_mps"].to_numpy(), "actual")
    axes[1, 0].plot(t, df["truck_speed_mps"], color="tab:orange", lw=1, label="vehicle speed")
    axes[1, 0].legend(fontsize=7, ncol=2)
    _plot_mission_panels(axes, t, df)

    r = run.result
    fig.suptitle(
        f"deckland fly: {r.outcome.value}, time to land {_fmt(r.time_to_land_s)} s, "
        f"offset {_fmt(r.touchdown_offset_m)} m, seed {r.seed}, "
        f"vehicle {r.truck_speed_mps * 3.6:.1f} km/h"
    )
    return _save(fig, path)


def _report_figure() -> tuple[Any, Any]:
    """The 3x2 report figure on a bare Agg canvas with fixed margins."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 11))
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2)
    fig.subplots_adjust(left=0.115, right=0.98, bottom=0.05, top=0.93, wspace=0.22, hspace=0.32)
    return fig, axes


def _labels(ax: Any, title: str, xlabel: str, ylabel: str | None = None,
            legend_size: float | None = 8) -> None:
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    if legend_size is not None:
        ax.legend(fontsize=legend_size)


def _plot_velocity(ax: Any, t: np.ndarray, df: pd.DataFrame, yaw_rad: np.ndarray,
                   vx_w: np.ndarray, vy_w: np.ndarray, vz_w: np.ndarray, source: str) -> None:
    """Commanded vs measured velocity in the heading frame (the frame commands are given in)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    for name, act, colour in (
        ("vx", c * vx_w + s * vy_w, "tab:blue"),
        ("vy", -s * vx_w + c * vy_w, "tab:green"),
        ("vz", vz_w, "tab:red"),
    ):
        cmd = f"cmd_{name}_mps"
        if cmd in df:
            ax.plot(t, df[cmd], color=colour, ls="--", lw=1, label=f"{name} commanded")
        ax.plot(t, act, color=colour, lw=1.5, label=f"{name} {source}")
    _labels(ax, "velocity in the heading frame", "t (s)", "m/s", legend_size=None)


def _plot_mission_panels(axes: Any, t: np.ndarray, df: pd.DataFrame) -> None:
    """Feature error, state timeline and lidar ranges (the panels both reports share)."""
    ax = axes[1, 1]
    if "mission_feature_error_norm" in df:
        ax.plot(t, df["mission_feature_error_norm"], color="tab:purple")
    _labels(ax, "IBVS feature error ||s - s*|| (normalized)", "t (s)", legend_size=None)

    ax = axes[2, 0]
    if "mission_state" in df:
        codes = df["mission_state"].map({st: i for i, st in enumerate(_STATE_ORDER)})
        ax.step(t, codes, where="post", color="k")
        ax.set_yticks(range(len(_STATE_ORDER)), _STATE_ORDER)
    _labels(ax, "mission state", "t (s)", legend_size=None)

    ax = axes[2, 1]
    for name in ("down", "left", "right"):
        if f"laser_{name}_m" in df:
            ax.plot(t, df[f"laser_{name}_m"], lw=1, label=f"laser {name}")
    _labels(ax, "lidar ranges", "t (s)", "m")


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    fig.savefig(p, dpi=90, pil_kwargs={"compress_level": 1})
    return p


#: Longest series ``report.png`` plots; longer logs keep every k-th row (and state changes).
MAX_PLOT_POINTS = 2000


def _decimate(df: pd.DataFrame, max_points: int) -> pd.DataFrame:
    """Every k-th row, so that about ``max_points`` remain.

    The last row and the rows on both sides of every mission-state change are kept, so the
    state timeline stays exact.
    """
    n = len(df)
    if n <= max_points:
        return df
    keep = np.zeros(n, dtype=bool)
    keep[:: math.ceil(n / max_points)] = True
    keep[-1] = True
    if "mission_state" in df:
        st = df["mission_state"].to_numpy()
        change = np.flatnonzero(st[1:] != st[:-1]) + 1
        keep[change] = True
        keep[np.maximum(change - 1, 0)] = True
    return df.loc[keep].reset_index(drop=True)


def _fmt(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.2f}"


def _draw_detection(img: np.ndarray, det: DeckDetection) -> None:
    centre = (float(det.center_px[0]) - 0.5, float(det.center_px[1]) - 0.5)
    axes = (float(det.axes_px[0]), float(det.axes_px[1]))
    cv2.ellipse(img, (centre, axes, float(det.angle_deg)), (0, 255, 0), 2)
    for x, y in det.features_px[1:]:
        cv2.circle(img, (round(x - 0.5), round(y - 0.5)), 3, (0, 200, 255), -1)
    cv2.circle(img, (round(centre[0]), round(centre[1])), 3, (0, 0, 255), -1)


def write_video(run: TrialRun, path: str | Path, fps: float | None = None) -> Path | None:
    """The camera view with the detection and the mission state overlaid, as MP4.

    Returns:
        The path, or None if the run recorded no frames or OpenCV cannot encode MP4 here.
    """
    if not run.sim.video:
        return None
    p = Path(path)
    h, w = run.sim.video[0][1].shape[:2]
    rate = fps if fps is not None else run.setup.sim.camera.rate_hz
    writer = cv2.VideoWriter(str(p), cv2.VideoWriter.fourcc(*"mp4v"), rate, (w, h))
    if not writer.isOpened():
        log.warning("OpenCV cannot write MP4 here; no camera video")
        return None
    dets = {round(d.t_s * 1e6): d for d in run.detections}
    log_df = pd.DataFrame(run.mission_log)
    tick_t = log_df["mission_t_s"].to_numpy() if len(log_df) else np.zeros(0)
    latency = run.setup.sim.camera.latency_s
    try:
        for t_s, gray in run.sim.video:
            img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
            det = dets.get(round(t_s * 1e6))
            if det is not None:
                _draw_detection(img, det)
            state = ""
            if len(tick_t):
                i = int(np.searchsorted(tick_t, t_s + latency, side="right")) - 1
                state = str(log_df["mission_state"].iloc[max(i, 0)])
            label = f"t={t_s:5.2f}s  {state}"
            cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3)
            cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
            writer.write(img)
    finally:
        writer.release()
    return p


def write_telemetry_report_png(
    df: pd.DataFrame,
    path: str | Path,
    *,
    title: str,
    hover_point_w_m: tuple[float, float] | None = None,
) -> Path:
    """``report.png`` from a per-tick telemetry log alone (no simulator truth).

    For flights outside the simulator (``deckland fly --connect``): the same panels as
    :func:`write_report_png` drawn from the observation (``odom_*``, ``laser_*``), command
    (``cmd_*``) and ``mission_*`` columns.
    """
    df = _decimate(df, MAX_PLOT_POINTS)

    def col(name: str) -> np.ndarray:
        return df[name].to_numpy(dtype=float) if name in df else np.full(len(df), np.nan)

    t = col("t_s")
    fig, axes = _report_figure()
    ax = axes[0, 0]
    ax.plot(col("odom_x_m"), col("odom_y_m"), color="tab:blue", label="UAV (odometry)")
    if hover_point_w_m is not None:
        ax.plot(*hover_point_w_m, "k+", ms=12, label="hover point")
    ax.set_aspect("equal", adjustable="datalim")
    _labels(ax, "top view (ENU, the autopilot's local origin)", "x east (m)", "y north (m)")

    ax = axes[0, 1]
    ax.plot(t, col("odom_z_m"), label="UAV height (odometry)")
    ax.plot(t, col("mission_height_above_deck_m"), ls=":", label="height above deck (mission)")
    _labels(ax, "altitude", "t (s)", "m")

    _plot_velocity(axes[1, 0], t, df, col("odom_yaw_rad"), col("odom_vx_mps"),
                   col("odom_vy_mps"), col("odom_vz_mps"), "odometry")
    axes[1, 0].legend(fontsize=7, ncol=2)
    _plot_mission_panels(axes, t, df)
    fig.suptitle(title)
    return _save(fig, path)
