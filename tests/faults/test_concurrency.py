"""Case 3: two writers on one results folder. The second waits (--wait) or says who holds
the folder (exit 2); never a traceback, never a file of the other's deleted under it; the final
results equal one run's."""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

from conftest import ROOT, grid_text
from faults_helpers import assert_complete, data_files, no_traceback, one_line_error

RUN = ("--workers", "1", "--progress", "none")
HOLD = """import select, sys
from bench.store.lock import locked
with locked(sys.argv[1], command="test holder"):
    print("held", flush=True)
    select.select([sys.stdin], [], [], float(sys.argv[2]))   # a line on stdin releases it
"""


def _both(procs, timeout=180):
    out = []
    for p in procs:
        try:
            stdout, stderr = p.communicate(timeout=timeout)
        finally:
            p.kill()
        out.append((p.returncode, stdout, stderr))
    return out


def test_two_runs_at_once(cli, grids, reference, tmp_path):
    """Started together: one computes; the other exits 2 naming the holder's PID (or, if it
    came after the first had finished, finds nothing to compute). The results are one run's."""
    out = tmp_path / "out"
    args = ("run", grids / "engel.toml", "--out", out, *RUN)
    results = _both([cli.popen(*args), cli.popen(*args)])
    for _, _, stderr in results:
        no_traceback(stderr)
    assert sorted(code for code, _, _ in results) in ([0, 0], [0, 2]), results
    for code, stdout, stderr in results:
        if code == 2:
            line = one_line_error(SimpleNamespace(returncode=code, stderr=stderr),
                                  f"results folder {out / 'engel2014'} is in use by PID")
            assert "'rewardlab run" in line and "--wait SECONDS" in line
        else:
            assert stderr == "", stderr
    assert data_files(out) == data_files(reference)
    assert assert_complete(out) == assert_complete(reference)


def test_second_writer_names_the_holder_or_waits(cli, grids, reference, fault_env, tmp_path):
    """Deterministically: while another process holds the grid folder, run exits 2 at once
    naming its PID and command; with --wait it says so once, waits, then runs (the holder lets
    go when the waiting run has said so)."""
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out / "engel2014"), "120"],
                              env=fault_env, cwd=ROOT, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    waiting = None
    try:
        assert holder.stdout.readline() == "held\n"
        res = cli("run", grids / "engel.toml", "--out", out, *RUN, timeout=60)
        one_line_error(res, f"results folder {out / 'engel2014'} is in use by PID "
                            f"{holder.pid} ('test holder', since ", "--wait SECONDS")
        assert not (out / "engel2014" / "index.json").exists()
        waiting = cli.popen("run", grids / "engel.toml", "--out", out, *RUN, "--wait", "90")
        said = waiting.stderr.readline()
        assert holder.poll() is None  # the run said it waits while the folder was still held
        holder.communicate("go\n", timeout=30)
        assert holder.returncode == 0
        _, more = waiting.communicate(timeout=120)
    finally:
        for p in (holder, waiting):
            if p is not None:
                p.kill()
                p.wait(timeout=10)
    assert waiting.returncode == 0, said + more
    lines = (said + more).strip().splitlines()
    assert len(lines) == 1 and f"is in use by PID {holder.pid}" in lines[0] and \
        "waiting up to 90 s" in lines[0], said + more
    assert data_files(out) == data_files(reference)
    assert_complete(out)


def test_two_nightlies_at_once(cli, tmp_path):
    """Two nightlies on one folder: one runs the night, the other exits 2 naming it (no
    traceback); the night's summary is whole. A corrupt summary of an earlier night is skipped
    with one warning line, not a failure."""
    grid = tmp_path / "night.toml"
    grid.write_text(grid_text(name="night"))
    night = tmp_path / "nightly"
    (night / "2026-12-01").mkdir(parents=True)
    (night / "2026-12-01" / "summary.json").write_text('{"date": "2026-12-01", "claims": {')
    args = ("nightly", grid, "--out", night, *RUN, "--date", "2026-12-02", "--log", "none")
    results = _both([cli.popen(*args), cli.popen(*args)])
    assert sorted(code for code, _, _ in results) == [0, 2], results
    for code, stdout, stderr in results:
        no_traceback(stderr)
        lines = [line for line in stderr.splitlines() if line.strip()]
        if code == 2:
            assert len(lines) == 1 and f"nightly folder {night} is in use by PID" in lines[0]
        else:
            assert lines == [f"rewardlab: warning: skipping the corrupt summary "
                             f"{night / '2026-12-01' / 'summary.json'} (JSONDecodeError); "
                             f"comparing with the night before it"], stderr
            assert "previous night: none" in stdout and "no regression" in stdout
    summary = json.loads((night / "2026-12-02" / "summary.json").read_text())
    assert summary["previous"] is None and list(summary["metrics"]) == ["night"]
    assert_complete(night)
