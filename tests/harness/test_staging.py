"""Seed files staged by the worker that ran the job (``store.stage_seeds``) and renamed into
place by the parent (``store.write_encoded``): the same bytes and manifest as the encoded
path, nothing left under a temporary name, and a full disk while staging is the run's storage
error (one line, exit 2), not a job error."""

from __future__ import annotations

import errno
import pathlib
import subprocess
import sys

import numpy as np
import pyarrow as pa
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.plan.grid import Grid, resolve_all
from bench.run.jobs import Job
from bench.run.worker import execute_job
from bench.store import arrow, atomic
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


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["float64", "int64", "int32", "bool"]), st.integers(0, 70),
       st.integers(0, 2**32 - 1))
def test_a_column_from_its_buffer_is_the_array_pyarrow_builds(dtype, n, seed):
    """``arrow.array`` (no pandas import) gives ``pa.array``'s array: type, length, no nulls
    (a NaN stays a value) and the same bytes, whatever the length modulo 8 of a bool column,
    from a strided view as from a contiguous array."""
    rng = np.random.default_rng(seed)
    a = {"float64": np.where(rng.random(n) < 0.2, np.nan, rng.normal(size=n)),
         "int64": rng.integers(-9, 9, n), "int32": rng.integers(-9, 9, n).astype(np.int32),
         "bool": rng.random(n) < 0.5}[dtype]
    ours, theirs = arrow.array(np.repeat(a, 2)[::2]), pa.array(a)
    ours.validate(full=True)
    assert (ours.type, len(ours), ours.null_count) == (theirs.type, len(theirs), 0)
    assert np.array_equal(ours.to_numpy(zero_copy_only=False).view(np.uint8),
                          theirs.to_numpy(zero_copy_only=False).view(np.uint8))


def test_storing_a_seed_imports_no_pandas():
    """A worker encodes its seeds without pandas (pyarrow's ``pa.array`` would import it)."""
    script = (  # a fresh interpreter: nothing has imported pandas there yet
        "import sys\n"
        "from bench.plan.grid import Grid, resolve_all\n"
        "from bench.run import runner\n"
        "from bench.store import results as store\n"
        f"cell = resolve_all(Grid.parse({GRID!r}))[0]\n"
        "store.encode_seeds(runner.run(cell, [0, 1]))\n"
        "assert 'pandas' not in sys.modules, 'pandas imported'\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
