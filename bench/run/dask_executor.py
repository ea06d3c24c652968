"""The scale-out executor: the same (cell, seed chunk) jobs as tasks on a Dask cluster.

Without a scheduler address it starts a ``distributed.LocalCluster`` of worker processes on
loopback (one thread each, dashboard off); with ``tcp://HOST:PORT`` it connects to an existing
cluster (``dask scheduler`` + ``dask worker``, or dask-jobqueue on SLURM). Workers compute and
return the arrays; this process, which owns the results folder, writes them, so workers need no
shared filesystem. A task whose worker dies is rescheduled by Dask; a task that raises is retried
``retries`` times before it becomes an error record. Results are bit-identical to the local
executor: the job function and the seeds are the same.
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Callable
from typing import Any
from urllib.parse import urlparse

from bench.errors import RewardlabError
from bench.run.jobs import THREAD_VARS, JobOutcome, one_blas_thread
from bench.run.worker import execute_job

INSTALL_HINT = "install the extra: pip install 'rewardlab[dask]'"


def require_distributed() -> Any:
    """``distributed``, imported here rather than at the top: it is an optional extra, and
    importing it costs every run on the local executor (and ``rewardlab --help``) its start-up."""
    try:
        import distributed
    except ImportError:
        raise RewardlabError("the dask executor needs dask.distributed, which is not installed",
                             INSTALL_HINT) from None
    return distributed


# the bound of the scheduler probe (below); a real scheduler answers in milliseconds
PROBE_TIMEOUT_S = float(os.environ.get("REWARDLAB_DASK_PROBE_S", "10"))


def check_scheduler(address: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Fail fast, before anything is written, unless a Dask scheduler answers at ``address``.

    A TCP connection is not enough: anything listening on the port accepts it, and
    ``distributed.Client(timeout=...)`` bounds only the connection, not the handshake that
    follows, so a server that never answers it (an HTTP server) hangs the client forever. The
    probe asks for the scheduler's identity over Dask's own protocol, all of it (connect,
    handshake, reply) bounded by ``timeout`` seconds."""
    bad = RewardlabError(f"scheduler address '{address}' is not tcp://HOST:PORT",
                         "give e.g. --scheduler tcp://127.0.0.1:8786")
    url = urlparse(address if "://" in address else f"tcp://{address}")
    try:
        port = url.port
    except ValueError:  # e.g. tcp://127.0.0.1:99999: "Port out of range 0-65535"
        raise RewardlabError(f"scheduler address '{address}' has an invalid port (1-65535)",
                             "give e.g. --scheduler tcp://127.0.0.1:8786") from None
    if url.scheme not in ("tcp", "tls") or not url.hostname or not port:
        raise bad
    try:
        socket.create_connection((url.hostname, port), timeout=5).close()
    except OSError as err:
        raise RewardlabError(f"cannot reach the Dask scheduler at {address}: {err}",
                             "start it (dask scheduler) or check the address") from None
    if url.scheme != "tcp":
        return  # tls needs the cluster's certificates: the client checks it
    info = _identity(f"tcp://{url.hostname}:{port}", timeout)
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        kind = info.get("type") if isinstance(info, dict) else None
        raise RewardlabError(
            f"{address} is {'a Dask ' + str(kind) if kind else 'not a Dask scheduler'}, not "
            f"a scheduler", "give the scheduler's address (dask scheduler prints it)")


def _identity(address: str, timeout: float) -> Any:
    """The server's answer to Dask's ``identity`` request, or a RewardlabError."""
    distributed = require_distributed()

    async def ask() -> Any:
        remote = distributed.core.rpc(address, timeout=timeout)
        try:
            return await remote.identity()
        finally:
            await remote.close_rpc()

    async def bounded() -> Any:
        return await asyncio.wait_for(ask(), timeout)

    try:
        return asyncio.run(bounded())
    except (asyncio.TimeoutError, TimeoutError):
        problem = f"the server at {address} did not answer Dask's handshake within {timeout:g} s"
    except Exception as err:  # noqa: BLE001 - any protocol failure: not a scheduler
        problem = (f"the server at {address} does not speak Dask's protocol "
                   f"({type(err).__name__}: {' '.join(str(err).split())[:200]})")
    raise RewardlabError(f"{problem}: it is not a Dask scheduler",
                         "give the scheduler's address (dask scheduler prints it)")


def run_job_or_raise(cell: Any, job: Any, keep: str = "all") -> Any:
    """Run one job on a worker; an exception propagates so that Dask retries the task."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    outcome = execute_job(cell, job, progress=lambda steps: None, keep=keep)
    if outcome.error is not None:
        raise RuntimeError(outcome.error)
    return outcome


def run_dask(cells: list[Any], jobs: list[Any], workers: int, scheduler: str | None,
             finish: Callable[[Any], None], advance: Callable[[int], None],
             retries: int = 2, keep: str = "all") -> None:
    """Submit every job, write each outcome (``finish``) as it arrives."""
    distributed = require_distributed()

    cluster = None
    if scheduler is None:
        with one_blas_thread():
            cluster = distributed.LocalCluster(n_workers=max(1, min(workers, len(jobs))),
                                               threads_per_worker=1, processes=True,
                                               host="127.0.0.1", dashboard_address=None,
                                               silence_logs=40)
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except OSError as err:
            raise RewardlabError(f"cannot reach the Dask scheduler at {scheduler}: {err}",
                                 "start it (dask scheduler) or check the address") from None
    try:
        futures = {}
        for job in jobs:
            fut = client.submit(run_job_or_raise, cells[job.cell], job, keep, retries=retries,
                                pure=False, key=f"rewardlab-{cells[job.cell].key}-"
                                                f"{job.seeds[0]}-{job.seeds[-1]}")
            futures[fut] = job
        steps = {id(j): len(j.seeds) * cells[j.cell].trials * cells[j.cell].steps for j in jobs}
        for fut in distributed.as_completed(list(futures)):
            job = futures[fut]
            try:
                outcome = fut.result()
            except Exception as err:  # noqa: BLE001 - retries exhausted: an error record
                outcome = JobOutcome(job, error=f"{type(err).__name__}: {err}")
            finish(outcome)
            advance(steps[id(job)])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
