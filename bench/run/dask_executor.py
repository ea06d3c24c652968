"""The scale-out executor: the same (cell, seed chunk) jobs as tasks on a Dask cluster.

Without a scheduler address it starts a ``distributed.LocalCluster`` of worker processes on
loopback (one thread each, dashboard off); with ``tcp://HOST:PORT`` it connects to an existing
cluster (``dask scheduler`` + ``dask worker``, or dask-jobqueue on SLURM). Workers compute and
return the arrays; this process, which owns the results folder, writes them, so workers need no
shared filesystem. A task whose worker dies is rescheduled by Dask; a task that raises is retried
``retries`` times before it becomes an error record. Results are bit-identical to the local
executor: the job function and the seeds are the same.

Job timeout, as on the local executor (:mod:`bench.run.timeout`): a task tells this process when
it starts and after every trial (Dask events on :data:`PROGRESS_TOPIC`, sent by the worker to
the scheduler and on to this client); a task silent for longer than its bound is cancelled and
its worker restarted (its nanny starts a fresh process: a Python thread that never returns
cannot be stopped otherwise), and the job becomes the same error record ("did not finish
within ..."); the rest of the grid goes on. A task still queued is not timed, nor one whose
worker died (Dask reschedules it; its clock starts again when it starts again).
"""

from __future__ import annotations

import asyncio
import os
import queue
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlparse

from bench.errors import RewardlabError
from bench.run.jobs import THREAD_VARS, JobOutcome, one_blas_thread
from bench.run.pool import STALL_NOTE_S
from bench.run.timeout import message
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


PROGRESS_TOPIC = "rewardlab-progress"
POLL_S = 0.2            # how often the client looks at the clocks between two finished tasks
RESTART_TIMEOUT_S = 60  # for a nanny to replace the worker of a task that timed out


def _report(key: str, steps: int) -> None:
    """On a worker: the task ``key`` has started (``steps`` 0) or advanced by ``steps``."""
    worker = require_distributed().get_worker()
    worker.log_event(PROGRESS_TOPIC, {"key": key, "steps": steps, "worker": worker.address})


