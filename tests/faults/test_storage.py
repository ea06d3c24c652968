"""Cases 2 and 5: writes that the storage refuses. No hang, one line, nothing half-written
under a final name; with space again the run completes, equal to an undisturbed one; a
read-only folder that is complete is readable by every command."""

from __future__ import annotations

import resource
import time

import pytest
from conftest import copy_results
from faults_helpers import (
    assert_complete,
    data_files,
    one_line_error,
    read_only,
    resize_tmpfs,
    snapshot,
    tmpfs,
)

RUN = ("--workers", "2", "--progress", "none")


def _limit_file_size(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_file_size_limit_then_rerun(cli, grids, reference, tmp_path):
    """ulimit -f below a recording's size: one line within 60 s (the Rerun writer used to
    wait forever in its flush), no truncated file under its final name; without the limit
    the rerun completes and equals an undisturbed run."""
    out = tmp_path / "out"
    start = time.monotonic()
    res = cli("run", grids / "engel.toml", "--out", out, *RUN, timeout=60,
              preexec_fn=_limit_file_size(48 * 1024))
    assert time.monotonic() - start < 60
    one_line_error(res, "File too large (EFBIG)", "ulimit -f")
    assert_complete(out)
    res = cli("run", grids / "engel.toml", "--out", out, *RUN)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert data_files(out) == data_files(reference)
    recordings = [p for p in reference.rglob("seeds-*") if p.suffix in (".rrd", ".mcap")]
    assert assert_complete(out) == len(recordings) + len(list(reference.rglob("seed-*.parquet")))


def test_full_disk_then_rerun(cli, grids, reference, tmp_path):
    """A tmpfs too small for the grid: one line within 60 s, every file under its final name
    complete; the same folder with space again completes, equal to an undisturbed run, and
    ``verify`` finds no damaged file in it."""
    with tmpfs(tmp_path / "disk", "160k") as disk:
        start = time.monotonic()
        res = cli("run", grids / "engel.toml", "--out", disk, *RUN, timeout=60)
        assert time.monotonic() - start < 60
        one_line_error(res, "No space left on device (ENOSPC)", "free some space")
        assert_complete(disk)
        resize_tmpfs(disk, "64m")
        res = cli("run", grids / "engel.toml", "--out", disk, *RUN)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        assert data_files(disk) == data_files(reference)
        assert_complete(disk)
        res = cli("verify", disk)
        assert res.returncode == 0, res.stdout + res.stderr


def test_read_only_complete_folder_is_readable_by_every_command(cli, grids, reference,
                                                                tmp_path):
    """A complete results folder on a read-only mount: run says nothing to compute (and
    writes nothing, not even index.json), claims, report and view read it."""
    src = copy_results(reference, tmp_path / "src")
    before = snapshot(src)
    with read_only(src, tmp_path / "ro") as ro:
        res = cli("run", grids / "engel.toml", "--out", ro, *RUN)
        assert res.returncode == 0, res.stderr
        assert "nothing to compute" in res.stdout and res.stderr == ""
        res = cli("claims", "engel2014", "--results", ro, "--seed", "7")
        assert res.returncode in (0, 1) and "Traceback" not in res.stderr, res.stderr
        assert "T3-quadratic" in res.stdout
        res = cli("report", ro, "--paper", "engel2014", "-o", tmp_path / "report")
        assert res.returncode == 0, res.stderr
        assert (tmp_path / "report" / "report.html").is_file()
        res = cli("view", ro, "--experiment", "1")
        assert res.returncode == 0 and res.stderr == "", res.stderr
        assert "seeds-000000-000002.rrd" in res.stdout
    assert snapshot(src) == before


def test_read_only_incomplete_folder_is_one_line(cli, grids, tmp_path):
    src = tmp_path / "empty"
    src.mkdir()
    with read_only(src, tmp_path / "ro") as ro:
        res = cli("run", grids / "engel.toml", "--out", ro, *RUN)
        line = one_line_error(res, "is not writable")
        # a read-only mount (as root) or a folder without write permission (otherwise)
        assert "(Read-only file system)" in line or "(Permission denied)" in line
    assert list(src.iterdir()) == []


@pytest.mark.parametrize("where", ["file", "below-a-file"])
def test_out_naming_a_file_is_one_line(cli, grids, tmp_path, where):
    f = tmp_path / "results.txt"
    f.write_text("not a folder\n")
    out = f if where == "file" else f / "sub"
    res = cli("run", grids / "engel.toml", "--out", out, *RUN)
    one_line_error(res, "is a file, not a folder")
    assert f.read_text() == "not a folder\n" and list(tmp_path.iterdir()) == [f]
