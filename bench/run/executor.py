"""Plan (cell, seed chunk) jobs, run them in local worker processes, write their results.

Results are committed by this (the parent) process as jobs finish, one seed at a time, so a
crash loses at most the jobs that were running: the local pool's workers write each seed's
Parquet files under temporary names in the cell's folder (``store.stage_seeds``), the parent
fsyncs and renames them and records them in the manifest, the commit point (the Dask
executor's workers send the encoded bytes instead, as they need not share the disk). Row i of
a batch depends on its seed alone, so the chunking and the number of workers never change a
number.

Order of a run (:func:`run_grid`): everything is checked before anything is written (the grid,
every cell's plugins built for one experiment, the memory of every job: :mod:`bench.plan.validate`;
the results already stored); if nothing is missing, stale or damaged, nothing is written at all
(so a complete folder may be read-only) and no lock is taken. Otherwise the grid's results
folder is locked (:mod:`bench.store.lock`), what is missing is computed again under the lock (another
writer may have stored seeds meanwhile), derived files are repaired (:mod:`bench.store.repair`), and
the jobs run in a pool of our own (:mod:`bench.run.pool`): every job in a worker process, also with
``--workers 1``, so a worker that dies (``kill -9``, a plugin that segfaults or calls
``os._exit``) costs only its own job, which is retried on a fresh worker and then becomes an
error record. (The price of ``--workers 1`` in a child process: one interpreter's start-up
per run; in exchange a crashing plugin cannot take the run down with it.) A write that the
storage refuses stops the run with one line (:class:`bench.store.atomic.StorageError`).

The modules of the jobs themselves (:mod:`bench.store.results`, :mod:`bench.store.repair`,
:mod:`bench.run.worker`, :mod:`bench.run.dask_executor`: numba and pyarrow behind them) are imported
where they are used (the lines marked "lazy"), after :func:`run_grid` has started the local
pool's workers: imported at the top they would delay that start by their own import, which the
workers' start-up otherwise overlaps.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench import logs
from bench.errors import RewardlabError
from bench.plan import registry, validate
from bench.plan.grid import Grid, ResolvedCell, resolve_all
from bench.run import numeric, pool
from bench.run.jobs import THREAD_VARS, Job, JobOutcome
from bench.run.progress import Progress
from bench.run.timeout import job_bound, message
from bench.store import atomic, lock, meta

# In seed-units: what a job costs whatever its size. The compiled trial loops (bench.kernels)
# run rows one at a time, so a larger batch saves no per-step cost; what a job adds (building
# the plugins, pickling the results back, the job's viewer logs) is of the order of one seed
# (docs/performance.md). Small jobs also keep the tail short: the last job's results are
# written after every core is idle.
JOB_OVERHEAD = 1.0
# The smallest job of a plan's tail (bench.run.executor._split_tail), in seeds.
MIN_TAIL_JOB = 2


@dataclass
class RunSummary:
    grid: str
    out: Path
    cells: list[ResolvedCell]
    computed: dict[str, list[int]] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    errors: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    log_errors: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    retried: int = 0          # jobs run again because their worker died
    repaired: dict[str, list[str]] = field(default_factory=dict)  # cell key -> files rewritten
    wall: float = 0.0

    @property
    def failed(self) -> bool:
        return any(self.errors.values())


def _chunks(seeds: Sequence[int], parts: int) -> list[tuple[int, ...]]:
    size = math.ceil(len(seeds) / parts)
    return [tuple(seeds[i:i + size]) for i in range(0, len(seeds), size)]


def _makespan(sizes: list[int], workers: int) -> float:
    loads = [0.0] * workers
    for s in sorted(sizes, reverse=True):  # longest job first onto the least loaded worker
        heapq.heappush(loads, heapq.heappop(loads) + s + JOB_OVERHEAD)
    return max(loads)


def plan(missing: dict[int, list[int]], workers: int) -> list[Job]:
    """Split each cell's missing seeds into jobs so that all workers stay busy to the end.

    Tries 1 … 8 chunks per cell and keeps the split with the shortest estimated makespan
    (fewer, larger batches on a tie: they amortise the per-step overhead better), then
    shortens the tail (:func:`_split_tail`). Jobs are handed out in this order.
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
    return _split_tail(best[2], workers) if best else []


