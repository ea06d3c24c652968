"""The Rerun writer in a child process, so that a recording that cannot be finished never
hangs ``run``.

rerun-sdk 0.41 writes a ``.rrd`` from a file-writer thread of its own. When a write fails (a
full disk, the file-size limit), that thread ends; a ``flush`` waiting for it then waits
forever, and so does ``disconnect`` after a flush that timed out (``flush(timeout_sec=...)``
bounds only the flush), and the stream's ``__del__``. A stuck native thread cannot be stopped
from Python, but a process can: the parent sends the job's arrays to a child that runs the
unchanged writer (:func:`bench.logs.rerun_log.write`) on the temporary name, checks the result
with Rerun's own reader, and answers. The parent watches the file grow; when it stops growing
for :data:`STALL_S` seconds (or for :data:`FAST_FAIL_S` seconds while the disk is full or the
file is at the file-size limit), the child is killed and the write is a failure, which the
caller turns into a one-line error (storage) or an error record for that log (anything else).

The child's stderr (Rerun's Rust log lines, e.g. ``Failed to write ... (os error 27)``) goes to
a file, not to the user's terminal; on a failure the parent reads the ``os error`` from it. The
child ignores Ctrl-C (the parent decides), dies with the parent (``PR_SET_PDEATHSIG``, a closed
pipe), and is replaced after every failure (its Rerun state may be stuck). Start-up costs about
a second, once per run, overlapped with the first jobs.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import resource
import signal
import tempfile
import time
import warnings
from multiprocessing import connection
from pathlib import Path
from typing import Any

from bench.logs import rerun_log
from bench.run.pool import describe_exit, die_with_parent

STALL_S = float(os.environ.get("REWARDLAB_LOG_STALL_S", "30"))
FAST_FAIL_S = 2.0        # no growth for this long while the storage is full: give up at once
POLL_S = 0.25
FULL_BYTES = 1 << 20     # less free space than this counts as a full disk
_OS_ERROR = re.compile(r"os error (\d+)")


class LogWriteFailed(Exception):
    """The child could not write (or finish, or check) the recording."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.errno = code


# ------------------------------------------------------------------ checks

