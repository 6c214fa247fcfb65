"""Monte Carlo campaigns: seeded trials on local processes or a Dask cluster, resumable.

A campaign is ``n_trials`` calls of a picklable trial function ``fn(trial, seed) -> row`` where
``row`` is a flat ``dict`` of scalars (one Parquet row). Each trial's seed is derived from the
campaign seed and the trial index alone (:func:`trial_seed`), so a trial gives the same row on
any executor, in any order, in any number of workers.

Results stream to disk as trials finish: one small Parquet file per trial under
``OUT/parts/`` (written to a temporary name, then renamed, so a killed campaign never leaves a
half-written part). Re-running the same campaign skips the trials whose parts exist, and
:meth:`ResultStore.consolidate` writes ``OUT/results.parquet`` sorted by trial.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from deckland._validate import positive_int

logger = logging.getLogger(__name__)

Row = dict[str, Any]
TrialFn = Callable[[int, int], Row]

#: Name of the campaign manifest; a resumed campaign must match it.
MANIFEST = "campaign.json"


def trial_seed(campaign_seed: int, trial: int) -> int:
    """The seed of trial ``trial`` of a campaign seeded with ``campaign_seed`` (63-bit int)."""
    if campaign_seed < 0 or trial < 0:
        raise ValueError(f"seed and trial must be >= 0, got seed={campaign_seed}, trial={trial}")
    state = np.random.SeedSequence([campaign_seed, trial]).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))


def _run_one(fn: TrialFn, trial: int, seed: int) -> Row:
    """Run one trial; an exception becomes a row with outcome ``error`` instead of a crash."""
    try:
        row = dict(fn(trial, seed))
    except Exception as exc:  # a failing trial is data, not the end of the campaign
        logger.exception("trial %d (seed %d) failed", trial, seed)
        row = {"outcome": "error", "error": f"{type(exc).__name__}: {exc}"}
    row["trial"] = trial
    row["seed"] = seed
    return row


class Executor(Protocol):
    """Runs trials and yields their rows as they finish (in any order)."""

    def run(self, fn: TrialFn, jobs: Iterable[tuple[int, int]]) -> Iterator[Row]:
        """Yield one row per ``(trial, seed)`` job."""
        ...


@dataclass(frozen=True)
class InlineExecutor:
    """Runs trials one after another in this process (debugging, tests)."""

    def run(self, fn: TrialFn, jobs: Iterable[tuple[int, int]]) -> Iterator[Row]:
        """Yield one row per job, in order."""
        for trial, seed in jobs:
            yield _run_one(fn, trial, seed)


@dataclass(frozen=True)
class LocalExecutor:
    """Runs trials on ``workers`` local processes (one trial per process at a time)."""

    workers: int = 1

    def __post_init__(self) -> None:
        positive_int(self.workers, "workers")

    def run(self, fn: TrialFn, jobs: Iterable[tuple[int, int]]) -> Iterator[Row]:
        """Yield rows as workers finish them; at most ``2 * workers`` trials are in flight."""
        pending: set[Future[Row]] = set()
        job_iter = iter(jobs)
        with ProcessPoolExecutor(max_workers=self.workers) as pool:
            while True:
                while len(pending) < 2 * self.workers:
                    job = next(job_iter, None)
                    if job is None:
                        break
                    pending.add(pool.submit(_run_one, fn, job[0], job[1]))
                if not pending:
                    return
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield fut.result()


@dataclass(frozen=True)
class DaskExecutor:
    """Runs trials on a Dask distributed cluster (extra ``dask``).

    Attributes:
        address: Scheduler address, e.g. ``tcp://127.0.0.1:8786``.
        timeout_s: How long to wait for the scheduler before giving up.
    """

    address: str
    timeout_s: float = 10.0

    def run(self, fn: TrialFn, jobs: Iterable[tuple[int, int]]) -> Iterator[Row]:
        """Yield rows as the cluster finishes them."""
        try:
            from distributed import Client, as_completed
        except ImportError as exc:  # pragma: no cover - depends on the installed extras
            raise ImportError(
                "the Dask executor needs the 'dask' extra: pip install 'deckland[dask]'"
            ) from exc
        try:
            client = Client(self.address, timeout=self.timeout_s)  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError) as exc:
            raise OSError(
                f"scheduler: cannot reach the Dask scheduler at {self.address}: {exc}"
            ) from exc
        try:
            futures = [
                client.submit(_run_one, fn, trial, seed, pure=False, key=f"trial-{trial}-{seed}")
                for trial, seed in jobs
            ]
            for fut in as_completed(futures):  # type: ignore[no-untyped-call]
                yield fut.result()
        finally:
            client.close()  # type: ignore[no-untyped-call]


class ResultStore:
    """Per-trial Parquet parts under ``out_dir/parts`` and the consolidated results file.

    Args:
        out_dir: Campaign folder (created if missing).
        manifest: What defines the campaign (family, method, seed, ...). A folder written by a
            different campaign is refused rather than mixed.
    """

    def __init__(self, out_dir: str | Path, manifest: dict[str, Any]) -> None:
        self.out_dir = Path(out_dir)
        self.parts_dir = self.out_dir / "parts"
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        for stale in self.parts_dir.glob("trial_*.tmp*"):  # left by a killed campaign
            stale.unlink(missing_ok=True)
        path = self.out_dir / MANIFEST
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"out: corrupt campaign manifest {path}: {exc}") from exc
            keys = set(old) | set(manifest)
            differ = sorted(k for k in keys if k != "trials" and old.get(k) != manifest.get(k))
            if differ:
                raise ValueError(
                    f"out: {self.out_dir} holds another campaign (differs in {', '.join(differ)}); "
                    "choose another --out"
                )
        path.write_text(json.dumps(manifest, indent=2, sort_keys=True))

    def _part(self, trial: int) -> Path:
        return self.parts_dir / f"trial_{trial:06d}.parquet"

    def done(self) -> set[int]:
        """Trials whose part file exists and is readable (a corrupt part is redone)."""
        out = set()
        for p in self.parts_dir.glob("trial_*.parquet"):
            try:
                pd.read_parquet(p)
            except Exception:  # corrupt or truncated: redo that trial
                logger.warning("ignoring unreadable part %s", p)
                p.unlink(missing_ok=True)
                continue
            out.add(int(p.stem.split("_")[1]))
        return out

    def write(self, row: Row) -> None:
        """Write one trial's row atomically."""
        final = self._part(int(row["trial"]))
        tmp = final.with_suffix(f".tmp{os.getpid()}")
        pd.DataFrame([row]).to_parquet(tmp, index=False)
        os.replace(tmp, final)

    def consolidate(self) -> pd.DataFrame:
        """All parts as one DataFrame sorted by trial, also written to ``results.parquet``."""
        parts = sorted(self.parts_dir.glob("trial_*.parquet"))
        if not parts:
            df = pd.DataFrame(columns=["trial", "seed", "outcome"])
        else:
            df = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
            df = df.sort_values("trial").reset_index(drop=True)
            first = ["trial", "seed"]
            df = df[first + [c for c in df.columns if c not in first]]
        df.to_parquet(self.out_dir / "results.parquet", index=False)
        return df


