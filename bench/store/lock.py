"""An advisory lock on a folder that one ``rewardlab`` process writes at a time.

``run`` locks the grid's results folder ``OUT/<grid>`` (not the whole ``--out``: different
grids write disjoint folders, each with its own ``index.json``, and may run side by side into
one results folder); ``nightly`` also locks its whole ``--out`` folder, because a night writes
``DIR/<date>/`` (reports, ``summary.json``) besides the grids. Readers (``claims``, ``report``,
``view``, ``verify``) never take it: every file is written to a temporary name and renamed,
so a reader sees either the old or the new complete file.

The lock is ``fcntl.flock`` on ``<folder>/.rewardlab.lock``, which records who holds it (PID,
host, command, start time) so that a second writer can say so. The kernel drops a ``flock``
when its holder dies (even by ``kill -9``), so a stale lock file never blocks anybody. The
holder deletes the file when it is done (so a finished run leaves no trace); a process that
locked a file which was deleted meanwhile sees that the path names another file (or none) and
tries again, so two holders can never both believe they have the lock. ``flock`` works across
processes on one machine and, on Linux, on NFS (emulated with byte-range locks).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bench.errors import RewardlabError

LOCK_NAME = ".rewardlab.lock"
POLL_S = 0.5


class LockBusy(RewardlabError):
    """The folder is locked by another process (and the wait, if any, ran out)."""


class FolderNotWritable(RewardlabError):
    """The lock file cannot be created: a read-only folder or file system."""


def holder(folder: Path) -> dict[str, Any]:
    """What the lock file says about its holder ({} if unreadable or empty)."""
    try:
        doc = json.loads((Path(folder) / LOCK_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def _describe(folder: Path, what: str) -> str:
    info = holder(folder)
    if not info:
        return f"{what} {folder} is in use by another rewardlab process"
    who = f"PID {info.get('pid', '?')}"
    if info.get("host") and info["host"] != socket.gethostname():
        who += f" on {info['host']}"
    cmd = info.get("command")
    since = info.get("started")
    extra = ", ".join(x for x in (f"'{cmd}'" if cmd else "", f"since {since}" if since else "")
                      if x)
    return f"{what} {folder} is in use by {who}" + (f" ({extra})" if extra else "")


def _open(path: Path) -> int:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        if err.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            raise FolderNotWritable(
                f"the results folder {path.parent} is not writable "
                f"({os.strerror(err.errno)})",
                "give a writable --out, or make this one writable") from None
        raise


@contextlib.contextmanager
def locked(folder: Path, wait: float = 0.0, what: str = "results folder",
           command: str | None = None) -> Iterator[None]:
    """Hold the lock of ``folder`` inside the block; if another process holds it, wait up to
    ``wait`` seconds (saying so once on stderr), then raise :class:`LockBusy` (exit 2)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock (said once)
        print("rewardlab: warning: no file locking on this platform; do not run two "
              "writers on one folder", file=sys.stderr)
        yield
        return
    folder = Path(folder)
    path = folder / LOCK_NAME
    deadline = time.monotonic() + max(0.0, wait)
    said = False
    while True:
        fd = _open(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if time.monotonic() >= deadline:
                hint = ("wait for it to finish (or rerun with --wait SECONDS)" if wait <= 0
                        else f"still busy after waiting {wait:g} s; try again later")
                raise LockBusy(_describe(folder, what), hint) from None
            if not said:
                print(f"rewardlab: {_describe(folder, what)}; waiting up to {wait:g} s",
                      file=sys.stderr, flush=True)
                said = True
            time.sleep(POLL_S)
            continue
        except BaseException:
            os.close(fd)
            raise
        # The holder before us deletes the file when it is done: if the path now names another
        # file (or none), the lock we hold is on a deleted file and protects nothing.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "command": command or " ".join(["rewardlab", *sys.argv[1:]]),
                  "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        with contextlib.suppress(OSError):  # the record is informative; the flock is the lock
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        yield
    finally:
        # Delete before unlocking: whoever locks the file next finds it gone and retries.
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)
