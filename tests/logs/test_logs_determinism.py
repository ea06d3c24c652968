"""The same run twice: byte-identical .mcap files and .rrd files that `rerun rrd compare`
reports equal; logs rewritten from the Parquet data equal the ones written from memory."""

from __future__ import annotations

import shutil

from logs_helpers import log_files, rerun_cli, rewardlab


def run(out, *args, workers=2):
    res = rewardlab("run", "smoke", "--out", str(out), "--workers", str(workers), "--progress",
                    "none", *args)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr, res.stderr
    return res


def test_same_run_twice_gives_identical_logs(smoke, tmp_path):
    again = tmp_path / "again"
    run(again)
    for ext in ("mcap", "rrd"):
        ref = log_files(smoke, ext)
        other = log_files(again, ext)
        assert [p.relative_to(smoke) for p in ref] == [p.relative_to(again) for p in other]
        assert ref
    for a in log_files(smoke, "mcap") + log_files(smoke, "foxglove-layout.json"):
        assert (again / a.relative_to(smoke)).read_bytes() == a.read_bytes(), a.name
    assert log_files(smoke, "foxglove-layout.json")
    for a in log_files(smoke, "rrd"):
        res = rerun_cli("rrd", "compare", str(a), str(again / a.relative_to(smoke)))
        assert res.returncode == 0, res.stderr[-3000:]


def test_rrd_compare_tells_different_recordings_apart(smoke):
    a, b = log_files(smoke, "rrd")[:2]
    assert rerun_cli("rrd", "compare", str(a), str(b)).returncode != 0


# A rewrite from Parquet writes the files the jobs wrote: one per block of seeds
# (bench.logs.files.pieces), whatever the jobs were.
def test_logs_rewritten_from_parquet_equal_the_originals(tmp_path):
    first = tmp_path / "first"
    run(first, workers=1)
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)
    for d in copy.rglob("logs"):
        shutil.rmtree(d)
    res = run(copy)
    assert "nothing to compute" in res.stdout
    assert log_files(first, "mcap") and log_files(first, "rrd")
    for a in log_files(first, "mcap"):
        assert (copy / a.relative_to(first)).read_bytes() == a.read_bytes(), a.name
    for a in log_files(first, "rrd"):
        res = rerun_cli("rrd", "compare", str(a), str(copy / a.relative_to(first)))
        assert res.returncode == 0, res.stderr[-3000:]


def test_final_logs_from_the_final_trial_equal_logs_from_every_trial(tmp_path):
    """With --log final a worker sends back the final trial's steps only
    (``Trajectories.final_trial``); the logs written from that equal the logs rewritten from
    the stored Parquet files, which hold every trial."""
    first = tmp_path / "first"
    run(first, "--log", "final", workers=1)
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)
    for d in copy.rglob("logs"):
        shutil.rmtree(d)
    res = run(copy, "--log", "final")
    assert "nothing to compute" in res.stdout
    assert log_files(first, "mcap") and log_files(first, "rrd")
    for a in log_files(first, "mcap"):
        assert (copy / a.relative_to(first)).read_bytes() == a.read_bytes(), a.name
    for a in log_files(first, "rrd"):
        res = rerun_cli("rrd", "compare", str(a), str(copy / a.relative_to(first)))
        assert res.returncode == 0, res.stderr[-3000:]
