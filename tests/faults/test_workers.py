"""Case 1 (a dead worker) and the signal cases of 8: one job's crash or kill costs that job
only; the parent's SIGTERM, SIGINT or SIGKILL stops every worker."""

from __future__ import annotations

import json
import os
import signal

import pytest
from conftest import grid_text
from faults_helpers import (
    assert_complete,
    children,
    data_files,
    no_traceback,
    parquet_by_label,
    wait_for,
    wait_gone,
)

FAST_SLOW = {"FAULTS_SLOW_S": "0.05"}   # 26 trials: about 1.3 s per job
SLOW = {"FAULTS_SLOW_S": "0.3"}         # long enough to be killed in the middle


def _errors(out, grid):
    index = json.loads((out / grid / "index.json").read_text())
    return {c["reward"]: json.loads(p.read_text()) for c in index["cells"]
            if (p := out / grid / c["key"] / "errors.json").exists()}


def test_killed_worker_is_retried_and_the_grid_completes(cli, tmp_path, reference):
    """kill -9 of a pool worker in the middle of a job (--workers 2): every cell ends ok, the
    killed job runs again, and the stored results equal an undisturbed run's."""
    grid = tmp_path / "slow.toml"
    grid.write_text(grid_text(learner="slow_test", name="slow"))  # fixed feedback, slowed
    out, marks = tmp_path / "out", tmp_path / "marks"
    marks.mkdir()
    proc = cli.popen("run", grid, "--out", out, "--workers", "2", "--progress", "none",
                     "--log", "none", env={**FAST_SLOW, "FAULTS_MARK_DIR": str(marks)})
    try:
        wait_for(lambda: any(marks.iterdir()), 90, proc, "a worker starting a trial")
        victim = int(next(marks.iterdir()).name)
        assert victim in children(proc.pid)
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    no_traceback(stderr)
    assert "1 job(s) run again after their worker process died" in stdout
    assert stdout.count(": ok") == 3 and "FAILED" not in stdout
    warnings = [line for line in stderr.splitlines() if line.strip()]
    assert len(warnings) == 1 and "was killed by SIGKILL" in warnings[0], stderr
    assert "attempt 2 of 3" in warnings[0]
    # the numbers of the slowed fixed feedback are the fixed feedback's: compare by cell
    assert parquet_by_label(out, "slow") == parquet_by_label(reference, "engel2014")
    assert_complete(out)   # and nothing the killed worker staged is left under a temporary name
    assert_complete(out)


@pytest.mark.parametrize(("workers", "bad", "why"), [
    ("2", "segv_test", "was killed by SIGSEGV (segmentation fault), 3 times"),
    ("1", "exit_test", "exited with status 3, 3 times"),
])
def test_a_crashing_plugin_costs_only_its_cell(cli, tmp_path, reference, workers, bad, why):
    """A reward that segfaults (a real SIGSEGV) or calls os._exit in one cell: that cell's job
    is tried three times and becomes an error record; the other cell completes, equal to an
    undisturbed run; --workers 1 survives it too."""
    grid = tmp_path / "crash.toml"
    grid.write_text(grid_text(rewards=f'["quadratic", "{bad}"]', name="crash"))
    out = tmp_path / "out"
    res = cli("run", grid, "--out", out, "--workers", workers, "--progress", "none",
              "--log", "none")
    assert res.returncode == 1, res.stderr
    no_traceback(res.stderr)
    assert "reward.name=quadratic: ok" in res.stdout
    assert f"reward.name={bad}: FAILED (1 job(s), see errors.json)" in res.stdout
    errors = _errors(out, "crash")
    assert list(errors) == [bad]
    (record,) = errors[bad]
    assert record["seeds"] == [0, 1, 2] and why in record["error"]
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert sum("running that job again on a fresh worker" in line for line in lines) == 2
    assert lines[-1].startswith("rewardlab: 1 job(s) failed")
    ok = {k: v for k, v in parquet_by_label(reference, "engel2014").items() if k[0] == "quadratic"}
    assert parquet_by_label(out, "crash") == ok
    assert_complete(out)


@pytest.mark.parametrize(("sig", "code", "line"), [
    (signal.SIGTERM, 143, "rewardlab: terminated (SIGTERM); complete seeds are stored"),
    (signal.SIGKILL, -9, None),
])
def test_workers_die_with_the_parent(cli, tmp_path, sig, code, line):
    """SIGTERM or SIGKILL of the parent while workers compute: no worker outlives it (SIGKILL:
    the kernel kills them, PR_SET_PDEATHSIG); SIGTERM ends with one line, no traceback.
    (Ctrl-C: test_interrupt_while_a_recording_is_written.)"""
    grid = tmp_path / "slow.toml"
    grid.write_text(grid_text(learner="slow_test", name="slow"))
    out, marks = tmp_path / "out", tmp_path / "marks"
    marks.mkdir()
    proc = cli.popen("run", grid, "--out", out, "--workers", "2", "--progress", "none",
                     "--log", "none", env={**SLOW, "FAULTS_MARK_DIR": str(marks)},
                     start_new_session=True, terminal=True)
    try:
        wait_for(lambda: len(list(marks.iterdir())) >= 2, 90, proc, "two workers computing")
        kids = children(proc.pid)
        assert len(kids) >= 2
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        # bounded; generous because a worker inside a numba compile or a C call takes the
        # signal only when it returns (the CI run once needed more than 60 s here)
        _, stderr = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == code, stderr
    assert wait_gone(kids, 15) == [], "a worker outlived its parent"
    if line is not None:
        assert stderr.strip().splitlines() == [line + ", rerun to resume"], stderr
    # nothing half-written under a final name (a SIGKILL leaves temporary files and the lock
    # file, which the next run deletes; the kernel has released the lock itself)
    assert_complete(out, leftovers=sig == signal.SIGKILL)


def test_interrupt_while_a_recording_is_written(cli, grids, reference, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the Rerun
    writer is in the middle of a file: one line, no traceback (no Rerun __del__ noise), no
    recording under its final name half-written, the writer and the workers gone; the next
    run completes every log, equal to an undisturbed run."""
    marker, out = tmp_path / "paused", tmp_path / "out"
    args = ("run", grids / "engel.toml", "--out", out, "--workers", "1", "--progress", "none")
    proc = cli.popen(*args, env={"REWARDLAB_TEST_PAUSE_LOG": f"rrd:{marker}"},
                     start_new_session=True, terminal=True)
    try:
        wait_for(marker.exists, 90, proc, "the Rerun writer pausing in a file")
        writer = int(marker.read_text())
        kids = children(proc.pid)
        assert writer in kids and len(kids) >= 2  # the writer and a worker at least
        os.killpg(proc.pid, signal.SIGINT)
        # bounded; generous because a worker inside a numba compile or a C call takes the
        # signal only when it returns (the CI run once needed more than 60 s here)
        _, stderr = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == [
        "rewardlab: interrupted; complete seeds are stored, rerun to resume"], stderr
    assert wait_gone(kids, 15) == [], "a child outlived its parent"
    assert not list(out.rglob("*.tmp")), "the interrupted write left its temporary file"
    assert_complete(out)
    res = cli(*args, timeout=240)  # one worker for the whole rest of the grid (CI: ~60 s)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert data_files(out) == data_files(reference)
    assert assert_complete(out) == assert_complete(reference)
