"""Case 6: stale or damaged derived files never block: run rewrites them from the stored
data (without recomputing a seed), and readers name the file and the fix in one line."""

from __future__ import annotations

import json

from conftest import copy_results
from faults_helpers import assert_complete, data_files, one_line_error, tmpfs

RUN = ("--workers", "1", "--progress", "none")


def test_missing_trajectory_info_and_corrupt_meta_are_rewritten(cli, grids, reference,
                                                                tmp_path):
    out = copy_results(reference, tmp_path / "out")
    index = json.loads((out / "engel2014" / "index.json").read_text())
    first, second = (out / "engel2014" / c["key"] for c in index["cells"][:2])
    info = (first / "trajectory_info.json").read_bytes()
    (first / "trajectory_info.json").unlink()
    (second / "meta.json").write_text('{"versions": ')
    res = cli("claims", "engel2014", "--results", out, "--seed", "7")
    one_line_error(res, "trajectory_info.json is missing", "rerun `rewardlab run`")
    before = data_files(out)
    res = cli("run", grids / "engel.toml", "--out", out, *RUN, "--log", "none")
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert "nothing to compute" in res.stdout
    assert res.stdout.count("(rewrote trajectory_info.json)") == 1
    assert res.stdout.count("(rewrote meta.json)") == 1
    assert (first / "trajectory_info.json").read_bytes() == info  # exactly what the runner wrote
    meta = json.loads((second / "meta.json").read_text())
    assert meta["repaired"] is True and meta["key"] == second.name
    assert data_files(out) == before  # no seed recomputed
    res = cli("claims", "engel2014", "--results", out, "--seed", "7")
    assert res.returncode in (0, 1) and "Traceback" not in res.stderr, res.stderr
    assert "T3-quadratic" in res.stdout


def test_corrupt_index_and_truncated_logs_are_rewritten(cli, grids, reference, tmp_path):
    """index.json is derived from the grid; a log cut short under its final name (as older
    versions renamed a truncated .rrd) is rewritten from the Parquet files."""
    out = copy_results(reference, tmp_path / "out")
    (out / "engel2014" / "index.json").write_text("{")
    rrd = sorted(out.rglob("seeds-*.rrd"))[0]
    mcap = sorted(out.rglob("seeds-*.mcap"))[1]
    for p in (rrd, mcap):
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    res = cli("run", grids / "engel.toml", "--out", out, *RUN)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert "nothing to compute" in res.stdout
    assert (out / "engel2014" / "index.json").read_bytes() == \
        (reference / "engel2014" / "index.json").read_bytes()
    assert data_files(out) == data_files(reference)  # the MCAP rewritten byte for byte
    assert_complete(out)


def test_report_is_all_or_nothing_on_a_full_disk(cli, reference, tmp_path):
    with tmpfs(tmp_path / "disk", "200k") as disk:
        res = cli("report", reference, "--paper", "engel2014", "-o", disk / "report")
        one_line_error(res, "No space left on device (ENOSPC)")
        assert list(disk.iterdir()) == []  # neither PNGs nor a half page, no temporary folder
