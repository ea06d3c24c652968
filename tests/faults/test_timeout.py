"""A job that never returns (issue 25, What to build 4): stopped after its bound, an error
record of its cell; the rest of the grid goes on."""

from __future__ import annotations

import json
import time

import faultplugins
from faults_helpers import no_traceback, one_line_error

from bench.run import pool
from bench.run.executor import _init_worker
from bench.run.timeout import STARTUP_S, job_bound, message

GRID = faultplugins.HANG_GRID


def test_sleeping_policy_is_stopped_and_the_other_cell_completes(cli, tmp_path):
    grid = tmp_path / "hang.toml"
    grid.write_text(GRID)
    out = tmp_path / "out"
    start = time.monotonic()
    res = cli("run", grid, "--out", out, "--workers", "2", "--progress", "none",
                  "--log", "none", "--job-timeout", "5", timeout=240)
    took = time.monotonic() - start
    assert res.returncode == 1, res.stderr[-3000:]   # the README: failed cells, exit 1
    no_traceback(res.stderr, res.stdout)
    # the bound and a few seconds (start-up), generously: not a hang of 10000 s
    assert took < 120, took
    index = json.loads((out / "hang" / "index.json").read_text())
    by_policy = {c["learner.policy"] if "learner.policy" in c else c["label"]: c
                 for c in index["cells"]}
    errors = {k: out / "hang" / c["key"] / "errors.json" for k, c in by_policy.items()}
    sleeping = [k for k in errors if "sleeping" in k]
    healthy = [k for k in errors if "arm_pd" in k]
    assert len(sleeping) == 1 and len(healthy) == 1, index["cells"]
    assert not errors[healthy[0]].exists()
    records = json.loads(errors[sleeping[0]].read_text())
    assert len(records) >= 1
    assert all(r["error"].startswith("did not finish within 5 s") for r in records), records
    assert "--job-timeout" in records[0]["error"]
    assert sorted(s for r in records for s in r["seeds"]) == [0, 1]
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 2 and "sleeping_policy, seeds 0-1 did not finish within 5 s" in lines[0]
    assert "1 job(s) failed" in lines[1], res.stderr
    assert sum(": ok" in line for line in res.stdout.splitlines()) == 1, res.stdout


def test_the_clock_restarts_at_each_report_and_a_silent_job_is_stopped(monkeypatch):
    """In the pool: a job silent for longer than its limit is stopped (its worker replaced,
    the next job runs), one that reports in time runs to its end although it takes longer
    than the limit in all; a long silence is shown once."""
    monkeypatch.setattr(pool, "STALL_NOTE_S", 0.5)
    jobs = [(time.sleep, (1000,)), (faultplugins.reporting_sleeper, (12, 0.2)),
            (faultplugins.reporting_sleeper, (1, 0.0))]
    done, errors, timeouts, stalls, steps = {}, [], {}, [], []
    p = pool.Pool(1, initializer=_init_worker, initargs=())
    start = time.monotonic()
    p.run(jobs, on_done=done.__setitem__, on_error=lambda i, t: errors.append((i, t)),
          on_progress=steps.append, limits=[(2.0, 2.0)] * 3,
          timed_out=message,
          on_stall=lambda i, s, limit: stalls.append((i, limit)),
          on_timeout=timeouts.__setitem__)
    assert time.monotonic() - start < 60
    assert errors == [] and done == {1: 12, 2: 1}
    assert list(timeouts) == [0] and timeouts[0].startswith("did not finish within 2 s")
    assert stalls == [(0, 2.0)]   # the replacement worker's start-up is not the job's
    assert sum(steps) == 13


def test_the_default_bound_covers_compilation_and_a_slow_rate():
    first, between = job_bound(steps=100, trials=200, seeds=50)
    assert first > STARTUP_S and between < first
    assert between >= 100 * 200 * 50 / 100.0   # the whole job at 100 steps/s, silent
    assert job_bound(100, 200, 50, override=7.0) == (7.0, 7.0)


def test_a_bad_job_timeout_is_one_line_exit_2_nothing_written(cli, tmp_path):
    out = tmp_path / "out"
    one_line_error(cli("run", "smoke", "--out", out, "--job-timeout", "0"),
                   "--job-timeout: must be a finite number above 0")
    one_line_error(cli("run", "smoke", "--out", out, "--job-timeout", "nan", "--executor",
                       "dask"), "--job-timeout: must be a finite number above 0")
    assert not out.exists()
