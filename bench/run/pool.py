"""A process pool of our own, in which a dead worker costs only the job it was running.

``concurrent.futures.ProcessPoolExecutor`` marks the whole pool broken when one worker dies
(``kill -9``, a plugin that segfaults or calls ``os._exit``, the OOM killer) and fails every
pending job with it; it also cannot tell which job killed it. Here every worker is a
spawn-context :class:`multiprocessing.Process` with a pipe of its own that runs one job at a
time, and the parent waits on the pipes and the process sentinels together
(:func:`multiprocessing.connection.wait`). When a worker dies, the job it held (and only that
job) is handed to a fresh worker, at most :data:`RETRIES` times, and then reported failed.

Workers never outlive the parent: on Linux each asks the kernel for ``SIGKILL`` when its parent
dies (``prctl(PR_SET_PDEATHSIG)``, which covers a ``kill -9`` of the parent), every worker exits
when its pipe closes (between jobs, on any platform), and the parent kills them on its way out
(Ctrl-C, ``SIGTERM`` turned into an exception by the CLI, an error). Workers ignore ``SIGINT``:
Ctrl-C reaches the whole process group, and the parent alone decides what to do with it, so no
worker prints a traceback.

Worker start-up (spawn: a fresh interpreter and its imports) is paid once per worker and per
replacement, not per job, and ``prestart`` lets it overlap the caller's own work.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import pickle
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing import connection
from typing import Any

# A job whose worker dies is run again at most this many times (so three attempts in all, the
# same as the Dask executor's task retries). One retry covers a one-off death (a stray kill,
# the OOM killer picking a worker while a neighbour's job peaked); a second covers that
# happening again under the same pressure. A job that kills its worker deterministically (a
# plugin that segfaults) costs three runs of that job, never the rest of the grid.
RETRIES = 2
SHUTDOWN_GRACE_S = 5.0   # a worker told to stop (pipe closed) is killed after this
POLL_S = 0.5             # how often the parent wakes up when nothing happens
STALL_NOTE_S = 60.0      # a job silent this long is shown (a healthy trial rarely takes this)

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """In a child process: get ``SIGKILL`` when the parent dies (Linux), and exit now if it is
    already gone (it may have died before the request was made)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


