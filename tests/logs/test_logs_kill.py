"""A run killed (SIGKILL) in the middle of writing a log, then rerun, ends with complete,
readable logs, equal to an uninterrupted run's, and no temporary files."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from logs_helpers import ROOT, arm_mcap_messages, env, log_files, read_mcap, rerun_cli, rewardlab

from bench.logs import PAUSE_ENV

ARGS = ("run", "smoke", "--workers", "1", "--experiments", "2", "--progress", "none")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    res = rewardlab(*ARGS, "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize("fmt", ["rrd", "mcap"])
def test_kill_while_writing_a_log_then_rerun(tmp_path, reference, fmt):
    out, marker = tmp_path / "res", tmp_path / "paused"
    proc = subprocess.Popen([sys.executable, "-m", "bench", *ARGS, "--out", str(out)],
                            env=env(**{PAUSE_ENV: f"{fmt}:{marker}"}), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the writer never reached the pause point"
            time.sleep(0.05)
    finally:
        proc.kill()  # SIGKILL
        proc.wait(timeout=30)
        proc.stderr.close()
    assert proc.returncode == -9
    stray = list(out.rglob(f"logs/.seeds-*.{fmt}.*.tmp"))
    assert len(stray) == 1 and stray[0].stat().st_size > 0  # killed in the middle of a file
    final = stray[0].parent / stray[0].name[1:].split(f".{fmt}.")[0]
    assert not final.with_name(final.name + f".{fmt}").exists()  # no incomplete final file

    res = rewardlab(*ARGS, "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert not list(out.rglob("*.tmp"))
    for ext in ("rrd", "mcap"):
        got = [p.relative_to(out) for p in log_files(out, ext)]
        assert got == [p.relative_to(reference) for p in log_files(reference, ext)]
    for p in log_files(out, "mcap"):
        m = read_mcap(p)
        assert m["summary"].statistics.message_count == arm_mcap_messages(2, 3, 3, 50)
        assert p.read_bytes() == (reference / p.relative_to(out)).read_bytes()
    files = log_files(out, "rrd")
    verify = rerun_cli("rrd", "verify", *map(str, files))
    assert verify.returncode == 0, verify.stderr
    for p in files:
        cmp = rerun_cli("rrd", "compare", str(p), str(reference / p.relative_to(out)))
        assert cmp.returncode == 0, cmp.stderr[-2000:]