def rrd_complete(path: Path) -> bool:
    """Cheap structural check of a ``.rrd`` (no import of rerun): the stream header at the start
    and the footer (``RRF2FOOT``) that rerun-sdk's file sink writes last. A file cut short (a
    kill, a full disk, an old run that renamed a truncated file) fails it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 64))
            tail = fh.read()
    except OSError:
        return False
    return head == b"RRF2" and b"RRF2FOOT" in tail[-16:]


def check_rrd(path: Path) -> None:
    """A recording as Rerun reads it: the footer and manifest of every store (recording and
    blueprint) are read; a file without them (cut short) is an error."""
    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "RRD file has no footer/manifest": not complete
        try:
            reader = RrdReader(path)
            stores = reader.recordings() + reader.blueprints()
            if not reader.recordings():
                raise LogWriteFailed(f"{path.name} holds no recording")
            for s in stores:
                reader.store(store=s)
        except LogWriteFailed:
            raise
        except Exception as err:  # noqa: BLE001 - any reader error means not complete
            raise LogWriteFailed(f"the written recording does not read back "
                                 f"({type(err).__name__}: {err})") from None
    if not rrd_complete(path):
        raise LogWriteFailed("the written recording has no footer")


# ------------------------------------------------------------------ the child

def _child_main(conn: connection.Connection, parent_pid: int, stderr_path: str) -> None:
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        fd = os.open(stderr_path, os.O_WRONLY | os.O_APPEND)
        os.dup2(fd, 2)
        os.close(fd)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        tmp, traj, ctx = msg
        try:
            rerun_log.write(Path(tmp), traj, ctx)
            check_rrd(Path(tmp))
        except BaseException as err:  # noqa: BLE001 - reported, then this child is replaced
            reply: tuple[str, Any] = ("error", f"{type(err).__name__}: {err}")
        else:
            reply = ("ok", None)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


# ------------------------------------------------------------------ the parent's side

def storage_full(path: Path, size: int) -> int | None:
    """ENOSPC / EFBIG when the folder of ``path`` has (almost) no space left or the file is at
    this process's file-size limit (the child inherits it); else None."""
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and size >= soft - 4096:
        return errno.EFBIG
    try:
        st = os.statvfs(path.parent)
    except OSError:
        return None
    free = (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize
    if free < FULL_BYTES:
        return errno.ENOSPC
    return None


class RrdWriter:
    """One child process at a time; :meth:`write` blocks until the file is written or the
    write has failed (:class:`LogWriteFailed`, with ``errno`` when the storage refused it)."""

    def __init__(self) -> None:
        import multiprocessing as mp
        self.ctx = mp.get_context("spawn")
        self.proc: Any = None
        self.conn: connection.Connection | None = None
        self.stderr_path: str | None = None
        self._mark = 0  # where this write's lines start in the child's stderr file

    def start(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            return
        self.stop()
        try:
            fd, self.stderr_path = tempfile.mkstemp(prefix="rewardlab-rrd-", suffix=".log")
            os.close(fd)
        except OSError:
            self.stderr_path = os.devnull
        parent, child = self.ctx.Pipe(duplex=True)
        self.proc = self.ctx.Process(target=_child_main, name="rewardlab-rrd-writer",
                                     daemon=True,
                                     args=(child, os.getpid(), self.stderr_path))
        self.proc.start()
        child.close()
        self.conn = parent

    def stop(self) -> None:
        if self.conn is not None:
            with contextlib.suppress(Exception):
                self.conn.send(None)
            with contextlib.suppress(Exception):
                self.conn.close()
            self.conn = None
        if self.proc is not None:
            self.proc.join(timeout=2.0)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(timeout=5.0)
            self.proc = None
        if self.stderr_path and self.stderr_path != os.devnull:
            with contextlib.suppress(OSError):
                os.unlink(self.stderr_path)
        self.stderr_path = None

    def _kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
        self.stop()

    def _reported_errno(self) -> int | None:
        """The last ``os error N`` in the child's stderr (Rerun's file sink names it)."""
        if not self.stderr_path or self.stderr_path == os.devnull:
            return None
        try:
            with open(self.stderr_path, "rb") as fh:
                fh.seek(0, os.SEEK_END)
                fh.seek(max(self._mark, fh.tell() - 8192))
                text = fh.read().decode("utf-8", "replace")
        except OSError:
            return None
        found = _OS_ERROR.findall(text)
        return int(found[-1]) if found else None

    def write(self, tmp: Path, traj: Any, ctx: Any) -> None:
        try:
            self._write(tmp, traj, ctx)
        except LogWriteFailed:
            raise  # the child was replaced already
        except BaseException:
            self._kill()  # interrupted (Ctrl-C, SIGTERM) in the middle of a file: stop it now
            raise

    def _write(self, tmp: Path, traj: Any, ctx: Any) -> None:
        self.start()
        assert self.conn is not None and self.proc is not None
        self._mark = _size(Path(self.stderr_path)) if self.stderr_path else 0
        self._mark = max(self._mark, 0)
        try:
            self.conn.send((str(tmp), traj, ctx))
        except (OSError, EOFError) as err:
            self._kill()
            raise LogWriteFailed(f"the Rerun writer process is gone ({err})") from None
        last_size, last_growth = -1, time.monotonic()
        while True:
            ready = connection.wait([self.conn, self.proc.sentinel], timeout=POLL_S)
            if self.conn in ready:
                try:
                    kind, text = self.conn.recv()
                except (EOFError, OSError):
                    kind, text = "died", None
                if kind == "ok":
                    return
                code = self._reported_errno()
                size = _size(tmp)
                if kind == "died":
                    self.proc.join(timeout=1.0)
                    text = f"the Rerun writer process {describe_exit(self.proc.exitcode)}"
                self._kill()
                raise LogWriteFailed(str(text), code or storage_full(tmp, size))
            if self.proc.sentinel in ready:
                exit_code = self.proc.exitcode
                code = self._reported_errno() or storage_full(tmp, _size(tmp))
                self._kill()
                raise LogWriteFailed(f"the Rerun writer process {describe_exit(exit_code)}",
                                     code)
            now = time.monotonic()
            size = _size(tmp)
            if size != last_size:
                last_size, last_growth = size, now
                continue
            still = now - last_growth
            full = storage_full(tmp, size) if still >= FAST_FAIL_S else None
            reported = self._reported_errno() if still >= FAST_FAIL_S else None
            if full is not None or reported is not None or still >= STALL_S:
                self._kill()
                if full is not None or reported is not None:
                    code = reported if reported is not None else full
                    raise LogWriteFailed(f"Rerun's file writer stopped: {os.strerror(code)}",
                                         code)
                raise LogWriteFailed(f"the Rerun writer made no progress for {STALL_S:g} s "
                                     f"(stuck; gave up)")


def _size(path: Path) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return -1

