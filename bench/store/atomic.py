"""Atomic writes: a temporary file in the same folder, fsync, then rename.

A write that fails (a full disk, the file-size limit, a read-only folder) removes its temporary
file and raises :class:`StorageError`, one line naming the file and the cause: nothing is ever
left half-written under its final name, and the next run redoes only what is missing.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from bench.errors import RewardlabError

TMP_SUFFIX = ".tmp"

# errno values that mean "this storage cannot take the write", not a bug: the run stops with
# one line (exit 2) instead of failing every later write the same way.
STORAGE_ERRNOS = {errno.ENOSPC: "the disk is full; free some space",
                  errno.EDQUOT: "the disk quota is exhausted; free some space",
                  errno.EFBIG: "the file-size limit was reached (ulimit -f); raise it",
                  errno.EROFS: "the file system is read-only; give a writable --out",
                  errno.EACCES: "permission denied; give a writable --out",
                  errno.EPERM: "permission denied; give a writable --out",
                  errno.ENOTDIR: "a part of the path is a file, not a folder",
                  errno.EISDIR: "the path is a folder"}


class StorageError(RewardlabError):
    """A write the storage refused (full disk, file-size limit, read-only, permissions)."""


def storage_errno(err: BaseException) -> int | None:
    """The errno of a storage failure, also when a library wrapped it (pyarrow's ``OSError``
    carries it only in its message, e.g. ``[errno 28] No space left on device``)."""
    code = getattr(err, "errno", None)
    if code in STORAGE_ERRNOS:
        return code
    text = str(err).lower()
    for code, name in ((errno.ENOSPC, "no space left"), (errno.EFBIG, "file too large"),
                       (errno.EDQUOT, "quota exceeded"), (errno.EROFS, "read-only file system")):
        if f"errno {code}]" in text or f"error {code})" in text or name in text:
            return code
    return None


def storage_error(err: BaseException, path: Path | str) -> StorageError | None:
    """``err`` as a one-line :class:`StorageError` about ``path``, if it is a storage failure."""
    code = storage_errno(err)
    if code is None:
        return None
    return StorageError(f"cannot write {path}: {os.strerror(code)} ({errno.errorcode[code]})",
                        f"{STORAGE_ERRNOS[code]}, then rerun: complete results are kept and "
                        f"only what is missing is computed")


def write_with(path: Path, writer: Callable[[Path], None],
               check: Callable[[Path], None] | None = None) -> None:
    """Call ``writer(tmp)`` on a temporary name beside ``path``, ``check(tmp)`` if given (it
    raises on an incomplete file), and rename it into place."""
    commit(stage(path, writer, sync=True), path, check=check, sync=False)


def stage(path: Path, writer: Callable[[Path], None], sync: bool = True) -> Path:
    """The first half of :func:`write_with`: ``writer(tmp)`` on a temporary name beside
    ``path`` (fsync'ed if ``sync``); returns that name. :func:`commit` renames it into place;
    until then it is a stray temporary file (:func:`remove_stale`)."""
    path = Path(path)
    tmp_path: Path | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
        os.close(fd)
        tmp_path = Path(tmp)
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        writer(tmp_path)
        if sync:
            _fsync(tmp_path)
        return tmp_path
    except BaseException as err:
        if tmp_path is not None:
            _discard(tmp_path)
        _raise_as_storage_error(err, path)
        raise


def commit(tmp_path: Path, path: Path, check: Callable[[Path], None] | None = None,
           sync: bool = True) -> None:
    """Fsync ``tmp_path`` (written by :func:`stage`, maybe in another process, maybe without
    its fsync) unless ``sync`` is off, ``check(tmp_path)`` if given, and rename it to
    ``path``; on any failure the temporary file is removed."""
    try:
        if sync:
            _fsync(tmp_path)
        if check is not None:
            check(tmp_path)
        os.replace(tmp_path, path)
    except BaseException as err:
        _discard(tmp_path)
        _raise_as_storage_error(err, path)
        raise


def _raise_as_storage_error(err: BaseException, path: Path) -> None:
    """Raise ``err`` as a one-line :class:`StorageError` if it is a storage failure."""
    failure = storage_error(err, path) if isinstance(err, Exception) else None
    if failure is not None:
        raise failure from None


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def _discard(path: Path) -> None:
    try:
        Path(path).unlink(missing_ok=True)
    except OSError:
        pass


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    write_with(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_text_if_changed(path: Path, text: str) -> bool:
    """:func:`write_text` unless ``path`` holds ``text`` already (a complete results folder
    stays untouched, and may be read-only). Returns whether it wrote."""
    path = Path(path)
    try:
        if path.read_text(encoding="utf-8") == text:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    write_text(path, text)
    return True


def write_bytes(path: Path, data: bytes) -> None:
    write_with(path, lambda tmp: tmp.write_bytes(data))


def stale(folder: Path) -> list[Path]:
    """Temporary files left by a killed run."""
    folder = Path(folder)
    return sorted(folder.rglob(f".*{TMP_SUFFIX}")) if folder.is_dir() else []


def remove_stale(folder: Path) -> int:
    """Delete temporary files left by a killed run; returns how many. Only call it while
    holding the folder's lock (:mod:`bench.store.lock`): another writer's temporary files look the
    same."""
    count = 0
    for p in stale(folder):
        p.unlink(missing_ok=True)
        count += 1
    return count