@contextlib.contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` with ``values`` while a child is started (spawn copies the environment)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, old in saved.items():
            if old is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = old


class _PipeSink:
    """What a worker's initializer gets to report progress: ``put(steps)`` on its pipe."""

    def __init__(self, conn: connection.Connection) -> None:
        self._conn = conn

    def put(self, steps: int) -> None:
        self._conn.send(("progress", None, steps))


def _worker_main(conn: connection.Connection, parent_pid: int,
                 initializer: Callable[..., None] | None, initargs: tuple) -> None:
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C (and stops us)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if initializer is not None:
        initializer(_PipeSink(conn), *initargs)
    conn.send(("ready", None, 0))   # a job's time limit counts from here, not from our start
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):   # the parent is gone or closed our pipe: stop
            return
        if msg is None:  # told to stop, between jobs: nothing of ours is left to write
            _exit_now()
        index, fn, args = msg
        try:
            result = fn(*args)
        except BaseException as err:  # noqa: BLE001 - reported to the parent, never lost
            reply = ("error", index, f"{type(err).__name__}: {err}\n"
                                     f"{traceback.format_exc(limit=8)}")
        else:
            reply = ("done", index, result)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


def _exit_now() -> None:
    """Exit at once (output flushed): a normal interpreter exit of a worker that loaded the
    compiled kernels spends a few tenths of a second tearing down numba and LLVM, which the
    parent's ``close`` would wait for at the end of every run."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def describe_exit(code: int | None) -> str:
    """A worker's exit code in words: the signal that killed it, or its exit status."""
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        extra = {"SIGSEGV": " (segmentation fault)", "SIGKILL": " (killed, e.g. kill -9 or "
                 "the out-of-memory killer)", "SIGBUS": " (bus error)",
                 "SIGABRT": " (aborted)"}.get(name, "")
        return f"was killed by {name}{extra}"
    return f"exited with status {code}"


@dataclass
class _Worker:
    process: Any
    conn: connection.Connection
    index: int | None = None       # the job it runs
    progress: int = 0              # progress it reported for that job
    clock: float = 0.0             # when it got that job or last reported progress
    reported: bool = False         # whether it reported progress for that job
    stalled: bool = False          # whether its silence was already shown
    ready: bool = False            # whether its start-up (imports, initializer) is over


@dataclass
class PoolReport:
    retried: dict[int, list[str]] = field(default_factory=dict)  # job index -> deaths


class Pool:
    """Run ``fn(*args)`` for each item of ``jobs`` on ``workers`` processes.

    Callbacks (all in the calling thread): ``on_done(index, result)``; ``on_error(index,
    text)`` when the job raised (not retried: an exception is deterministic) or when its
    worker died more than ``retries`` times; ``on_progress(steps)`` for what workers report
    (negative when a dead worker's job is rolled back); ``on_retry(index, reason, attempt)``.
    ``limits[index]``: (seconds before the job's first progress report, seconds between two)
    after which its worker is killed and replaced and the job reported through ``on_error``
    (or ``on_timeout``) with ``timed_out(seconds)`` (not retried: a job that hangs would hang
    again);
    ``on_stall(index, seconds, limit)`` once per silence that passes :data:`STALL_NOTE_S`.
    An exception raised by a callback stops the pool (every worker is killed) and propagates.
    """

    def __init__(self, workers: int, *, initializer: Callable[..., None] | None = None,
                 initargs: tuple = (), env: dict[str, str] | None = None,
                 retries: int = RETRIES) -> None:
        self.ctx = multiprocessing.get_context("spawn")
        self.size = max(1, workers)
        self.initializer = initializer
        self.initargs = initargs
        self.env = env or {}
        self.retries = retries
        self.workers: list[_Worker] = []

    # ------------------------------------------------------------ workers

    def prestart(self, count: int | None = None) -> None:
        """Start ``count`` (default: the pool size) idle workers now, so that their start-up
        (a fresh interpreter, imports) overlaps whatever the caller does before ``run``."""
        while len(self.workers) < min(self.size, self.size if count is None else count):
            self._start()

    def _start(self) -> _Worker:
        parent, child = self.ctx.Pipe(duplex=True)
        proc = self.ctx.Process(target=_worker_main, name="rewardlab-worker", daemon=True,
                                args=(child, os.getpid(), self.initializer, self.initargs))
        with environment(self.env):
            proc.start()
        child.close()  # ours is the parent end: the worker sees EOF when we close it or die
        w = _Worker(proc, parent)
        self.workers.append(w)
        return w

    def _discard(self, w: _Worker) -> None:
        with contextlib.suppress(Exception):
            w.conn.close()
        if w.process.is_alive():
            w.process.kill()
        w.process.join(timeout=SHUTDOWN_GRACE_S)
        if w in self.workers:
            self.workers.remove(w)

    def close(self, graceful: bool = True) -> None:
        """Stop every worker: ask (close the pipe), wait a little, then kill."""
        workers = list(self.workers)
        for w in workers:
            if graceful and w.index is None:
                with contextlib.suppress(Exception):
                    w.conn.send(None)
            with contextlib.suppress(Exception):
                w.conn.close()
        deadline = time.monotonic() + (SHUTDOWN_GRACE_S if graceful else 0.0)
        for w in workers:
            if graceful:
                w.process.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
            w.process.join(timeout=SHUTDOWN_GRACE_S)
        self.workers.clear()

    # ------------------------------------------------------------ running

    def run(self, jobs: Sequence[tuple[Callable[..., Any], tuple]], *,
            on_done: Callable[[int, Any], None], on_error: Callable[[int, str], None],
            on_progress: Callable[[int], None] = lambda steps: None,
            on_retry: Callable[[int, str, int], None] | None = None,
            limits: Sequence[tuple[float, float]] | None = None,
            timed_out: Callable[[float], str] = lambda s: f"did not finish within {s:g} s",
            on_stall: Callable[[int, float, float], None] | None = None,
            on_timeout: Callable[[int, str], None] | None = None) -> PoolReport:
        report = PoolReport()
        pending: deque[int] = deque(range(len(jobs)))
        deaths: dict[int, list[str]] = {}
        ok = False
        try:
            while pending or any(w.index is not None for w in self.workers):
                self._hand_out(pending, jobs)
                busy = {w.conn: w for w in self.workers if w.index is not None}
                sentinels = {w.process.sentinel: w for w in busy.values()}
                ready = connection.wait([*busy, *sentinels], timeout=POLL_S)
                dead: list[_Worker] = []
                finished: list[tuple[str, int, Any]] = []
                for obj in ready:
                    w = busy.get(obj) or sentinels[obj]
                    if w in dead:
                        continue
                    if not self._drain(w, finished, on_progress):
                        dead.append(w)
                for w in dead:
                    index, rolled = w.index, w.progress
                    w.index = None
                    # its pipe may close a moment before the process is reaped
                    w.process.join(timeout=SHUTDOWN_GRACE_S)
                    reason = describe_exit(w.process.exitcode)
                    self._discard(w)
                    if index is None:
                        continue  # died between jobs: nothing lost
                    if rolled:
                        on_progress(-rolled)
                    deaths.setdefault(index, []).append(reason)
                    if len(deaths[index]) <= self.retries:
                        report.retried[index] = deaths[index]
                        if on_retry is not None:
                            on_retry(index, reason, len(deaths[index]) + 1)
                        pending.appendleft(index)  # again at once, on a fresh worker
                    else:
                        finished.append(("error", index,
                                         (f"its worker process {reason}, "
                                          f"{len(deaths[index])} times (every attempt)")))
                if limits is not None:
                    self._watch(limits, finished, on_progress, timed_out, on_stall)
                # The workers whose jobs finished start their next ones before the parent
                # stores the results (on_done writes files and logs): a worker does not sit
                # idle while the parent writes.
                self._hand_out(pending, jobs)
                for kind, index, value in finished:
                    callback = {"done": on_done, "timeout": on_timeout or on_error}
                    callback.get(kind, on_error)(index, value)
            ok = True
        finally:
            self.close(graceful=ok)
        return report

    def _watch(self, limits: Sequence[tuple[float, float]],
               finished: list[tuple[str, int, Any]], on_progress: Callable[[int], None],
               timed_out: Callable[[float], str],
               on_stall: Callable[[int, float, float], None] | None) -> None:
        """Stop the jobs silent for longer than their limit (their workers are killed and
        replaced later by ``_hand_out``); show the ones silent for long. A worker still
        starting is not timed (a fresh interpreter's imports are not the job's)."""
        now = time.monotonic()
        for w in [w for w in self.workers if w.index is not None and w.ready]:
            first, between = limits[w.index]
            allowed = between if w.reported else first
            silent = now - w.clock
            if silent > allowed:
                index, rolled = w.index, w.progress
                w.index = None
                self._discard(w)
                if rolled:
                    on_progress(-rolled)
                finished.append(("timeout", index, timed_out(allowed)))
            elif silent > STALL_NOTE_S and not w.stalled and on_stall is not None:
                w.stalled = True
                on_stall(w.index, silent, allowed)

    def _hand_out(self, pending: deque[int], jobs: Sequence[tuple[Callable[..., Any], tuple]]
                  ) -> None:
        """Pending jobs to idle workers first, then to fresh ones up to the pool size."""
        for w in [w for w in self.workers if w.index is None]:
            if not pending:
                break
            self._assign(w, pending.popleft(), jobs)
        while pending and len(self.workers) < self.size:
            self._assign(self._start(), pending.popleft(), jobs)

    def _assign(self, w: _Worker, index: int, jobs: Sequence[tuple[Callable[..., Any], tuple]]
                ) -> None:
        fn, args = jobs[index]
        w.index, w.progress = index, 0
        w.clock, w.reported, w.stalled = time.monotonic(), False, False
        try:
            w.conn.send((index, fn, args))
        except (pickle.PicklingError, TypeError, AttributeError):
            w.index = None
            raise
        except (BrokenPipeError, EOFError, OSError):
            pass  # the worker died already: its sentinel is ready, the job is retried

    def _drain(self, w: _Worker, finished: list[tuple[str, int, Any]],
               on_progress: Callable[[int], None]) -> bool:
        """Read every message the worker has sent (its finished job into ``finished`` as
        ("done" or "error", index, value)); False if it is dead."""
        while True:
            try:
                if not w.conn.poll():
                    break
                kind, index, value = w.conn.recv()
            except (EOFError, OSError):
                return False
            except Exception as err:  # noqa: BLE001 - e.g. a result that cannot be unpickled
                index, w.index, w.progress = w.index, None, 0
                if index is not None:
                    finished.append(("error", index, (f"its result could not be read: "
                                                      f"{type(err).__name__}: {err}")))
                return False  # the stream may be out of step: replace the worker
            if kind == "ready":
                w.ready = True
                if not w.reported:
                    w.clock = time.monotonic()
                continue
            if kind == "progress":
                w.progress += value
                w.clock, w.reported, w.stalled = time.monotonic(), True, False
                on_progress(value)
                continue
            w.index, w.progress = None, 0
            finished.append((kind, index, value))
        return w.process.is_alive()
