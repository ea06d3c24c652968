"""Plan (cell, seed chunk) jobs, run them in local worker processes, write their results.

Results are written by this (the parent) process as jobs finish, one seed at a time, so a crash
loses at most the jobs that were running. Row i of a batch depends on its seed alone, so the
chunking and the number of workers never change a number.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench import atomic, logs, meta, store
from bench.errors import RewardlabError
from bench.grid import Grid, ResolvedCell, resolve_all
from bench.progress import Progress

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMBA_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")
# In seed-units: what a job costs whatever its size. With the compiled trial loops
# (bench.kernels) rows run one at a time, so a batch no longer amortises a per-step
# interpreter cost; what is left per job (building the plugins, pickling the results back,
# the job's viewer logs) is about one seed's worth (docs/performance.md). Small jobs also
# keep the tail short: the last job's results are written after every core is idle.
JOB_OVERHEAD = 1.0


@dataclass(frozen=True)
class Job:
    cell: int
    seeds: tuple[int, ...]


@dataclass
class JobOutcome:
    job: Job
    trajectories: Any = None
    error: str | None = None
    wall: float = 0.0


@dataclass
class RunSummary:
    grid: str
    out: Path
    cells: list[ResolvedCell]
    computed: dict[str, list[int]] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    errors: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    wall: float = 0.0

    @property
    def failed(self) -> bool:
        return any(self.errors.values())


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Worker processes started inside this block use one BLAS/OpenMP/numba thread each."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def _chunks(seeds: Sequence[int], parts: int) -> list[tuple[int, ...]]:
    size = math.ceil(len(seeds) / parts)
    return [tuple(seeds[i:i + size]) for i in range(0, len(seeds), size)]


def _makespan(sizes: list[int], workers: int) -> float:
    loads = [0.0] * workers
    for s in sorted(sizes, reverse=True):  # longest job first onto the least loaded worker
        heapq.heappush(loads, heapq.heappop(loads) + s + JOB_OVERHEAD)
    return max(loads)


def plan(missing: dict[int, list[int]], workers: int) -> list[Job]:
    """Split each cell's missing seeds into chunks so that all workers stay busy.

    Tries 1 … 8 chunks per cell and keeps the split with the shortest estimated makespan
    (fewer, larger batches on a tie: they amortise the per-step overhead better).
    """
    best: tuple[float, int, list[Job]] | None = None
    for parts in range(1, 9):
        jobs = [Job(c, chunk) for c, seeds in missing.items() if seeds
                for chunk in _chunks(seeds, parts)]
        span = _makespan([len(j.seeds) for j in jobs], max(workers, 1))
        if best is None or span < best[0] - 1e-9:
            best = (span, parts, jobs)
        if workers <= 1:
            break
    return best[2] if best else []


# ------------------------------------------------------------------ workers

_progress_queue: Any = None


def _init_worker(queue: Any) -> None:
    global _progress_queue
    _progress_queue = queue


def _report(steps: int) -> None:
    if _progress_queue is not None:
        _progress_queue.put(steps)


def execute_job(cell: ResolvedCell, job: Job,
                progress: Callable[[int], None] | None = None) -> JobOutcome:
    """Run one job; an exception becomes an error record, never a crash of the grid."""
    from bench import runner
    start = time.perf_counter()
    try:
        traj = runner.run(cell, job.seeds, progress=progress or _report)
    except Exception as err:  # noqa: BLE001 - one bad cell must not kill the grid
        tb = traceback.format_exc(limit=8)
        return JobOutcome(job, error=f"{type(err).__name__}: {err}\n{tb}",
                          wall=time.perf_counter() - start)
    return JobOutcome(job, trajectories=traj, wall=time.perf_counter() - start)


# ------------------------------------------------------------------ orchestration

def prepare(grid: Grid, out: Path, force: bool) -> tuple[list[ResolvedCell], dict[int, list[int]],
                                                         dict[str, int]]:
    """Resolve and check everything; raises before anything is written."""
    cells = resolve_all(grid)
    seeds = list(range(grid.experiments))
    missing: dict[int, list[int]] = {}
    skipped: dict[str, int] = {}
    for i, cell in enumerate(cells):
        folder = store.cell_dir(out, cell)
        done: set[int] = set()
        if folder.exists():
            if (folder / "cell.json").exists():
                store.read_cell(folder)
            done = store.completed_seeds(folder, check=True)
        if force:
            done = set()
        missing[i] = [s for s in seeds if s not in done]
        skipped[cell.key] = len(seeds) - len(missing[i])
    return cells, missing, skipped


def run_grid(grid: Grid, out: Path, workers: int | None = None, force: bool = False,
             progress: str = "auto", log: str = "all", rerun: bool = True, mcap: bool = True,
             executor: str = "local", scheduler: str | None = None) -> RunSummary:
    """Run every missing (cell, seed) of ``grid`` into ``out``.

    ``log`` ('all', 'final', 'none'), ``rerun`` and ``mcap`` choose the viewer logs that are
    written beside the Parquet files of each job (see :mod:`bench.logs`)."""
    out = Path(out)
    if executor not in ("local", "dask"):
        raise RewardlabError(f"unknown executor '{executor}'", "use local or dask")
    if executor == "dask":
        from bench.dask_executor import _require_distributed, check_scheduler
        _require_distributed()  # fail before anything is written
        if scheduler is not None:
            check_scheduler(scheduler)
    log_options = logs.Options(log, rerun, mcap)
    workers = workers or os.cpu_count() or 1
    cells, missing, skipped = prepare(grid, out, force)
    summary = RunSummary(grid=grid.name, out=out, cells=cells, skipped=skipped)
    atomic.remove_stale(store.grid_dir(out, grid.name))
    for cell in cells:
        store.prepare_cell(out, cell)
    store.write_index(out, grid.name, grid.source, cells)
    job_logs = logs.GridLogs(out, cells, missing, log_options)
    job_logs.prepare()  # stray temporary and stale log files; logs of uncovered stored seeds

    jobs = plan(missing, workers)
    per_cell_left = {i: len(m) for i, m in missing.items()}
    bar = Progress(total_steps=sum(len(j.seeds) for j in jobs) * grid.trials * grid.steps,
                   total_cells=len(cells), total_experiments=len(cells) * grid.experiments,
                   mode=progress)
    bar.cells = sum(1 for left in per_cell_left.values() if left == 0)
    bar.experiments = sum(skipped.values())
    provenance = meta.provenance()
    walls: dict[int, float] = {}
    start = time.perf_counter()

    def finish(outcome: JobOutcome) -> None:
        cell = cells[outcome.job.cell]
        folder = store.cell_dir(out, cell)
        walls[outcome.job.cell] = walls.get(outcome.job.cell, 0.0) + outcome.wall
        if outcome.error is not None:
            summary.errors.setdefault(cell.key, []).append(
                {"seeds": list(outcome.job.seeds), "error": outcome.error})
            store.write_errors(folder, summary.errors[cell.key])
        else:
            written = store.write_seeds(folder, outcome.trajectories)
            job_logs.write(outcome.job.cell, outcome.trajectories)
            summary.computed.setdefault(cell.key, []).extend(written)
        per_cell_left[outcome.job.cell] -= len(outcome.job.seeds)
        store.write_meta(folder, {**provenance, "grid": grid.name, "key": cell.key,
                                  "wall_time_s": round(walls[outcome.job.cell], 3),
                                  "seeds_computed": sorted(summary.computed.get(cell.key, [])),
                                  "workers": workers,
                                  "finished_unix": round(time.time(), 3)})
        bar.finish_job(len(outcome.job.seeds), per_cell_left[outcome.job.cell] == 0)

    try:
        if not jobs:
            pass
        elif executor == "dask":
            from bench.dask_executor import run_dask
            run_dask(cells, jobs, workers, scheduler, finish, bar.advance)
        elif workers == 1:
            for job in jobs:
                finish(execute_job(cells[job.cell], job, progress=bar.advance))
        else:
            _run_pool(cells, jobs, workers, bar, finish)
    finally:
        bar.close()
    summary.wall = time.perf_counter() - start
    if not summary.errors:
        for cell in cells:
            store.write_errors(store.cell_dir(out, cell), [])
    return summary


def _run_pool(cells: list[ResolvedCell], jobs: list[Job], workers: int, bar: Progress,
              finish: Callable[[JobOutcome], None]) -> None:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    pool_args = dict(max_workers=min(workers, len(jobs)), mp_context=ctx,
                     initializer=_init_worker, initargs=(queue,))
    with one_blas_thread(), ProcessPoolExecutor(**pool_args) as pool:
        pending: dict[Future, Job] = {pool.submit(execute_job, cells[j.cell], j): j
                                      for j in jobs}
        try:
            while pending:
                done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(queue, bar)
                for fut in done:
                    job = pending.pop(fut)
                    try:
                        outcome = fut.result()
                    except Exception as err:  # noqa: BLE001 - e.g. a worker killed by the OS
                        outcome = JobOutcome(job, error=f"worker failed: "
                                                        f"{type(err).__name__}: {err}")
                    finish(outcome)
            _drain(queue, bar)
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _drain(queue: Any, bar: Progress) -> None:
    import queue as q
    while True:
        try:
            bar.advance(queue.get_nowait())
        except q.Empty:
            return
