"""Stage timings of simulated trials: per-tick CPU time of each stage, p50/p99 by mission state.

Used by ``benchmarks/stages.py`` and ``deckland fly --profile``: a trial is flown with a
:class:`~deckland.sim.stages.StageTimer`, each control tick gets the mission state it ended in,
and the table gives, per state and stage, the median and 99th percentile of the time per tick.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from deckland.eval.trial import TrialRun
from deckland.sim.stages import STAGES, StageTimer

#: Column of the per-tick frame holding the sum of all stages.
TOTAL = "total"


def stage_frame(timer: StageTimer, states: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per control tick: ``state`` and milliseconds per stage plus :data:`TOTAL`.

    Args:
        timer: The timer a trial was flown with.
        states: Mission state of each tick (same length as ``timer.ticks``); None: ``"all"``.

    Raises:
        ValueError: If ``states`` does not have one entry per tick.
    """
    n = len(timer.ticks)
    if states is not None and len(states) != n:
        raise ValueError(f"states: need one per tick ({n}), got {len(states)}")
    data = {s.value: np.array([row[s] for row in timer.ticks]) * 1e3 for s in STAGES}
    df = pd.DataFrame(data)
    df[TOTAL] = df[[s.value for s in STAGES]].sum(axis=1)
    df.insert(0, "state", list(states) if states is not None else ["all"] * n)
    return df


def trial_stage_frame(run: TrialRun, timer: StageTimer) -> pd.DataFrame:
    """:func:`stage_frame` of a flown trial, with the mission state of each tick."""
    df = run.to_dataframe()
    states = df["mission_state"].astype(str).tolist() if "mission_state" in df else None
    if states is not None and len(states) != len(timer.ticks):
        states = None
    return stage_frame(timer, states)


def stage_table(frame: pd.DataFrame, scale: float = 1.0) -> pd.DataFrame:
    """p50 and p99 of each stage's time per tick, by state and over all ticks.

    Args:
        frame: Rows of :func:`stage_frame` (one or more trials concatenated).
        scale: Factor applied to every time (e.g. to the reference core).

    Returns:
        Index ``(state, statistic)`` with ``statistic`` in ``ticks``, ``p50_ms``, ``p99_ms``,
        ``share`` (the stage's fraction of the state's total time); a column per stage and
        :data:`TOTAL`. States appear in order of first occurrence, ``all`` last.
    """
    cols = [s.value for s in STAGES] + [TOTAL]
    groups = [(str(k), g) for k, g in frame.groupby("state", sort=False)]
    groups.append(("all", frame))
    rows = []
    for state, g in groups:
        times = g[cols] * scale
        total = float(times[TOTAL].sum())
        rows.append((state, "ticks", {c: float(len(g)) for c in cols}))
        rows.append((state, "p50_ms", {c: float(np.percentile(times[c], 50)) for c in cols}))
        rows.append((state, "p99_ms", {c: float(np.percentile(times[c], 99)) for c in cols}))
        rows.append((state, "share", {c: float(times[c].sum() / total) if total > 0 else 0.0
                                       for c in cols}))
    idx = pd.MultiIndex.from_tuples([(a, b) for a, b, _ in rows], names=["state", "statistic"])
    return pd.DataFrame([r for _, _, r in rows], index=idx, columns=cols)


def format_stage_table(table: pd.DataFrame) -> str:
    """Plain-text table: per state, ``p50 / p99`` ms of each stage and its share of the time."""
    stages = [c for c in table.columns]
    head = f"{'state':16s} {'ticks':>6s} " + " ".join(f"{c:>17s}" for c in stages)
    lines = [head, "-" * len(head)]
    for state in dict.fromkeys(table.index.get_level_values(0)):
        t = table.loc[state]
        cells = []
        for c in stages:
            share = "" if c == TOTAL else f" {100 * t.loc['share', c]:3.0f}%"
            cells.append(f"{t.loc['p50_ms', c]:6.2f}/{t.loc['p99_ms', c]:6.2f}{share:>5s}")
        lines.append(f"{state:16s} {int(t.loc['ticks', TOTAL]):6d} " + " ".join(
            f"{x:>17s}" for x in cells))
    lines.append("cells: p50/p99 ms per control tick, and the stage's share of the state's time")
    return "\n".join(lines)


def dominant_stage(table: pd.DataFrame, state: str = "all") -> str:
    """The stage with the largest share of the time in ``state``."""
    row = table.xs((state, "share"))
    share = pd.Series(row, dtype=float).drop(TOTAL)
    return str(share.idxmax())
