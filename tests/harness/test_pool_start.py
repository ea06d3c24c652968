"""The local pool's start and stop: workers started before ``run`` (``Pool.prestart``, which
``run_grid`` calls before it resolves the grid) run the jobs, a worker told to stop exits at
once without losing what it printed, and a run refused after the start leaves no worker."""

from __future__ import annotations

import multiprocessing
import os

import pytest

from bench.errors import RewardlabError
from bench.plan.grid import Grid
from bench.run import pool
from bench.run.executor import run_grid

GRID = """
name = "ps"
seed = 3
experiments = 4
trials = 2
steps = 10
discount = 0.9
[plant]
name = "arm"
[learner]
name = "random"
[reward]
name = "absolute"
"""


def _run(p: pool.Pool, jobs: list) -> dict[int, object]:
    results: dict[int, object] = {}
    errors: list[str] = []
    p.run(jobs, on_done=results.__setitem__, on_error=lambda i, text: errors.append(text))
    assert errors == []
    return results


def test_prestarted_workers_run_the_jobs_and_exit_when_told():
    p = pool.Pool(2)
    p.prestart()
    procs = [w.process for w in p.workers]
    assert len(procs) == 2 and all(proc.is_alive() for proc in procs)
    results = _run(p, [(os.getpid, ())] * 6)
    assert sorted(results) == list(range(6))
    assert set(results.values()) <= {proc.pid for proc in procs}   # no worker started anew
    assert p.workers == []
    assert [proc.exitcode for proc in procs] == [0, 0]   # asked to stop: exit status 0


def test_prestart_never_exceeds_the_pool_size():
    p = pool.Pool(1)
    try:
        p.prestart(4)
        assert len(p.workers) == 1
    finally:
        p.close(graceful=False)


def test_a_stopped_worker_flushes_what_it_printed(capfd):
    # A worker's stdout is a file here, so block-buffered (PYTHONUNBUFFERED, which some
    # shells set, emptied): without the flush before its immediate exit the line is lost.
    _run(pool.Pool(1, env={"PYTHONUNBUFFERED": ""}), [(print, ("a line printed by a job",))])
    assert "a line printed by a job" in capfd.readouterr().out


def test_a_refused_grid_leaves_no_worker(tmp_path):
    grid = Grid.parse(GRID.replace('name = "random"', 'name = "no_such_learner"'))
    with pytest.raises(RewardlabError, match="no_such_learner"):
        run_grid(grid, tmp_path / "out", workers=2, progress="none", log="none")
    assert multiprocessing.active_children() == []
    assert not (tmp_path / "out").exists()


def test_a_grid_runs_on_the_prestarted_workers(tmp_path):
    summary = run_grid(Grid.parse(GRID), tmp_path / "out", workers=2, progress="none",
                       log="none")
    assert sorted(sum(summary.computed.values(), [])) == [0, 1, 2, 3]
    assert multiprocessing.active_children() == []
