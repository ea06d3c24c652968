"""End to end: the CLI in a temporary folder."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bench.cli import main
from bench.store import results as store


def rewardlab(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "bench", *args], capture_output=True, text=True,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": str(Path.cwd())})


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "meta.json"}


def step_arrays(root: Path) -> dict[str, np.ndarray]:
    out = {}
    for p in sorted(root.rglob("*.parquet")):
        t = pq.read_table(p)
        out[str(p.relative_to(root))] = np.column_stack(
            [t.column(c).to_numpy(zero_copy_only=False).astype(float) for c in t.column_names])
    return out


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("res")
    res = rewardlab("run", "smoke", "--out", str(out), "--workers", "2")
    assert res.returncode == 0, res.stderr
    return out, res


def test_run_writes_the_documented_layout(smoke_run):
    out, res = smoke_run
    g = out / "smoke"
    assert (g / "index.json").is_file() and (g / "grid.toml").is_file()
    cells = store.read_index(out, "smoke")
    assert len(cells) == 6
    for c in cells:
        folder = g / c["key"]
        for name in ("cell.json", "meta.json", "trajectory_info.json"):
            assert (folder / name).is_file()
        assert store.completed_seeds(folder) == {0, 1, 2, 3}
        steps = pq.read_table(folder / "seeds" / "seed-000002.steps.parquet")
        assert steps.num_rows == 3 * 51
        assert {"seed", "trial", "step", "state.phi", "state.omega", "action.u",
                "reward", "reward.phi", "reward.omega"} <= set(steps.column_names)
        trials = pq.read_table(folder / "seeds" / "seed-000002.trials.parquet").to_pandas()
        assert list(trials.columns[:5]) == ["seed", "trial", "return", "discounted_return",
                                            "diverged"]
        # the trial record is the sum of the step rewards
        r = steps.column("reward").to_numpy().reshape(3, 51)[:, :50]
        assert np.allclose(trials["return"], r.sum(axis=1))
    df = store.load(out, "smoke")
    assert len(df) == 6 * 4 * 3 and {"cell", "reward.name", "learner.name"} <= set(df.columns)
    assert not list(g.rglob("*.tmp"))


def test_rerun_writes_nothing_and_reports_complete(smoke_run, tmp_path):
    out, _ = smoke_run
    before = snapshot(out)
    res = rewardlab("run", "smoke", "--out", str(out))
    assert res.returncode == 0
    assert "all 6 cells complete" in res.stdout
    assert snapshot(out) == before


def test_deleted_seed_is_recomputed_alone(smoke_run):
    out, _ = smoke_run
    key = store.read_index(out, "smoke")[3]["key"]
    steps, trials = store.seed_paths(out / "smoke" / key, 1)
    old = steps.read_bytes()
    steps.unlink()
    trials.unlink()
    before = snapshot(out)
    res = rewardlab("run", "smoke", "--out", str(out), "--progress", "none")
    assert res.returncode == 0, res.stderr
    assert "computed 1 experiments, reused 23" in res.stdout
    after = snapshot(out)
    changed = {k for k in after if before.get(k) != after[k]}
    # The viewer logs of the chunk holding that seed are rewritten too (tests/logs), and the
    # cell's manifest records the new files.
    data = {k for k in changed if "/logs/" not in k}
    manifest = str((steps.parent.parent / "manifest.json").relative_to(out))
    assert data == {str(steps.relative_to(out)), str(trials.relative_to(out)), manifest}
    assert all(f"/{key}/logs/" in k for k in changed - data)
    assert steps.read_bytes() == old


def test_workers_and_repeats_give_identical_step_data(smoke_run, tmp_path):
    out, _ = smoke_run
    a, b = tmp_path / "one", tmp_path / "again"
    assert main(["run", "smoke", "--out", str(a), "--workers", "1", "--progress", "none"]) == 0
    assert main(["run", "smoke", "--out", str(b), "--workers", "1", "--progress", "none"]) == 0
    ref = step_arrays(out)
    for other in (a, b):
        arrays = step_arrays(other)
        assert arrays.keys() == ref.keys()
        for k in ref:
            assert np.array_equal(arrays[k], ref[k], equal_nan=True), k
        for p in out.rglob("*.parquet"):
            assert (other / p.relative_to(out)).read_bytes() == p.read_bytes()


def test_random_learner_differs_between_seeds_but_not_between_rewards(smoke_run):
    out, _ = smoke_run
    df = store.load(out, "smoke", what="steps")
    rnd = df[df["learner.name"] == "random"]
    a0 = rnd[(rnd.seed == 0) & (rnd["reward.name"] == "sqrt")]["action.u"].to_numpy()
    a1 = rnd[(rnd.seed == 1) & (rnd["reward.name"] == "sqrt")]["action.u"].to_numpy()
    a0q = rnd[(rnd.seed == 0) & (rnd["reward.name"] == "quadratic")]["action.u"].to_numpy()
    assert not np.array_equal(a0, a1, equal_nan=True)
    assert np.array_equal(a0, a0q, equal_nan=True)  # common random numbers across cells


def test_list_shows_the_plugins():
    res = rewardlab("list")
    assert res.returncode == 0
    for name in ("arm", "quadratic", "absolute", "sqrt", "fixed", "random"):
        assert f"  {name} (v" in res.stdout
    assert "substeps: int = 10" in res.stdout


def test_show_prints_cells_without_running(tmp_path):
    res = rewardlab("show", "engel2014", cwd=tmp_path)
    assert res.returncode == 0
    assert res.stdout.count("reward.name=") == 3
    assert list(tmp_path.iterdir()) == []


GOOD = """name = "bad"
experiments = 2
trials = 1
steps = 3
[plant]
name = "arm"
[learner]
name = "fixed"
[reward]
name = "quadratic"
"""


@pytest.mark.parametrize(("grid", "fragment"), [
    (GOOD.replace('"arm"', '"arn"'), "Did you mean 'arm'?"),
    ("tirals = 3\n" + GOOD, "unknown key 'tirals'"),
    (GOOD.replace("steps = 3", 'steps = "3"'), "must be an integer"),
    (GOOD.replace("experiments = 2", "experiments = 0"), "must be positive"),
    (None, "no grid file"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, grid, fragment):
    path = tmp_path / "g.toml"
    if grid is not None:
        path.write_text(grid)
    out = tmp_path / "out"
    res = rewardlab("run", str(path), "--out", str(out))
    assert res.returncode == 2
    assert fragment in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not out.exists()


def test_bad_cli_argument_is_one_line(tmp_path):
    res = rewardlab("run", "smoke", "--workers", "0")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_damaged_results_file_is_reported_and_recomputed_by_run(tmp_path):
    out = tmp_path / "out"
    assert main(["run", "smoke", "--out", str(out), "--workers", "1", "--progress", "none",
                 "--experiments", "2"]) == 0
    key = store.read_index(out, "smoke")[0]["key"]
    victim = store.seed_paths(out / "smoke" / key, 1)[0]
    good = victim.read_bytes()
    victim.write_bytes(good[:100])  # truncated
    res = rewardlab("run", "smoke", "--out", str(out), "--experiments", "2", "--progress",
                    "none")
    assert res.returncode == 0, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and victim.name in res.stderr
    assert "damaged" in res.stderr and "computed 1 experiments" in res.stdout
    assert victim.read_bytes() == good  # recomputed, bit for bit


def test_corrupt_cell_record_is_rewritten_from_the_grid(tmp_path):
    """cell.json is derived: the folder's name is the hash of the document the grid resolves."""
    out = tmp_path / "out"
    assert main(["run", "smoke", "--out", str(out), "--workers", "1", "--progress", "none",
                 "--experiments", "2"]) == 0
    key = store.read_index(out, "smoke")[0]["key"]
    cell_json = out / "smoke" / key / "cell.json"
    good = cell_json.read_text()
    cell_json.write_text("{not json")
    res = rewardlab("run", "smoke", "--out", str(out), "--experiments", "2")
    assert res.returncode == 0, res.stderr
    assert "rewrote cell.json" in res.stdout and "nothing to compute" in res.stdout, res.stdout
    assert cell_json.read_text() == good


