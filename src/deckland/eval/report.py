"""Campaign statistics, the Markdown report and its plots.

Reads the one-row-per-trial results of :mod:`deckland.eval.campaign` (columns ``outcome``,
``time_to_land_s``, ``touchdown_offset_m``, ``touchdown_rel_speed_mps``, ``truck_speed_mps``,
``tries``) and compares them with the paper's figures (Keipour et al., Sensors 2022: 5.8-6.5 s
from first detection to touchdown; Tzoumanikas et al. 2018: 7.65 s; Beul et al. 2017: 7.8 s).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

#: Published times from first detection to touchdown, seconds.
PAPER_TIME_BAND_S = (5.8, 6.5)
PEER_TIMES_S = {"Tzoumanikas et al. 2018": 7.65, "Beul et al. 2017": 7.8}
#: Right end of the time-to-land histogram, s (landings after a retry take a lap longer).
HISTOGRAM_MAX_S = 12.0
#: Speed bin width for the success-against-speed table, km/h.
SPEED_BIN_KMH = 5.0


def wilson_interval(
    successes: int, trials: int, z: float = 1.959963984540054
) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _quantiles(values: pd.Series) -> dict[str, float | None]:
    v = values.dropna().to_numpy(dtype=float)
    if v.size == 0:
        return {"median": None, "p10": None, "p90": None}
    return {
        "median": float(np.median(v)),
        "p10": float(np.percentile(v, 10)),
        "p90": float(np.percentile(v, 90)),
    }


def speed_bin_kmh(speed_mps: float) -> float:
    """The centre of the speed bin (km/h) a truck speed falls in."""
    return float(SPEED_BIN_KMH * round(speed_mps * 3.6 / SPEED_BIN_KMH))


def campaign_summary(df: pd.DataFrame) -> dict[str, Any]:
    """The campaign's figures (the ``--json`` object of ``deckland campaign``)."""
    n = len(df)
    landed_mask = df["outcome"] == "landed"
    landed = int(landed_mask.sum())
    by_outcome = {str(k): int(v) for k, v in df["outcome"].value_counts().sort_index().items()}
    by_speed: dict[str, Any] = {}
    if "truck_speed_mps" in df and n:
        bins = df["truck_speed_mps"].map(speed_bin_kmh)
        for b in sorted(bins.unique()):
            sel = bins == b
            k, m = int(landed_mask[sel].sum()), int(sel.sum())
            lo, hi = wilson_interval(k, m)
            by_speed[f"{b:g}"] = {
                "trials": m,
                "landed": k,
                "success_rate": k / m,
                "ci95": [lo, hi],
            }
    times = df.loc[landed_mask, "time_to_land_s"] if "time_to_land_s" in df else pd.Series([])
    lo, hi = wilson_interval(landed, n)
    aborts: dict[str, int] = {}
    if "abort_reasons" in df:
        for reasons in df["abort_reasons"].dropna():
            for r in str(reasons).split(","):
                if r:
                    aborts[r] = aborts.get(r, 0) + 1
    return {
        "trials": n,
        "landed": landed,
        "success_rate": landed / n if n else 0.0,
        "success_ci95": [lo, hi],
        "time_to_land_s": _quantiles(times),
        "by_outcome": by_outcome,
        "by_speed_kmh": by_speed,
        "aborts_by_reason": dict(sorted(aborts.items(), key=lambda kv: (-kv[1], kv[0]))),
    }