def run_campaign(
    fn: TrialFn,
    n_trials: int,
    seed: int,
    out_dir: str | Path,
    manifest: dict[str, Any],
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """Run (or resume) a campaign and return its consolidated results.

    Args:
        fn: Picklable trial function ``fn(trial, seed) -> row``.
        n_trials: Number of trials (>= 1).
        seed: Campaign seed (>= 0); trial ``i`` runs with ``trial_seed(seed, i)``.
        out_dir: Campaign folder: ``parts/``, ``results.parquet``, the manifest.
        manifest: What defines the campaign; stored, and checked on resume.
        executor: Where trials run; default one local process.
        progress: Called with ``(finished, total)`` after every trial (and once at the start).

    Returns:
        One row per trial, sorted by trial.
    """
    n = positive_int(n_trials, "trials")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    store = ResultStore(out_dir, {**manifest, "seed": seed})
    done = store.done()
    todo = [(i, trial_seed(seed, i)) for i in range(n) if i not in done]
    finished = n - len(todo)
    if progress is not None:
        progress(finished, n)
    if todo:
        logger.info("campaign: %d trials to run, %d already done", len(todo), finished)
        for row in (executor or LocalExecutor(1)).run(fn, todo):
            store.write(row)
            finished += 1
            if progress is not None:
                progress(finished, n)
    df = store.consolidate()
    return df[df["trial"] < n].reset_index(drop=True)
