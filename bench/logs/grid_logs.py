"""The viewer logs of a run: a Rerun recording and an MCAP file per block of seeds, kept in
step with the Parquet files.

::

    OUT/<grid>/<key>/logs/seeds-000000-000024.rrd    Rerun (rerun-sdk), see bench.logs.rerun_log
    OUT/<grid>/<key>/logs/seeds-000000-000024.mcap   MCAP, JSON messages, see bench.logs.mcap_log

Both are written by the parent process from the job's arrays right after its Parquet files
(``bench.run.executor.run_grid``), like them: to a temporary name, checked with a real reader
(``rerun.chunk.RrdReader`` for a recording, the ``mcap`` reader's summary and footer for MCAP),
then renamed (``bench.store.atomic``): a kill leaves either no file or a complete one, plus at most a
stray ``.*.tmp`` file that the next run deletes before it rewrites what that file should have
held (see below). Recordings are written in a child process (:mod:`bench.logs.isolated`): a
Rerun file writer that cannot finish (a full disk can leave its flush waiting forever) is
killed after a bound instead of hanging the run.

Failures. A write the storage refuses (full disk, file-size limit, read-only folder: the
errno, or for a recording what the child's Rerun reported and the free space) stops the run
with one line, exit 2 (:class:`bench.store.atomic.StorageError`): the next write would fail the same
way. Any other failure (a writer that raises, dies or stalls) leaves the results intact, prints
one warning line and becomes an error record of that log (``errors.json`` of the cell, with
``"log"``); the next run writes the missing file. Existing files are checked at the start of
every run (the Rerun header and footer, the MCAP magic at both ends): a file cut short under
its final name (by an older version, or a disk that lied) counts as stale and is rewritten.

Modes (``rewardlab run --log``): ``all`` every step of every trial; ``final`` the final
(greedy) trial's steps and the learning curve of every trial; ``none`` no logs. A plant that
describes its scene (``scene()``, :mod:`bench.logs.scenes`) is also drawn: a link, or an arena
with the robot's poses and goals (ROS 2 messages too; poses decimated beyond ``nav.POSE_ROWS``
rows per experiment, :mod:`bench.logs.nav`). A long schedule under ``--log all`` writes
several GB: ``--log final`` (the last trial, every learning curve) is the mode for it.
``--no-rerun`` / ``--no-mcap`` drop one format.

Naming and coverage. A file ``seeds-A-B.<ext>`` holds exactly the seeds A … B (a contiguous
range) of its cell; for each format, every stored seed is in at most one file. The files are
the pieces of the cell's stored seeds (:func:`bench.logs.files.pieces`): the maximal runs of
consecutive seeds within each block of :data:`bench.logs.files.BLOCK` seeds. So the names are
a function of the stored seeds alone: a run with another ``--workers`` (other jobs), a resume
and a fresh run give the same files. A piece whose seeds all come from one job is written from
that job's arrays; one that spans jobs (or holds seeds stored earlier) is written from Parquet
once its last seed is stored. At the start of every run (:meth:`GridLogs.prepare`), for each
cell and format:

1. temporary files are deleted;
2. a file is stale, and deleted, when its range holds a seed that this run recomputes (missing,
   or every seed with ``--force``), a seed that is not stored, or a seed of another file (or
   its name does not parse), or when it does not match its entry in the cell's
   ``manifest.json`` (damaged, or never recorded). This holds whatever the options: a file
   never shows data that the Parquet files no longer hold. With the format enabled, a file
   is also stale when its range is not a piece of the seeds stored once the run's jobs are
   (written by an older version, or a block that grows by new seeds);
3. with the format enabled: the pieces that hold a seed this run computes are written once
   all of their seeds are stored (so a resume of a deleted seed rewrites
   ``seeds-000000-000024`` under that name); stored seeds that no file covers otherwise (a
   killed write, an earlier ``--log none``) are written from Parquet right away. After the
   last job (:meth:`GridLogs.finish`), a piece still waiting for a seed whose job failed is
   written with the seeds that are stored; the next run rewrites it whole.

Companions: a format's writer may write files beside each of its files, for the same seeds,
named ``seeds-A-B<suffix>`` with a suffix of :data:`COMPANIONS` (the MCAP writer: the Foxglove
layout, and the ROS 2 bag of a navigation job). They are complete before their file is renamed
into place, so its file is their commit point: coverage is that file's, a companion is deleted
with it (stale) and whenever it has none (e.g. a run killed between the two renames), and the
rewrite of the file rewrites its companions.

A format that is disabled in a run (``--log none``, ``--no-rerun``, ``--no-mcap``) writes
nothing and repairs nothing; a later run with it enabled completes the coverage. A failure
while writing a log is reported on stderr and leaves the results intact; the next run writes
the missing file. Testing hook: ``REWARDLAB_TEST_PAUSE_LOG=<rrd|mcap>:<marker>`` makes the
writer of that format create ``<marker>`` half-way through a file and sleep (to be killed).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from bench.logs.files import (
    COMPANIONS,
    FORMATS,
    JobContext,
    Options,
    companions_of,
    file_name,
    log_dir,
    log_files,
    mcap_complete,
    pieces,
)
from bench.logs.isolated import RrdWriter, rrd_complete
from bench.plan.grid import ResolvedCell
from bench.run.runner import Trajectories
from bench.store import atomic, meta
from bench.store import results as store
from bench.store.atomic import StorageError


def _writer(fmt: str) -> Any:
    # The writers are imported when a first log is written, not with this module: they bring
    # pyarrow.compute, mcap and the Foxglove encoders, which every ``run`` would otherwise
    # load, ``--log none`` included (a run's start measured a third of a second longer).
    if fmt == "rrd":
        from bench.logs import rerun_log
        return rerun_log.write
    from bench.logs import mcap_log
    return mcap_log.write


def complete(path: Path, fmt: str) -> bool:
    """A cheap structural check of a log file under its final name (no full read)."""
    if fmt == "rrd":
        return rrd_complete(path)
    return mcap_complete(path)


def check_mcap(path: Path) -> None:
    """A written MCAP as the ``mcap`` reader sees it: magic, footer and summary (statistics)."""
    if not mcap_complete(path):
        raise ValueError(f"{path.name} is not a complete MCAP file (magic missing)")
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception as err:  # noqa: BLE001 - any reader error means not complete
        raise ValueError(f"{path.name} does not read back as MCAP "
                         f"({type(err).__name__}: {err})") from None
    if summary is None or summary.statistics is None:
        raise ValueError(f"{path.name} has no MCAP summary")


def write_files(folder: Path, cell: ResolvedCell, traj: Trajectories, fmt: str, mode: str,
                versions: dict[str, str], write: Any = None) -> list[Path]:
    """Write ``traj``'s seeds as one file per piece (:func:`bench.logs.files.pieces`); returns
    the paths. ``write(tmp, traj, ctx)`` replaces the format's writer (the Rerun child
    process)."""
    write = write or _writer(fmt)
    check = check_mcap if fmt == "mcap" else _check_rrd_cheap
    position = {int(s): i for i, s in enumerate(traj.seeds)}
    paths = []
    for run in pieces(traj.seeds):
        part = traj if len(run) == len(traj.seeds) and [int(s) for s in traj.seeds] == run \
            else traj.select([position[s] for s in run])
        ctx = JobContext.of(cell, run[0], run[-1], mode, versions)
        path = log_dir(folder) / file_name(run[0], run[-1], fmt)
        atomic.write_with(path, lambda tmp, part=part, ctx=ctx: write(tmp, part, ctx),
                          check=check)
        # The manifest entries (what verify and later runs check): the file and the companions
        # its writer put in place before it.
        store.record_paths(folder, [path, *(c for c in companions_of(path, fmt)
                                            if c.exists())])
        paths.append(path)
    return paths


def _check_rrd_cheap(path: Path) -> None:
    # The child process read the recording back with RrdReader; this re-checks, without
    # importing rerun here, that what is about to be renamed is still the whole file.
    if not rrd_complete(path):
        raise ValueError(f"{path.name} is not a complete recording (no footer)")


def _warn(what: str, err: BaseException) -> None:
    text = " ".join(f"{type(err).__name__}: {err}".split())
    print(f"rewardlab: warning: could not write {what} ({text}); "
          f"the results are stored, rerun to write the log", file=sys.stderr)


@dataclass
class _Pending:
    """A file to write (``seeds``: one piece) once the seeds ``waiting`` are stored."""

    seeds: set[int]
    waiting: set[int]


class GridLogs:
    """The logs of one run of a grid: :meth:`prepare` at the start, :meth:`write` per job,
    :meth:`close` at the end (stops the Rerun writer process). :meth:`needs_work` tells, without
    writing, whether :meth:`prepare` would change anything. Failed writes of logs are in
    :attr:`errors` (cell index -> records)."""

    def __init__(self, out: Path, cells: Sequence[ResolvedCell],
                 missing: dict[int, list[int]], options: Options) -> None:
        self.out = Path(out)
        self.cells = list(cells)
        self.missing = {i: set(int(s) for s in m) for i, m in missing.items()}
        self.options = options
        self.versions = meta.versions() if options.formats else {}
        self.pending: dict[tuple[int, str], list[_Pending]] = {}
        self.errors: dict[int, list[dict[str, Any]]] = {}
        self._rrd: Any = None

    def _folder(self, i: int) -> Path:
        return store.cell_dir(self.out, self.cells[i])

    def _scan(self, i: int, folder: Path, fmt: str, stored: set[int], redo: set[int]
              ) -> tuple[list[Path], list[_Pending], set[int]]:
        """(stale files, pending files, orphan seeds) of one cell and format; reads only."""
        files = log_files(folder, fmt)
        seen: dict[int, int] = {}
        for rng in files.values():
            for s in rng or ():
                seen[s] = seen.get(s, 0) + 1
        enabled = fmt in self.options.formats
        # the files of the seeds stored once this run's jobs are: a file of any other range
        # (an earlier run's split, a block that has grown) is rewritten as these
        wanted = {tuple(p) for p in pieces(stored | redo)}
        covered: set[int] = set()
        mains = {p.name for p in files}
        stale: list[Path] = [c for suffix in COMPANIONS.get(fmt, ())
                             for c in sorted(log_dir(folder).glob(f"seeds-*{suffix}"))
                             if c.name[:-len(suffix)] + f".{fmt}" not in mains]
        manifest = store.read_manifest(folder, strict=False)
        for path, rng in files.items():
            seeds = set(rng or ())
            bad = (rng is None or bool(seeds & redo) or not seeds <= stored
                   or any(seen[s] > 1 for s in seeds))
            if not bad and enabled and tuple(rng) not in wanted:
                bad = True  # these seeds belong in other files: rewrite them
            if not bad and not complete(path, fmt):
                bad = True  # cut short under its final name: rewrite it from Parquet
            if not bad and any(store.check_file(folder, f, manifest) is not None
                               for f in (path, *companions_of(path, fmt)) if f.exists()):
                bad = True  # damaged since, or never recorded: rewrite it from Parquet
            if not bad:
                covered |= seeds
                continue
            stale += [path, *(c for c in companions_of(path, fmt) if c.exists())]
        if not enabled:
            return stale, [], set()
        pending = [_Pending(seeds=set(p), waiting=set(p) & redo)
                   for p in pieces(stored | redo) if set(p) & redo]
        held = set().union(*(p.seeds for p in pending))
        return stale, pending, stored - covered - held

    def needs_work(self) -> bool:
        """Whether :meth:`prepare` would delete or write a file (nothing is changed)."""
        for i in range(len(self.cells)):
            folder = self._folder(i)
            d = log_dir(folder)
            if not d.is_dir() and not self.options.formats:
                continue
            if d.is_dir() and any(d.glob(".*.tmp")):
                return True
            stored = store.completed_seeds(folder, check=False)
            redo = self.missing.get(i, set())
            for fmt in FORMATS:
                stale, pending, orphans = self._scan(i, folder, fmt, stored, redo)
                if stale or pending or orphans:
                    return True
        return False

    def prepare(self) -> None:
        """Delete temporary and stale files; write the files of uncovered stored seeds."""
        if "rrd" in self.options.formats and any(self.missing.values()):
            self._rrd_writer()  # start the writer process now: its start-up overlaps the jobs
        for i in range(len(self.cells)):
            folder = self._folder(i)
            d = log_dir(folder)
            if not d.is_dir() and not self.options.formats:
                continue
            for tmp in d.glob(".*.tmp") if d.is_dir() else ():
                tmp.unlink(missing_ok=True)
            stored = store.completed_seeds(folder, check=False)
            redo = self.missing.get(i, set())
            for fmt in FORMATS:
                stale, pending, orphans = self._scan(i, folder, fmt, stored, redo)
                for path in stale:
                    path.unlink(missing_ok=True)
                store.forget_files(folder, stale)
                if fmt not in self.options.formats:
                    continue
                self.pending[(i, fmt)] = pending
                if orphans:
                    self._from_parquet(i, folder, fmt, orphans)

    def close(self) -> None:
        if self._rrd is not None:
            self._rrd.stop()
            self._rrd = None

    def _rrd_writer(self) -> Any:
        if self._rrd is None:
            self._rrd = RrdWriter()
            self._rrd.start()
        return self._rrd

    def _write(self, i: int, folder: Path, traj: Trajectories, fmt: str) -> None:
        write = self._rrd_writer().write if fmt == "rrd" else None
        try:
            write_files(folder, self.cells[i], traj, fmt, self.options.mode, self.versions,
                        write=write)
        except StorageError:
            raise  # the storage refused a write: stop the run (one line, exit 2)
        except Exception as err:  # noqa: BLE001 - a log must never lose the results
            seeds = [int(s) for s in traj.seeds]
            _warn(f"the {fmt} log of seeds {min(seeds)}-{max(seeds)} in {folder}", err)
            self.errors.setdefault(i, []).append(
                {"seeds": seeds, "log": fmt, "error": f"{type(err).__name__}: {err}"})

    def _from_parquet(self, i: int, folder: Path, fmt: str, seeds: Iterable[int]) -> None:
        for run in pieces(seeds):
            try:
                traj = store.load_trajectories(folder, run)
            except Exception as err:  # noqa: BLE001 - a log must never lose the results
                _warn(f"the {fmt} log of seeds {run[0]}-{run[-1]} in {folder}", err)
                self.errors.setdefault(i, []).append(
                    {"seeds": run, "log": fmt, "error": f"{type(err).__name__}: {err}"})
                continue
            self._write(i, folder, traj, fmt)

    def write(self, i: int, traj: Trajectories) -> None:
        """Write the logs of a finished job (its Parquet files are stored already)."""
        folder = self._folder(i)
        done = set(int(s) for s in traj.seeds)

        def rows(keep: set[int]) -> Trajectories:
            return traj if keep >= done else traj.select(
                [j for j, s in enumerate(traj.seeds) if int(s) in keep])

        for fmt in self.options.formats:
            pending = self.pending.setdefault((i, fmt), [])
            complete_ = []
            for p in pending:
                if p.waiting & done:
                    p.waiting -= done
                    if not p.waiting:
                        complete_.append(p)
            held = set().union(*(p.seeds for p in pending)) if pending else set()
            own = done - held
            if own:
                self._write(i, folder, rows(own), fmt)
            for p in complete_:
                pending.remove(p)
                if p.seeds <= done:  # the piece lies within this job: all in memory
                    self._write(i, folder, rows(p.seeds), fmt)
                else:  # its other seeds came from other jobs (or earlier runs)
                    self._from_parquet(i, folder, fmt, p.seeds)

    def finish(self) -> None:
        """After the last job (not after an interruption): the files still waiting for a seed
        whose job failed get the seeds that are stored (the next run, which computes that
        seed again, rewrites them as the whole piece)."""
        for (i, fmt), pending in self.pending.items():
            folder = self._folder(i)
            stored = store.completed_seeds(folder, check=False)
            for p in pending:
                if p.seeds & stored:
                    self._from_parquet(i, folder, fmt, p.seeds & stored)
            pending.clear()
