"""What a worker runs: one job (:class:`bench.run.jobs.Job`) through the runner, its seed files
encoded or staged, an exception turned into an error record. Both executors run this code."""

from __future__ import annotations

import time
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.plan import registry
from bench.plan.grid import ResolvedCell
from bench.run import numeric, runner
from bench.run.jobs import Job, JobOutcome
from bench.store import atomic
from bench.store import results as store

_progress_queue: Any = None


def report_to(queue: Any) -> None:
    """Report this process's steps on ``queue`` (a local pool worker's, from its start)."""
    global _progress_queue
    _progress_queue = queue


def report(steps: int) -> None:
    if _progress_queue is not None:
        _progress_queue.put(steps)


def execute_job(cell: ResolvedCell, job: Job,
                progress: Callable[[int], None] | None = None, keep: str = "all",
                stage_in: Path | None = None) -> JobOutcome:
    """Run one job; an exception becomes an error record, never a crash of the grid.

    The seed files are encoded here (``store.encode_seeds``), or with ``stage_in`` (the cell's
    results folder, which the local pool's workers share with the parent) written there under
    temporary names (``store.stage_seeds``); of the trajectories the outcome keeps what the
    viewer logs of mode ``keep`` read ("all", "final", "none"), so that no more than that
    travels back to the process that writes. A storage failure while staging (a full disk)
    is not a job error but the run's: the parent raises it (``JobOutcome.storage``)."""
    start = time.perf_counter()
    counts: Counter = Counter()
    try:
        with numeric.counted(counts):
            traj = runner.run(cell, job.seeds, progress=progress or report)
        encoded = (store.encode_seeds(traj) if stage_in is None
                   else store.stage_seeds(Path(stage_in), traj))
    except atomic.StorageError as err:
        return JobOutcome(job, error=str(err), storage=(err.problem, err.fix),
                          wall=time.perf_counter() - start)
    except Exception as err:  # noqa: BLE001 - one bad cell must not kill the grid
        tb = traceback.format_exc(limit=8)
        return JobOutcome(job, error=f"{type(err).__name__}: {err}\n{tb}",
                          wall=time.perf_counter() - start, warnings=dict(counts) or None)
    # Spread final trials pickle as the final trial alone (Trajectories.__reduce__).
    kept = (traj if keep == "all" else traj.final_trial().spread_final() if keep == "final"
            else None)
    return JobOutcome(job, trajectories=kept, wall=time.perf_counter() - start,
                      encoded=encoded, warnings=dict(counts) or None)


def isolated_job(cell: ResolvedCell, job: Job,
                 plugins: dict[tuple[str, str], Any], keep: str = "all",
                 stage_in: str | None = None) -> JobOutcome:
    """:func:`execute_job` in a pool worker, with the plugins the parent registered in-process
    (tests, notebooks) known there too (pickled by reference)."""
    if plugins:
        registry.install(plugins)
    return execute_job(cell, job, keep=keep, stage_in=Path(stage_in) if stage_in else None)
