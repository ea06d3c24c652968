"""The Dask executor: same bits as the local executor, and a killed worker is survived."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from bench.plan.grid import Grid
from bench.run.executor import run_grid

distributed = pytest.importorskip("distributed")


def parquet_arrays(root):
    out = {}
    for p in sorted(root.rglob("*.parquet")):
        t = pq.read_table(p)
        out[str(p.relative_to(root))] = {c: t.column(c).to_numpy(zero_copy_only=False)
                                         for c in t.column_names}
    return out


FAULTS = Path(__file__).resolve().parents[1] / "faults"   # faultplugins: the sleeping policy

HANG = """name = "hang"
seed = 7
experiments = 2
trials = 2
steps = 5
[plant]
name = "arm"
[learner]
name = "policy"
[reward]
name = "quadratic"
[grid]
learner.policy = ["learners.policy:arm_pd", "faultplugins:sleeping_policy"]
"""


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster for the module (a start costs seconds); its workers (and the ones
    their nannies restart) can import the fault plugins."""
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(FAULTS))   # the nannies' processes start with this sys.path
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None,
                                      silence_logs=50) as cluster:
            yield cluster


def test_local_cluster_matches_local_and_survives_a_killed_worker(cluster, tmp_path):
    grid = Grid.load("smoke").with_overrides(trials=300)
    run_grid(grid, tmp_path / "local", workers=2, progress="none", log="none")
    victim = next(iter(cluster.workers.values())).process.pid
    killed = []

    def kill():
        os.kill(victim, signal.SIGKILL)
        killed.append(victim)

    timer = threading.Timer(2.0, kill)
    timer.start()
    summary = run_grid(grid, tmp_path / "dask", workers=2, progress="none", log="none",
                       executor="dask", scheduler=cluster.scheduler_address)
    timer.cancel()
    assert killed, "the worker was not killed during the grid"
    assert not summary.failed
    local, dask = parquet_arrays(tmp_path / "local"), parquet_arrays(tmp_path / "dask")
    assert local.keys() == dask.keys() and len(local) == 6 * 4 * 2
    for name in local:
        for col, values in local[name].items():
            assert np.array_equal(values, dask[name][col], equal_nan=values.dtype.kind == "f"), \
                (name, col)
    for p in (tmp_path / "local").rglob("*.parquet"):
        assert p.read_bytes() == (tmp_path / "dask" / p.relative_to(tmp_path / "local")).read_bytes()


def test_a_job_that_hangs_times_out_its_worker_restarts_the_rest_goes_on(cluster, tmp_path,
                                                                         monkeypatch, capsys):
    """The sleeping policy on the Dask executor with --job-timeout: its job becomes the local
    executor's error record, the other cell completes, and the worker is replaced."""
    monkeypatch.syspath_prepend(str(FAULTS))
    out = tmp_path / "out"
    pids = {n.process.pid for n in cluster.workers.values()}
    start = time.monotonic()
    summary = run_grid(Grid.parse(HANG, "hang.toml"), out, workers=2, progress="none",
                       log="none", executor="dask", scheduler=cluster.scheduler_address,
                       job_timeout=8)
    took = time.monotonic() - start
    assert took < 120, took   # the bound and start-up, generously: not a sleep of 10000 s
    by_policy = {c.label: c.key for c in summary.cells}
    sleeping = next(k for label, k in by_policy.items() if "sleeping_policy" in label)
    healthy = next(k for label, k in by_policy.items() if "arm_pd" in label)
    assert sorted(summary.computed[healthy]) == [0, 1] and healthy not in summary.errors
    records = json.loads((out / "hang" / sleeping / "errors.json").read_text())
    assert [r["seeds"] for r in records] == [[0, 1]], records
    assert records[0]["error"].startswith("did not finish within 8 s"), records
    assert not (out / "hang" / healthy / "errors.json").exists()
    lines = [line for line in capsys.readouterr().err.splitlines() if "rewardlab" in line]
    assert len(lines) == 1 and "sleeping_policy, seeds 0-1 did not finish within 8 s" in lines[0]
    with distributed.Client(cluster) as client:   # the restarted worker is back
        client.wait_for_workers(2, timeout=60)
    after = {n.process.pid for n in cluster.workers.values() if n.process is not None}
    assert len(after - pids) == 1, (pids, after)   # a fresh process: the sleeper is gone


def test_missing_scheduler_is_a_clear_error(tmp_path, capsys):
    from bench.cli import main
    code = main(["run", "smoke", "--out", str(tmp_path / "x"), "--executor", "dask",
                 "--scheduler", "tcp://127.0.0.1:9", "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach the Dask scheduler" in err
    assert not (tmp_path / "x").exists()


def test_a_server_that_is_not_a_scheduler_is_refused_quickly():
    """An HTTP server accepts the TCP connection but never answers Dask's handshake: the probe
    gives up after its bound (distributed.Client would wait forever)."""
    import http.server
    import time

    from bench.errors import RewardlabError
    from bench.run.dask_executor import check_scheduler
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        start = time.monotonic()
        with pytest.raises(RewardlabError, match="did not answer Dask's handshake within 1 s"):
            check_scheduler(f"tcp://127.0.0.1:{server.server_address[1]}", timeout=1.0)
        assert time.monotonic() - start < 10
    finally:
        server.shutdown()
        server.server_close()
    with pytest.raises(RewardlabError, match="invalid port"):
        check_scheduler("tcp://127.0.0.1:99999")
