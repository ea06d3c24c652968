"""The names and places of a job's viewer log files, and what a log file says about its job
(see :mod:`bench.logs.grid_logs` for the rules that keep them in step with the Parquet files)."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from bench.config import canonical_json
from bench.errors import RewardlabError
from bench.plan.grid import ResolvedCell
from bench.store.records import cell_record

MODES = ("all", "final", "none")
FORMATS = ("rrd", "mcap")
NAME_RE = re.compile(r"^seeds-(\d{6,})-(\d{6,})\.(rrd|mcap)$")
COMPANIONS: dict[str, tuple[str, ...]] = {"mcap": (".ros2.mcap", ".foxglove-layout.json")}
"""Suffixes of the companion files of each format (see :mod:`bench.logs.grid_logs`)."""
PAUSE_ENV = "REWARDLAB_TEST_PAUSE_LOG"


@dataclass(frozen=True)
class Options:
    mode: str = "all"
    rerun: bool = True
    mcap: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise RewardlabError(f"unknown log mode '{self.mode}'",
                                 f"use one of {', '.join(MODES)}")

    @property
    def formats(self) -> tuple[str, ...]:
        if self.mode == "none":
            return ()
        return tuple(f for f, on in (("rrd", self.rerun), ("mcap", self.mcap)) if on)


@dataclass(frozen=True)
class JobContext:
    """What a log file says about its job besides the arrays."""

    grid: str
    key: str
    label: str
    cell_json: str       # canonical JSON of the resolved cell record
    first: int
    last: int
    mode: str
    versions: dict[str, str]

    @classmethod
    def of(cls, cell: ResolvedCell, first: int, last: int, mode: str,
           versions: dict[str, str]) -> JobContext:
        """The context of the seeds ``first`` … ``last`` of ``cell``."""
        return cls(grid=cell.grid, key=cell.key, label=cell.label,
                   cell_json=canonical_json(cell_record(cell)), first=first, last=last,
                   mode=mode, versions=versions)


def log_dir(folder: Path) -> Path:
    return Path(folder) / "logs"


def file_name(first: int, last: int, fmt: str) -> str:
    return f"seeds-{first:06d}-{last:06d}.{fmt}"


def companion(folder: Path, first: int, last: int, fmt: str, suffix: str) -> Path:
    """The companion ``suffix`` (one of ``COMPANIONS[fmt]``) of a file of seeds first … last."""
    if suffix not in COMPANIONS.get(fmt, ()):
        raise ValueError(f"{suffix!r} is not a companion of format {fmt}")
    return Path(folder) / f"seeds-{first:06d}-{last:06d}{suffix}"


def companions_of(path: Path, fmt: str) -> list[Path]:
    stem = path.name[:-len(f".{fmt}")]
    return [path.with_name(stem + suffix) for suffix in COMPANIONS.get(fmt, ())]


BLOCK = 25
"""Seeds per block of log files: no file's range crosses a multiple of ``BLOCK``, so which
files hold a cell's seeds follows from the seeds alone (:func:`pieces`), not from how a run
split them into jobs (which depends on ``--workers``)."""


def pieces(seeds: Iterable[int]) -> list[list[int]]:
    """The seed ranges of the files that hold ``seeds``: the maximal runs of consecutive seeds
    within each block of :data:`BLOCK` seeds, in order."""
    out: list[list[int]] = []
    for s in sorted(set(int(s) for s in seeds)):
        if out and s == out[-1][-1] + 1 and s % BLOCK:
            out[-1].append(s)
        else:
            out.append([s])
    return out


def runs(seeds: Iterable[int]) -> list[list[int]]:
    """Maximal runs of consecutive integers, in order."""
    out: list[list[int]] = []
    for s in sorted(set(int(s) for s in seeds)):
        if out and s == out[-1][-1] + 1:
            out[-1].append(s)
        else:
            out.append([s])
    return out


def log_files(folder: Path, fmt: str) -> dict[Path, range | None]:
    """The ``seeds-*`` files of one format in a cell's logs folder, with their seed range
    (None: a name that does not parse). Other files in the folder are left alone."""
    found: dict[Path, range | None] = {}
    d = log_dir(folder)
    if not d.is_dir():
        return found
    for p in sorted(d.iterdir()):
        if not p.name.startswith("seeds-") or not p.name.endswith(f".{fmt}"):
            continue
        if any(p.name.endswith(c) for c in COMPANIONS.get(fmt, ())):
            continue
        m = NAME_RE.match(p.name)
        first, last = (int(m.group(1)), int(m.group(2))) if m else (0, -1)
        found[p] = range(first, last + 1) if m and first <= last else None
    return found


def pause_point(fmt: str) -> None:
    """The testing hook (see the module docstring)."""
    spec = os.environ.get(PAUSE_ENV)
    if not spec:
        return
    want, _, marker = spec.partition(":")
    if want == fmt and marker:
        Path(marker).write_text(str(os.getpid()))
        time.sleep(3600)


MCAP_MAGIC = b"\x89MCAP0\r\n"


def mcap_complete(path: Path) -> bool:
    """The MCAP magic at the start and at the end (after the footer), as the spec puts them."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
            fh.seek(0, os.SEEK_END)
            if fh.tell() < 2 * len(MCAP_MAGIC):
                return False
            fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
            tail = fh.read()
    except OSError:
        return False
    return head == MCAP_MAGIC and tail == MCAP_MAGIC