def _fmt(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def method_table(results: dict[str, pd.DataFrame]) -> str:
    """Markdown table comparing methods: success, median/p90 time to land, touchdown error."""
    lines = [
        "| method | trials | landed | success (95% CI) | median time (s) | p90 time (s) "
        "| median touchdown offset (m) | median touchdown rel. speed (m/s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, df in results.items():
        s = campaign_summary(df)
        ok = df[df["outcome"] == "landed"]
        off = float(ok["touchdown_offset_m"].median()) if len(ok) else None
        spd = float(ok["touchdown_rel_speed_mps"].median()) if len(ok) else None
        lo, hi = s["success_ci95"]
        lines.append(
            f"| {name} | {s['trials']} | {s['landed']} | {100 * s['success_rate']:.1f}% "
            f"({100 * lo:.1f}-{100 * hi:.1f}) | {_fmt(s['time_to_land_s']['median'])} "
            f"| {_fmt(s['time_to_land_s']['p90'])} | {_fmt(off, 3)} | {_fmt(spd, 3)} |"
        )
    return "\n".join(lines)


#: Mission states in which a UAV still flying at the time limit is safe (hovering or
#: climbing back to the hover point, waiting for a retry).
SAFE_FLYING_STATES = frozenset({"abort", "failed", "wait_for_vehicle", "goto_hover"})


def _mode(values: pd.Series) -> str:
    """The most common value and its share, e.g. ``servo (80%)`` ('n/a' if none)."""
    v = values.dropna()
    v = v[v != "none"]
    if v.empty:
        return "n/a"
    counts = v.value_counts()
    return f"{counts.index[0]} ({100 * counts.iloc[0] / len(v):.0f}%)"


def fault_summary(df: pd.DataFrame) -> list[dict[str, Any]]:
    """Per injected fault: counts of each ending, median time to land, the mission's states.

    Endings: ``landed``; ``safe_aborts`` (the mission gave up and holds, or was still hovering
    or climbing back for a retry at the time limit); ``crashes`` (a crash cause: deck edge,
    hard touchdown, truck body, ground impact); ``off_deck`` (a gentle landing off the deck);
    ``unsafe_timeouts`` (still in a landing state at the time limit); ``errors``.

    Returns:
        One dict per fault in catalog order (empty without a ``fault_name`` column).
    """
    if "fault_name" not in df or df.empty:
        return []
    from deckland.sim.faults import CATALOG, FaultName

    out = []
    for name in [f.value for f in FaultName if f.value in set(df["fault_name"])]:
        d = df[df["fault_name"] == name]
        outcome = d["outcome"]
        cause = d["crash_cause"] if "crash_cause" in d else pd.Series("none", index=d.index)
        crashed = outcome == "crashed"
        state = d["mission_state"] if "mission_state" in d else pd.Series("", index=d.index)
        timeout = outcome == "timeout"
        safe_timeout = timeout & state.isin(SAFE_FLYING_STATES)
        landed = outcome == "landed"
        t = d.loc[landed, "time_to_land_s"].dropna()
        first_try = landed & (d["tries"] <= 1) if "tries" in d else landed
        t1 = d.loc[first_try, "time_to_land_s"].dropna()
        info = CATALOG[FaultName(name)]
        injected = d["fault_injected"].astype(bool) if "fault_injected" in d else landed | ~landed
        out.append({
            "fault": name,
            "trials": len(d),
            "injected": int(injected.sum()),
            "landed": int(landed.sum()),
            "landed_first_try": int(first_try.sum()),
            "safe_aborts": int((outcome == "aborted").sum() + safe_timeout.sum()),
            "crashes": int((crashed & (cause != "none")).sum()),
            "off_deck": int((crashed & (cause == "none")).sum()),
            "unsafe_timeouts": int((timeout & ~safe_timeout).sum()),
            "errors": int((outcome == "error").sum()),
            "median_time_to_land_s": float(t.median()) if len(t) else None,
            "median_first_try_time_to_land_s": float(t1.median()) if len(t1) else None,
            "state_at_start": _mode(d.loc[injected, "fault_state_at_start"])
            if "fault_state_at_start" in d else "n/a",
            "state_at_end": _mode(d.loc[injected, "fault_state_at_end"])
            if "fault_state_at_end" in d else "n/a",
            "detectability": info.detectability.value,
            "detect_note": info.detect_note,
        })
    return out


def fault_table(df: pd.DataFrame) -> str:
    """The per-fault Markdown table of a ``faults`` campaign ('' without faults)."""
    rows = fault_summary(df)
    if not rows:
        return ""
    lines = [
        "| fault | trials | injected | landed (first try) | safe aborts | crashes | off deck "
        "| other | median time to land, s (first tries) | mission state at fault start "
        "| at fault end | can the mission detect it? |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        other = r["unsafe_timeouts"] + r["errors"]
        lines.append(
            f"| {r['fault']} | {r['trials']} | {r['injected']} "
            f"| {r['landed']} ({100 * r['landed'] / r['trials']:.0f}%; {r['landed_first_try']}) "
            f"| {r['safe_aborts']} "
            f"| {r['crashes']} | {r['off_deck']} | {other} "
            f"| {_fmt(r['median_time_to_land_s'])} ({_fmt(r['median_first_try_time_to_land_s'])}) "
            f"| {r['state_at_start']} "
            f"| {r['state_at_end']} | {r['detectability']}: {r['detect_note']} |"
        )
    return "\n".join(lines)


def _fault_section(df: pd.DataFrame) -> list[str]:
    """The report's per-fault section (empty without faults)."""
    table = fault_table(df)
    if not table:
        return []
    return [
        "## Per fault",
        "",
        "Each trial is an outdoor trial plus one fault injected in the simulator's sensors or "
        "actuators, starting 0-4 s after the deck first came into the camera's view (truth). "
        "Safe aborts: the mission gave up and holds, or was hovering or climbing back for a "
        "retry at the time limit; off deck: a gentle landing beside the deck; other: still in "
        "a landing state at the time limit, or an error. Time to land counts from the first "
        "detection (a landing after a retry takes a lap longer). 'injected': the fault started "
        "before the trial ended.",
        "",
        table,
        "",
    ]


def write_campaign_report(df: pd.DataFrame, out_dir: str | Path, title: str) -> Path:
    """Write ``report.md`` and its plots into ``out_dir``; returns the report's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = campaign_summary(df)
    landed = df[df["outcome"] == "landed"]

    fig, ax = plt.subplots(figsize=(6, 4))
    if s["by_speed_kmh"]:
        xs = [float(k) for k in s["by_speed_kmh"]]
        ys = [v["success_rate"] for v in s["by_speed_kmh"].values()]
        cis = [v["ci95"] for v in s["by_speed_kmh"].values()]
        err = np.clip(
            np.array([[y - c[0], c[1] - y] for y, c in zip(ys, cis, strict=True)]).T, 0.0, None
        )  # rounding can put a bound a hair on the wrong side of the rate
        ax.errorbar(xs, ys, yerr=err, fmt="o-", capsize=4)
    ax.set_xlabel("truck speed (km/h)")
    ax.set_ylabel("landed fraction (95% Wilson CI)")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "success_vs_speed.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    times = landed["time_to_land_s"].dropna().to_numpy(dtype=float)
    x_max = HISTOGRAM_MAX_S
    shown = times[times <= x_max]
    if shown.size:
        bins = [0.25 * k for k in range(int(x_max / 0.25) + 1)]
        ax.hist(shown, bins=bins, color="tab:blue", alpha=0.8)
    if times.size > shown.size:
        hidden = times.size - shown.size
        ax.text(
            0.02, 0.95, f"{hidden} landings after a retry (> {x_max:g} s) not shown",
            transform=ax.transAxes, fontsize=8, va="top",
        )
    ax.set_xlim(0.0, x_max)
    ax.axvspan(*PAPER_TIME_BAND_S, color="tab:green", alpha=0.2, label="paper 5.8-6.5 s")
    for (name, t), c in zip(PEER_TIMES_S.items(), ("tab:red", "tab:orange"), strict=True):
        ax.axvline(t, color=c, ls="--", label=f"{name} {t} s")
    ax.set_xlabel("time from first detection to touchdown (s)")
    ax.set_ylabel("trials")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "time_to_land.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    if {"touchdown_dx_m", "touchdown_dy_m"} <= set(df.columns):
        ax.scatter(landed["touchdown_dx_m"], landed["touchdown_dy_m"], s=8)
    ax.add_patch(Rectangle((-0.75, -0.75), 1.5, 1.5, fill=False, color="k", lw=1))
    ax.set_aspect("equal")
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-1.0, 1.0)
    ax.set_xlabel("touchdown offset along the deck's forward axis (m)")
    ax.set_ylabel("touchdown offset, left (m)")
    ax.set_title("touchdown points on the 1.5 m deck")
    fig.tight_layout()
    fig.savefig(out / "touchdown_scatter.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = list(s["by_outcome"])
    ax.bar(names, [s["by_outcome"][k] for k in names], color="tab:gray")
    ax.set_ylabel("trials")
    ax.set_title("outcomes")
    fig.tight_layout()
    fig.savefig(out / "outcomes.png", dpi=110)
    plt.close(fig)

    t = s["time_to_land_s"]
    lo, hi = s["success_ci95"]
    lines = [
        f"# {title}",
        "",
        f"- trials: {s['trials']}, landed: {s['landed']} "
        f"({100 * s['success_rate']:.1f}%, 95% CI {100 * lo:.1f}-{100 * hi:.1f}%)",
        f"- time from first detection to touchdown (landed trials): median {_fmt(t['median'])} s, "
        f"p10 {_fmt(t['p10'])} s, p90 {_fmt(t['p90'])} s "
        f"(paper {PAPER_TIME_BAND_S[0]}-{PAPER_TIME_BAND_S[1]} s; "
        + "; ".join(f"{k} {v} s" for k, v in PEER_TIMES_S.items())
        + ")",
        "- outcomes: " + ", ".join(f"{k} {v}" for k, v in s["by_outcome"].items()),
        "- aborts by reason (every attempt): "
        + (", ".join(f"{k} {v}" for k, v in s["aborts_by_reason"].items()) or "none"),
        "",
        "## Success against speed",
        "",
        "| speed (km/h) | trials | landed | success | 95% CI |",
        "|---|---|---|---|---|",
    ]
    for k, v in s["by_speed_kmh"].items():
        lines.append(
            f"| {k} | {v['trials']} | {v['landed']} | {100 * v['success_rate']:.1f}% "
            f"| {100 * v['ci95'][0]:.1f}-{100 * v['ci95'][1]:.1f}% |"
        )
    lines += ["", *_fault_section(df)]
    lines += [
        "![success against speed](success_vs_speed.png)",
        "![time to land](time_to_land.png)",
        "![touchdown points](touchdown_scatter.png)",
        "![outcomes](outcomes.png)",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# ---------------------------------------------------------------------------------------------
# Success against the vehicle's speed, 5-60 km/h, per method (issue 11)

#: Range of the success-against-speed sweep plot, km/h.
SPEED_SWEEP_KMH = (5.0, 60.0)


def trial_speed_kmh(df: pd.DataFrame) -> pd.Series:
    """Each trial's vehicle speed, km/h.

    The fixed campaign speed (``fixed_speed_kmh``) where set, else the true speed at the first
    detection (``truck_speed_at_detection_mps``), else the nominal speed (``truck_speed_mps``);
    NaN where none is known.
    """
    out = pd.Series(np.nan, index=df.index, dtype=float)
    for col, scale in (("truck_speed_mps", 3.6), ("truck_speed_at_detection_mps", 3.6),
                       ("fixed_speed_kmh", 1.0)):
        if col in df:
            v = pd.to_numeric(df[col], errors="coerce") * scale
            out = v.where(v.notna(), out)
    return out


def success_by_speed(df: pd.DataFrame, bin_kmh: float = SPEED_BIN_KMH) -> pd.DataFrame:
    """Landed fraction per method and speed bin with Wilson 95 % intervals.

    Args:
        df: Campaign results (one row per trial; ``method`` column optional: ``all``).
        bin_kmh: Bin width, km/h; bins are centred on multiples of it.

    Returns:
        Columns ``method``, ``speed_kmh`` (bin centre), ``trials``, ``landed``, ``crashed``,
        ``success_rate``, ``ci_low``, ``ci_high``, sorted by method and speed.
    """
    cols = ["method", "speed_kmh", "trials", "landed", "crashed", "success_rate", "ci_low",
            "ci_high"]
    if not bin_kmh > 0 or not math.isfinite(bin_kmh):
        raise ValueError(f"bin_kmh: must be a positive number, got {bin_kmh}")
    if df.empty:
        return pd.DataFrame(columns=cols)
    speed = trial_speed_kmh(df)
    method = df["method"].astype(str) if "method" in df else pd.Series("all", index=df.index)
    rows = []
    frame = pd.DataFrame({"method": method, "bin": bin_kmh * np.round(speed / bin_kmh),
                          "outcome": df["outcome"].astype(str)}).dropna(subset=["bin"])
    for key, g in frame.groupby(["method", "bin"], sort=True):
        m, b = key
        centre = float(b)  # type: ignore[arg-type]
        k, n = int((g["outcome"] == "landed").sum()), len(g)
        lo, hi = wilson_interval(k, n)
        rows.append([str(m), centre, n, k, int((g["outcome"] == "crashed").sum()), k / n, lo,
                     hi])
    return pd.DataFrame(rows, columns=cols)


def write_speed_sweep(df: pd.DataFrame, out_dir: str | Path, title: str = "") -> Path:
    """Plot landed fraction against vehicle speed, 5-60 km/h, one line per method.

    Writes ``speed_sweep.png`` and ``speed_sweep.md`` (the table) into ``out_dir``; the data
    are the speed bins of :func:`success_by_speed` (5 km/h, Wilson 95 % intervals).

    Returns:
        The path of ``speed_sweep.md``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = success_by_speed(df)
    lo_kmh, hi_kmh = SPEED_SWEEP_KMH
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (m, g) in enumerate(table.groupby("method", sort=True)):
        x = g["speed_kmh"].to_numpy(float) + (i - 0.5) * 0.6  # side by side, not on top
        y = g["success_rate"].to_numpy(float)
        err = np.clip(np.vstack([y - g["ci_low"].to_numpy(float),
                                 g["ci_high"].to_numpy(float) - y]), 0.0, None)
        ax.errorbar(x, y, yerr=err, fmt="o-", capsize=3, label=str(m))
    ax.axvline(15.0, color="tab:green", ls=":", label="paper 15 km/h")
    ax.axvline(50.0, color="tab:red", ls=":", label="Borowczyk et al. 2017: 50 km/h (GPS link)")
    ax.set_xlim(lo_kmh - 2.5, hi_kmh + 2.5)
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel("vehicle speed (km/h, 5 km/h bins)")
    ax.set_ylabel("landed fraction (95% Wilson CI)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out / "speed_sweep.png", dpi=110)
    plt.close(fig)
    lines = [
        "## Success against vehicle speed (5-60 km/h)",
        "",
        "| method | speed (km/h) | trials | landed | crashed | success | 95% CI |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table.to_dict("records"):
        lines.append(
            f"| {r['method']} | {float(r['speed_kmh']):g} | {int(r['trials'])} "
            f"| {int(r['landed'])} | {int(r['crashed'])} | {100 * float(r['success_rate']):.1f}% "
            f"| {100 * float(r['ci_low']):.1f}-{100 * float(r['ci_high']):.1f}% |"
        )
    lines += ["", "![success against speed, per method](speed_sweep.png)", ""]
    path = out / "speed_sweep.md"
    path.write_text("\n".join(lines))
    return path
