"""Seed files staged by the worker that ran the job (``store.stage_seeds``) and renamed into
place by the parent (``store.write_encoded``): the same bytes and manifest as the encoded
path, nothing left under a temporary name, and a full disk while staging is the run's storage
error (one line, exit 2), not a job error."""

from __future__ import annotations

import errno
import pathlib

from bench.plan.grid import Grid, resolve_all
from bench.run.jobs import Job
from bench.run.worker import execute_job
from bench.store import atomic
from bench.store import results as store

GRID = """
name = "staging"
seed = 5
experiments = 3
trials = 2
steps = 15
discount = 0.9
[plant]
name = "arm"
[learner]
name = "random"
[reward]
name = "quadratic"
"""


def _cell():
    return resolve_all(Grid.parse(GRID))[0]


def _files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("seed-*"))}


def test_staged_seed_files_equal_the_encoded_ones_and_leave_no_temporary_file(tmp_path):
    cell, job = _cell(), Job(0, (0, 1, 2))
    encoded_dir, _ = store.prepare_cell(tmp_path / "a", cell)
    staged_dir, _ = store.prepare_cell(tmp_path / "b", cell)
    plain = execute_job(cell, job, progress=lambda steps: None, keep="none")
    staged = execute_job(cell, job, progress=lambda steps: None, keep="none",
                         stage_in=staged_dir)
    assert isinstance(staged.encoded, store.StagedSeeds) and staged.error is None
    assert len(atomic.stale(staged_dir)) == 6     # 3 seeds x (steps, trials), not yet renamed
    assert not list(staged_dir.rglob("seed-*"))
    assert store.write_encoded(encoded_dir, plain.encoded) == [0, 1, 2]
    assert store.write_encoded(staged_dir, staged.encoded) == [0, 1, 2]
    assert atomic.stale(staged_dir) == []
    assert _files(staged_dir) == _files(encoded_dir) and len(_files(staged_dir)) == 6
    assert store.read_manifest(staged_dir) == store.read_manifest(encoded_dir)


def test_a_full_disk_while_staging_is_the_runs_storage_error(tmp_path, monkeypatch):
    cell = _cell()
    folder, _ = store.prepare_cell(tmp_path, cell)

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(pathlib.Path, "write_bytes", full)
    outcome = execute_job(cell, Job(0, (0, 1)), progress=lambda steps: None, keep="none",
                          stage_in=folder)
    assert outcome.storage is not None and outcome.encoded is None
    problem, fix = outcome.storage
    assert "No space left on device (ENOSPC)" in problem and "free some space" in fix
    assert atomic.stale(folder) == []               # the staging removed its temporary file
