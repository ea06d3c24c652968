"""Assertions and fault set-ups shared by the fault tests."""

from __future__ import annotations

import contextlib
import os
import stat
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from bench.logs import check_mcap
from bench.logs.isolated import check_rrd, rrd_complete
from bench.store.lock import LOCK_NAME


def one_line_error(res: subprocess.CompletedProcess, *fragments: str) -> str:
    """Exit 2, exactly one line on stderr (``rewardlab: error: ...``), no traceback."""
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == 2, (res.returncode, res.stderr[-3000:])
    assert len(lines) == 1, res.stderr[-3000:]
    assert lines[0].startswith("rewardlab: error: "), lines[0]
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def no_traceback(*texts: str) -> None:
    for text in texts:
        assert "Traceback" not in text and "Exception ignored" not in text, text[-3000:]


def data_files(root: Path) -> dict[str, bytes]:
    """Parquet and MCAP files (byte-deterministic), by path below the grid folder."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix in (".parquet", ".mcap"):
            out[str(p.relative_to(root).as_posix()).split("/", 1)[1]] = p.read_bytes()
    return out


def parquet_by_label(root: Path, grid: str) -> dict[tuple[str, str], bytes]:
    """Parquet bytes by (reward of the cell, file name): comparable across grids whose cells
    differ only in a name that leaves the numbers alone."""
    import json
    index = json.loads((root / grid / "index.json").read_text())
    out = {}
    for cell in index["cells"]:
        for p in sorted((root / grid / cell["key"] / "seeds").glob("*.parquet")):
            out[(cell["reward"], p.name)] = p.read_bytes()
    return out


def assert_complete(root: Path, leftovers: bool = False) -> int:
    """Every file under its final name is complete, as the project's readers see it: Parquet
    (the whole table), recordings (RrdReader: footer and manifests), MCAP (summary, footer);
    no temporary file and no lock left (unless ``leftovers``: after a SIGKILL). Returns how
    many files were checked."""
    count = 0
    for p in sorted(root.rglob("*")):
        if not p.is_file():
            continue
        if p.name.endswith(".tmp") or p.name == LOCK_NAME:
            assert leftovers, f"temporary or lock file left: {p}"
            continue
        if p.suffix == ".parquet":
            pq.read_table(p)
        elif p.suffix == ".rrd":
            assert rrd_complete(p), p
            check_rrd(p)
        elif p.suffix == ".mcap":
            check_mcap(p)
        else:
            continue
        count += 1
    return count


def children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        with contextlib.suppress(OSError):
            out += [int(x) for x in task.read_text().split()]
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def wait_gone(pids: list[int], timeout: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [p for p in pids if alive(p)]
        if not left:
            return []
        time.sleep(0.1)
    return [p for p in pids if alive(p)]


def wait_for(predicate, timeout: float, proc: subprocess.Popen | None = None,
             what: str = "the condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended (status {proc.returncode}) before {what}: {err}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _mount(*args: str) -> bool:
    try:
        return subprocess.run(["mount", *args], capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def _umount(path: Path) -> None:
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=20)


@contextlib.contextmanager
def tmpfs(path: Path, size: str) -> Iterator[Path]:
    """A tmpfs of ``size`` at ``path`` (needs root, or skip)."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or not _mount("-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)):
        pytest.skip("cannot mount a tmpfs here (needs root and mount(8))")
    try:
        yield path
    finally:
        _umount(path)


def resize_tmpfs(path: Path, size: str) -> None:
    assert _mount("-o", f"remount,size={size}", str(path)), "cannot remount the tmpfs"


@contextlib.contextmanager
def read_only(src: Path, at: Path) -> Iterator[Path]:
    """``src`` seen read-only at ``at``: a read-only bind mount as root (root ignores file
    modes), the write bits removed otherwise."""
    if os.geteuid() == 0:
        at.mkdir(parents=True, exist_ok=True)
        if not (_mount("--bind", str(src), str(at))
                and _mount("-o", "remount,ro,bind", str(at))):
            _umount(at)
            pytest.skip("cannot make a read-only bind mount here")
        try:
            yield at
        finally:
            _umount(at)
        return
    modes = {}
    for p in [src, *src.rglob("*")]:
        modes[p] = p.stat().st_mode
        p.chmod(modes[p] & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    try:
        yield src
    finally:
        for p, mode in modes.items():
            p.chmod(mode)


def snapshot(root: Path) -> dict[str, tuple[int, bytes]]:
    return {str(p.relative_to(root)): (p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(root.rglob("*")) if p.is_file()}
