"""Resumes keep the rule: every stored seed in exactly one file of each format, and a file
never holds data the Parquet files no longer hold (see bench/logs/__init__.py)."""

from __future__ import annotations

import shutil

import pytest
from logs_helpers import arm_mcap_messages, log_files, read_mcap, rerun_cli, rewardlab, seed_range

from bench.logs.files import BLOCK, pieces
from bench.store import results as store


def run(out, *args):
    res = rewardlab("run", "smoke", "--out", str(out), "--progress", "none", *args)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr, res.stderr
    return res


def names(cell, ext):
    return sorted(p.name for p in (cell / "logs").glob(f"*.{ext}"))


def coverage_is_exact(out):
    for c in store.read_index(out, "smoke"):
        cell = out / "smoke" / c["key"]
        stored = sorted(store.completed_seeds(cell))
        for ext in ("rrd", "mcap"):
            held = sorted(s for p in (cell / "logs").glob(f"*.{ext}") for s in seed_range(p))
            assert held == stored, (cell, ext)
    assert not list(out.rglob("*.tmp"))


@pytest.fixture
def results(tmp_path):
    out = tmp_path / "res"
    run(out, "--workers", "1", "--experiments", "4")
    return out


def test_a_recomputed_seed_rewrites_the_file_that_held_it(results):
    key = store.read_index(results, "smoke")[2]["key"]
    cell = results / "smoke" / key
    before = {p.name: p.read_bytes() for p in (cell / "logs").iterdir()}
    assert sorted(before) == ["seeds-000000-000003.foxglove-layout.json",
                              "seeds-000000-000003.mcap", "seeds-000000-000003.rrd"]
    for p in store.seed_paths(cell, 1):
        p.unlink()
    res = run(results, "--workers", "2", "--experiments", "4")
    assert "computed 1 experiments" in res.stdout
    assert names(cell, "mcap") == ["seeds-000000-000003.mcap"]
    assert names(cell, "rrd") == ["seeds-000000-000003.rrd"]
    assert (cell / "logs" / "seeds-000000-000003.mcap").read_bytes() == \
        before["seeds-000000-000003.mcap"]
    coverage_is_exact(results)


def test_file_names_follow_the_seeds_not_the_jobs(results, tmp_path):
    """Issue 25: the names (and the MCAP bytes) of a resume with another --workers are those
    of a fresh run with any --workers: one file per block of seeds, whatever the jobs were
    (a fresh --workers 2 run splits some cells into several jobs)."""
    fresh = tmp_path / "fresh"
    run(fresh, "--workers", "2", "--experiments", "8")
    run(results, "--workers", "2", "--experiments", "8")   # 4 new seeds, other chunks
    for c in store.read_index(results, "smoke"):
        for out in (fresh, results):
            cell = out / "smoke" / c["key"]
            assert names(cell, "mcap") == ["seeds-000000-000007.mcap"], cell
            assert names(cell, "rrd") == ["seeds-000000-000007.rrd"], cell
        mcap = "logs/seeds-000000-000007.mcap"
        assert (results / "smoke" / c["key"] / mcap).read_bytes() == \
            (fresh / "smoke" / c["key"] / mcap).read_bytes()
    coverage_is_exact(results)
    cell = results / "smoke" / store.read_index(results, "smoke")[0]["key"]
    before = {p.name: p.read_bytes() for p in (cell / "logs").glob("*.mcap")}
    run(results, "--workers", "1", "--experiments", "8", "--force")  # other chunks again
    assert {p.name: p.read_bytes() for p in (cell / "logs").glob("*.mcap")} == before
    coverage_is_exact(results)


def test_pieces_are_runs_of_stored_seeds_within_blocks():
    seeds = [s for s in range(2 * BLOCK + 3) if s not in (3, BLOCK + 1)]
    assert pieces(seeds) == [[0, 1, 2], list(range(4, BLOCK)), [BLOCK],
                             list(range(BLOCK + 2, 2 * BLOCK)),
                             list(range(2 * BLOCK, 2 * BLOCK + 3))]


def test_log_none_removes_stale_files_and_a_later_run_completes_them(results):
    cell = results / "smoke" / store.read_index(results, "smoke")[1]["key"]
    before = (cell / "logs" / "seeds-000000-000003.mcap").read_bytes()
    for p in store.seed_paths(cell, 2):
        p.unlink()
    run(results, "--workers", "1", "--experiments", "4", "--log", "none")
    assert names(cell, "mcap") == names(cell, "rrd") == []  # it held seed 2: stale
    res = run(results, "--workers", "1", "--experiments", "4")
    assert "nothing to compute" in res.stdout
    assert (cell / "logs" / "seeds-000000-000003.mcap").read_bytes() == before
    coverage_is_exact(results)


def test_overlapping_or_foreign_files_are_replaced(results):
    cell = results / "smoke" / store.read_index(results, "smoke")[3]["key"]
    logs = cell / "logs"
    shutil.copy(logs / "seeds-000000-000003.mcap", logs / "seeds-000002-000003.mcap")
    (logs / "seeds-000009-000012.rrd").write_bytes(b"not a recording")
    (logs / "notes.txt").write_text("kept")
    run(results, "--workers", "1", "--experiments", "4")
    assert names(cell, "mcap") == ["seeds-000000-000003.mcap"]
    assert names(cell, "rrd") == ["seeds-000000-000003.rrd"]
    assert (logs / "notes.txt").read_text() == "kept"
    coverage_is_exact(results)
    m = read_mcap(logs / "seeds-000000-000003.mcap")
    assert m["summary"].statistics.message_count == arm_mcap_messages(4, 3, 3, 50)


def test_no_rerun_and_no_mcap_write_one_format(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    run(a, "--workers", "1", "--experiments", "2", "--no-rerun")
    run(b, "--workers", "1", "--experiments", "2", "--no-mcap")
    run(c, "--workers", "1", "--experiments", "2", "--log", "none")
    assert log_files(a, "rrd") == [] and len(log_files(a, "mcap")) == 6
    assert log_files(b, "mcap") == [] and len(log_files(b, "rrd")) == 6
    assert not list(c.rglob("logs"))
    res = rerun_cli("rrd", "verify", *map(str, log_files(b, "rrd")))
    assert res.returncode == 0, res.stderr