def _split_tail(jobs: list[Job], workers: int) -> list[Job]:
    """The last round of jobs (one per worker) split in halves, the second halves again, and so
    on down to :data:`MIN_TAIL_JOB` seeds: the jobs get smaller towards the end, so the workers
    finish within a small job of each other. With equal chunks the last round would end as
    unevenly as its jobs' costs differ (the cells' rewards learn at different speeds), and
    the parent writes the last job's results and logs after the other core went idle. Jobs
    are handed out largest first, and only when there are more jobs than workers is the tail
    split, so the largest job stays the chunk the makespan search chose (what the memory
    checks assume)."""
    if workers <= 1 or len(jobs) <= workers:
        return jobs   # every job starts at once: nothing to balance at the end
    jobs = sorted(jobs, key=lambda j: -len(j.seeds))   # stable: the largest first
    head, tail = jobs[:-workers], jobs[-workers:]
    while tail:
        rest = []
        for job in tail:
            if len(job.seeds) < 2 * MIN_TAIL_JOB:
                head.append(job)
                continue
            half = -(-len(job.seeds) // 2)
            head.append(Job(job.cell, job.seeds[:half]))
            rest.append(Job(job.cell, job.seeds[half:]))
        tail = rest
    return head


# ------------------------------------------------------------------ orchestration

def check_out(out: Path) -> None:
    """``--out`` must be a folder (or not exist yet, below a folder)."""
    out = Path(out)
    for p in (out, *out.parents):
        if p.exists():
            if not p.is_dir():
                raise RewardlabError(f"--out {out}: {p} is a file, not a folder",
                                     "give a folder for the results (it is created if needed)")
            return


def prepare(grid: Grid, out: Path, force: bool, cells: list[ResolvedCell] | None = None,
            warn: bool = True) -> tuple[list[ResolvedCell], dict[int, list[int]], dict[str, int]]:
    """Resolve and check everything; raises before anything is written. ``warn``: print a
    line per damaged results file (the seed is recomputed)."""
    from bench.store import results as store  # lazy: see the module docstring
    cells = resolve_all(grid) if cells is None else cells
    seeds = list(range(grid.experiments))
    missing: dict[int, list[int]] = {}
    skipped: dict[str, int] = {}
    for i, cell in enumerate(cells):
        folder = store.cell_dir(out, cell)
        done: set[int] = set()
        if folder.exists():
            if not force:
                scan = store.scan_seeds(folder, verify=True)
                done = scan.complete
                for path, why in scan.damaged if warn else ():
                    print(f"rewardlab: warning: results file {path} is damaged ({why}); "
                          f"recomputing its seed", file=sys.stderr)
        if force:
            done = set()
        missing[i] = [s for s in seeds if s not in done] if done else list(seeds)
        skipped[cell.key] = len(seeds) - len(missing[i])
    return cells, missing, skipped


def run_grid(grid: Grid, out: Path, workers: int | None = None, force: bool = False,
             progress: str = "auto", log: str = "all", rerun: bool = True, mcap: bool = True,
             executor: str = "local", scheduler: str | None = None, wait: float = 0.0,
             memory_limit: str | int | None = None,
             job_timeout: float | None = None) -> RunSummary:
    """Run every missing (cell, seed) of ``grid`` into ``out``.

    ``log`` ('all', 'final', 'none'), ``rerun`` and ``mcap`` choose the viewer logs that are
    written beside the Parquet files of each job (see :mod:`bench.logs`). ``wait``: seconds to
    wait for another writer of the same grid folder (then exit 2, :mod:`bench.store.lock`);
    ``memory_limit``: bytes or a size such as ``'8GiB'`` (:mod:`bench.plan.validate`);
    ``job_timeout``: seconds a job may go without progress (default: from its size,
    :mod:`bench.run.timeout`)."""
    out = Path(out)
    if executor not in ("local", "dask"):
        raise RewardlabError(f"unknown executor '{executor}'", "use local or dask")
    check_out(out)
    if executor == "dask":
        from bench.run import dask_executor  # lazy: see the module docstring
        dask_executor.require_distributed()  # fail before anything is written
        if scheduler is not None:
            dask_executor.check_scheduler(scheduler)
    log_options = logs.Options(log, rerun, mcap)
    workers = workers or os.cpu_count() or 1
    limit = validate.memory_limit(memory_limit)
    workers_ready = _prestarted(workers) if executor == "local" else None
    try:
        return _run_grid(grid, out, workers, force, progress, log_options, executor, scheduler,
                         wait, limit, workers_ready, job_timeout)
    finally:
        if workers_ready is not None:
            workers_ready.close(graceful=False)   # whatever the run did not use (or an error)


def _init_worker(queue: Any) -> None:
    """A local pool worker's start: its steps go to ``queue``; the job code is imported now,
    while the parent still resolves the grid."""
    from bench.run import worker  # lazy: see the module docstring
    worker.report_to(queue)


def _prestarted(workers: int) -> Any:
    """The local pool, its first worker started now: its start-up (its imports) overlaps the
    grid's resolution (plugins, code fingerprints) and the checks. The others start when
    there are jobs for them (``Pool.run``): a run with nothing to compute, or one job, would
    pay every other worker's start-up for nothing."""
    ready = pool.Pool(workers, initializer=_init_worker, env={v: "1" for v in THREAD_VARS})
    ready.prestart(1)
    return ready


def _run_grid(grid: Grid, out: Path, workers: int, force: bool, progress: str,
              log_options: logs.Options, executor: str, scheduler: str | None, wait: float,
              limit: tuple[int, str], workers_ready: Any,
              job_timeout: float | None = None) -> RunSummary:
    cells = resolve_all(grid)
    probes = validate.check_plugins(cells)
    validate.check_memory_early(cells, probes, grid.experiments, limit)
    # damaged files are reported once, by the pass under the lock (a damaged file needs writing)
    cells, missing, skipped = prepare(grid, out, force, cells, warn=False)
    validate.check_memory(cells, probes, plan(missing, workers), workers, limit)
    if not _needs_writing(grid, out, cells, missing, log_options):
        # complete and intact: write nothing (not even index.json), take no lock
        return RunSummary(grid=grid.name, out=out, cells=cells, skipped=skipped)
    from bench.store import results as store  # lazy: see the module docstring
    gdir = store.grid_dir(out, grid.name)
    with lock.locked(gdir, wait=wait):
        # under the lock: seeds that another writer stored meanwhile are not computed again
        cells, missing, skipped = prepare(grid, out, force, cells)
        return _run_locked(grid, out, cells, missing, skipped, workers, progress, log_options,
                           executor, scheduler, workers_ready, job_timeout)


def _needs_writing(grid: Grid, out: Path, cells: list[ResolvedCell],
                   missing: dict[int, list[int]], log_options: logs.Options) -> bool:
    """Whether a run would change anything in the results folder (reads only)."""
    from bench.store import repair
    from bench.store import results as store  # lazy: see the module docstring
    if any(missing.values()):
        return True
    for path, text in store.index_files(out, grid.name, grid.source, cells).items():
        try:
            if path.read_text(encoding="utf-8") != text:
                return True
        except (OSError, UnicodeDecodeError):
            return True
    if atomic.stale(store.grid_dir(out, grid.name)):
        return True
    for cell in cells:
        folder = store.cell_dir(out, cell)
        if not (folder / "cell.json").exists() or (folder / "errors.json").exists():
            return True
        if store.cell_problem(folder) is not None or repair.problems(folder):
            return True
    return logs.GridLogs(out, cells, missing, log_options).needs_work()


def _run_locked(grid: Grid, out: Path, cells: list[ResolvedCell], missing: dict[int, list[int]],
                skipped: dict[str, int], workers: int, progress: str, log_options: logs.Options,
                executor: str, scheduler: str | None, workers_ready: Any = None,
                job_timeout: float | None = None) -> RunSummary:
    from bench.store import repair
    from bench.store import results as store  # lazy: see the module docstring
    summary = RunSummary(grid=grid.name, out=out, cells=cells, skipped=skipped)
    atomic.remove_stale(store.grid_dir(out, grid.name))
    provenance = meta.provenance()
    for cell in cells:
        folder, rewritten = store.prepare_cell(out, cell)
        fixed = ["cell.json"] * rewritten + repair.repair(folder, cell, provenance)
        if fixed:
            summary.repaired[cell.key] = fixed
    store.write_index(out, grid.name, grid.source, cells)
    job_logs = logs.GridLogs(out, cells, missing, log_options)

    jobs = plan(missing, workers)
    per_cell_left = {i: len(m) for i, m in missing.items()}
    bar = Progress(total_steps=sum(len(j.seeds) for j in jobs) * grid.trials * grid.steps,
                   total_cells=len(cells), total_experiments=len(cells) * grid.experiments,
                   mode=progress)
    bar.cells = sum(1 for left in per_cell_left.values() if left == 0)
    bar.experiments = sum(skipped.values())
    walls: dict[int, float] = {}
    numeric_warnings: dict[int, Counter] = {}
    start = time.perf_counter()

    def finish(outcome: JobOutcome) -> None:
        cell = cells[outcome.job.cell]
        folder = store.cell_dir(out, cell)
        if outcome.warnings:
            numeric_warnings.setdefault(outcome.job.cell, Counter()).update(outcome.warnings)
        walls[outcome.job.cell] = walls.get(outcome.job.cell, 0.0) + outcome.wall
        if outcome.storage is not None:
            raise atomic.StorageError(*outcome.storage)
        if outcome.error is not None:
            summary.errors.setdefault(cell.key, []).append(
                {"seeds": list(outcome.job.seeds), "error": outcome.error})
            store.write_errors(folder, summary.errors[cell.key])
        else:
            written = store.write_encoded(folder, outcome.encoded)
            if outcome.trajectories is not None:  # None: no viewer logs in this run
                job_logs.write(outcome.job.cell, outcome.trajectories)
            summary.computed.setdefault(cell.key, []).extend(written)
        per_cell_left[outcome.job.cell] -= len(outcome.job.seeds)
        store.write_meta(folder, {**provenance, "grid": grid.name, "key": cell.key,
                                  "code": cell.document["code"],
                                  "wall_time_s": round(walls[outcome.job.cell], 3),
                                  "seeds_computed": sorted(summary.computed.get(cell.key, [])),
                                  "workers": workers,
                                  "finished_unix": round(time.time(), 3)})
        bar.finish_job(len(outcome.job.seeds), per_cell_left[outcome.job.cell] == 0)

    try:
        job_logs.prepare()  # stray temporary and stale log files; logs of uncovered stored seeds
        if not jobs:
            pass
        elif executor == "dask":
            from bench.run import dask_executor  # lazy: see the module docstring
            watch = _Watch(cells, jobs, bar, finish, job_timeout)
            dask_executor.run_dask(cells, jobs, workers, scheduler, finish, bar.advance,
                                   keep=_kept(log_options), limits=watch.limits,
                                   on_timeout=watch.on_timeout, on_stall=watch.on_stall,
                                   note=bar.note)
        else:
            summary.retried = _run_local(cells, jobs, workers, bar, finish,
                                         _kept(log_options),
                                         [store.cell_dir(out, c) for c in cells], workers_ready,
                                         job_timeout)
        job_logs.finish()  # the logs of seeds whose neighbours' jobs failed
    finally:
        bar.close()
        job_logs.close()
        # seed files a worker staged but did not hand over (it died, or the run stopped):
        # every worker is gone by now, and the lock keeps other writers out; a failure here
        # must not hide the run's own error (the next run deletes them too)
        with contextlib.suppress(OSError):
            atomic.remove_stale(store.grid_dir(out, grid.name))
    summary.wall = time.perf_counter() - start
    for i, counts in sorted(numeric_warnings.items()):
        print(f"rewardlab: warning: cell {cells[i].label}: numeric warnings in its plugins: "
              f"{numeric.summary(counts)}; non-finite values are stored as diverged trials",
              file=sys.stderr)
    for i, records in job_logs.errors.items():
        summary.log_errors[cells[i].key] = records
    for cell in cells:  # errors.json holds this run's failures (jobs and logs), or nothing
        records = summary.errors.get(cell.key, []) + summary.log_errors.get(cell.key, [])
        path = store.cell_dir(out, cell) / "errors.json"
        if records or path.exists():
            store.write_errors(store.cell_dir(out, cell), records)
    return summary


def _kept(options: logs.Options) -> str:
    """What of the trajectories the viewer logs read (``worker.execute_job``'s ``keep``)."""
    return options.mode if options.formats else "none"


class _Watch:
    """The job timeout's side in this process, for either executor: each job's bound
    (:func:`bench.run.timeout.job_bound`, or ``--job-timeout``), and what a job that timed
    out or has been silent for long shows and stores."""

    def __init__(self, cells: list[ResolvedCell], jobs: list[Job], bar: Progress,
                 finish: Callable[[JobOutcome], None], job_timeout: float | None) -> None:
        self.cells, self.jobs, self.bar, self.finish = cells, jobs, bar, finish
        self.limits = [job_bound(cells[j.cell].steps, cells[j.cell].trials, len(j.seeds),
                                 job_timeout) for j in jobs]

    def where(self, i: int) -> str:
        j = self.jobs[i]
        return f"cell {self.cells[j.cell].label}, seeds {j.seeds[0]}-{j.seeds[-1]}"

    def on_timeout(self, i: int, text: str) -> None:
        """Job i was stopped: ``text`` is its error record (:func:`bench.run.timeout.message`)."""
        self.bar.note(f"rewardlab: warning: {self.where(i)} {text}")
        self.finish(JobOutcome(self.jobs[i], error=text))

    def on_stall(self, i: int, seconds: float, allowed: float) -> None:
        self.bar.note(f"rewardlab: {self.where(i)} has not advanced for {seconds:.0f} s "
                      f"(still running; stopped if it goes {allowed:g} s without progress, "
                      f"--job-timeout SECONDS sets that)")


def _run_local(cells: list[ResolvedCell], jobs: list[Job], workers: int, bar: Progress,
               finish: Callable[[JobOutcome], None], keep: str = "all",
               folders: list[Path] | None = None, workers_ready: Any = None,
               job_timeout: float | None = None) -> int:
    """Run ``jobs`` on a :class:`bench.run.pool.Pool` (``workers_ready``: one already started by
    ``_prestarted``); returns how many were retried. With ``folders`` (each cell's results
    folder) the workers stage the seed files there; a job silent for longer than its bound
    (``job_timeout``, or :func:`bench.run.timeout.job_bound`) is stopped and becomes an error
    record."""
    from bench.run.worker import isolated_job  # lazy: see the module docstring
    plugins = registry.in_process()
    calls = [(isolated_job, (cells[j.cell], j, plugins, keep,
                              str(folders[j.cell]) if folders else None)) for j in jobs]

    watch = _Watch(cells, jobs, bar, finish, job_timeout)

    def on_retry(i: int, reason: str, attempt: int) -> None:
        bar.note(f"rewardlab: warning: the worker running {watch.where(i)} {reason}; running "
                 f"that job again on a fresh worker (attempt {attempt} of {pool.RETRIES + 1})")

    def on_error(i: int, text: str) -> None:
        finish(JobOutcome(jobs[i], error=f"worker failed: {text}"))

    runner = workers_ready or pool.Pool(min(workers, len(jobs)), initializer=_init_worker,
                                        env={v: "1" for v in THREAD_VARS})
    report = runner.run(calls, on_done=lambda i, outcome: finish(outcome), on_error=on_error,
                        on_progress=bar.advance, on_retry=on_retry, limits=watch.limits,
                        timed_out=message, on_stall=watch.on_stall,
                        on_timeout=watch.on_timeout)
    return len(report.retried)