def run_job_or_raise(cell: Any, job: Any, keep: str = "all", key: str | None = None) -> Any:
    """Run one job on a worker; an exception propagates so that Dask retries the task. With
    ``key`` (the task's), its start and its steps are reported to the client."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")

    def progress(steps: int) -> None:
        if key is not None:
            _report(key, steps)

    progress(0)
    outcome = execute_job(cell, job, progress=progress, keep=keep)
    if outcome.error is not None:
        raise RuntimeError(outcome.error)
    return outcome


@dataclass
class _Clock:
    """A started task's silence: since ``since``, on ``worker``; ``reported`` once it made
    progress (the bound between reports applies from then on)."""

    since: float
    worker: str
    reported: bool = False
    stalled: bool = False


class _Clocks:
    """The clocks of the started tasks, fed by the workers' events (:func:`_report`). The
    events arrive on the client's event-loop thread: they are queued and read by the thread
    that runs the grid."""

    def __init__(self) -> None:
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.running: dict[str, _Clock] = {}

    def handler(self, event: tuple[float, Any]) -> None:
        self.events.put(event[1])

    def update(self) -> None:
        now = time.monotonic()
        while True:
            try:
                msg = self.events.get_nowait()
            except queue.Empty:
                return
            if not isinstance(msg, dict) or "key" not in msg:
                continue
            if msg.get("steps"):
                clock = self.running.setdefault(msg["key"], _Clock(now, str(msg.get("worker"))))
                clock.since, clock.reported, clock.stalled = now, True, False
            else:  # a (re)start, e.g. after the worker died: the clock starts again
                self.running[msg["key"]] = _Clock(now, str(msg.get("worker")))


def run_dask(cells: list[Any], jobs: list[Any], workers: int, scheduler: str | None,
             finish: Callable[[Any], None], advance: Callable[[int], None],
             retries: int = 2, keep: str = "all",
             limits: Sequence[tuple[float, float]] | None = None,
             on_timeout: Callable[[int, str], None] | None = None,
             on_stall: Callable[[int, float, float], None] | None = None,
             note: Callable[[str], None] | None = None) -> None:
    """Submit every job, write each outcome (``finish``) as it arrives.

    ``limits[i]``: (seconds before job i's first report, seconds between two), as
    :func:`bench.run.timeout.job_bound` gives; a job silent for longer is cancelled, its worker
    restarted, and ``on_timeout(i, text)`` called with its error record
    (:func:`bench.run.timeout.message`) instead of ``finish`` (which it may call with it).
    ``on_stall(i, seconds, allowed)`` once per silence longer than
    :data:`bench.run.pool.STALL_NOTE_S`; ``note(line)`` for a worker that could not be
    restarted."""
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
    clocks = _Clocks() if limits is not None else None
    try:
        if clocks is not None:
            client.subscribe_topic(PROGRESS_TOPIC, clocks.handler)
        futures = {}
        for i, job in enumerate(jobs):
            key = f"rewardlab-{cells[job.cell].key}-{job.seeds[0]}-{job.seeds[-1]}"
            fut = client.submit(run_job_or_raise, cells[job.cell], job, keep,
                                key if clocks is not None else None, retries=retries,
                                pure=False, key=key)
            futures[fut] = i
        steps = [len(j.seeds) * cells[j.cell].trials * cells[j.cell].steps for j in jobs]
        by_key = {fut.key: fut for fut in futures}
        left = set(futures)
        done = distributed.as_completed(list(futures))
        while left:
            if clocks is not None and not done.has_ready():
                time.sleep(POLL_S)
                clocks.update()
                for fut, seconds in _overdue(clocks, by_key, futures, left, limits,
                                             on_stall):
                    worker = clocks.running.pop(fut.key).worker
                    if fut.key not in client.processing([worker]).get(worker, ()):
                        continue  # its worker died: rescheduled, timed from its next start
                    left.discard(fut)
                    _stop(client, fut, worker, note)
                    if on_timeout is not None:
                        on_timeout(futures[fut], message(seconds))
                    advance(steps[futures[fut]])
                continue
            fut = next(done)
            if fut not in left:
                continue  # cancelled after its timeout: reported already
            left.discard(fut)
            if clocks is not None:
                clocks.running.pop(fut.key, None)
            i = futures[fut]
            try:
                outcome = fut.result()
            except Exception as err:  # noqa: BLE001 - retries exhausted: an error record
                outcome = JobOutcome(jobs[i], error=f"{type(err).__name__}: {err}")
            finish(outcome)
            advance(steps[i])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _overdue(clocks: _Clocks, by_key: dict[str, Any], futures: dict[Any, int], left: set,
             limits: Sequence[tuple[float, float]],
             on_stall: Callable[[int, float, float], None] | None) -> list[tuple[Any, float]]:
    """The running tasks silent for longer than their bound, with that bound; a task silent
    for long (but within it) is shown once per silence."""
    now, out = time.monotonic(), []
    for key, clock in clocks.running.items():
        fut = by_key.get(key)
        if fut is None or fut not in left:
            continue
        first, between = limits[futures[fut]]
        allowed = between if clock.reported else first
        silent = now - clock.since
        if silent > allowed:
            out.append((fut, allowed))
        elif silent > STALL_NOTE_S and not clock.stalled and on_stall is not None:
            clock.stalled = True
            on_stall(futures[fut], silent, allowed)
    return out


def _stop(client: Any, fut: Any, worker: str, note: Callable[[str], None] | None) -> None:
    """Cancel a task that timed out and restart its worker, the only way to end the thread that
    runs it. A worker without a nanny (``dask worker --no-nanny``) cannot be restarted: it stays
    busy with that task, which is said on ``note``."""
    client.cancel([fut], force=True)
    try:
        status = client.restart_workers([worker], timeout=RESTART_TIMEOUT_S,
                                        raise_for_error=False).get(worker)
    except Exception as err:  # noqa: BLE001 - any failure to restart: say so, go on
        status = f"{type(err).__name__}: {err}"
    if status != "OK" and note is not None:
        note(f"rewardlab: warning: could not restart the Dask worker {worker} of a job that "
             f"timed out ({status}); it stays busy until it is restarted")