# ---------------------------------------------------------------- fault tolerance (tests/faults
# has the process-level cases: killed workers, full disks, concurrent runs)

def test_second_writer_of_a_grid_folder_exits_2_naming_the_holder(tmp_path, capsys):
    from bench.store import lock
    out = tmp_path / "out"
    with lock.locked(out / "smoke", command="the holder"):
        code = main(["run", "smoke", "--out", str(out), "--experiments", "1", "--trials", "1",
                     "--steps", "5", "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"is in use by PID {os.getpid()} ('the holder'" in err and "--wait" in err
    assert not (out / "smoke" / "index.json").exists()
    assert list((out / "smoke").iterdir()) == []  # the holder's lock file went with it


def test_complete_grid_takes_no_lock_and_rewrites_nothing(smoke_run, monkeypatch):
    out, _ = smoke_run
    from bench.store import lock

    def forbidden(*args, **kwargs):
        raise AssertionError("a complete grid must not need the lock")
    monkeypatch.setattr(lock, "locked", forbidden)
    before = snapshot(out)
    assert main(["run", "smoke", "--out", str(out), "--progress", "none"]) == 0
    assert snapshot(out) == before


def test_out_naming_a_file_and_bad_wait_are_one_line(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["run", "smoke", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "is a file, not a folder" in err and len(err.strip().splitlines()) == 1
    res = rewardlab("run", "smoke", "--wait", "-1")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_conflicting_axes_are_refused(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(GOOD + '[grid]\nlearner.gain = [[1.0, 0.1], [2.0, 0.1]]\n'
                           'variant = [{}, { "learner.gain" = [3.0, 0.1] }]\n')
    res = rewardlab("show", str(path))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "both set learner.gain" in res.stderr
