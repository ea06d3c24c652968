"""The results store: ``OUT/<grid-name>/<cell-key>/`` with one pair of Parquet files per seed.

::

    OUT/<grid>/grid.toml                       the grid file of the last run, verbatim
    OUT/<grid>/index.json                      cell key -> axis values, labels
    OUT/<grid>/<key>/cell.json                 the resolved cell (canonical, hashed into key)
    OUT/<grid>/<key>/meta.json                 versions, git commit, platform, wall time
    OUT/<grid>/<key>/seeds/seed-000007.steps.parquet    every step of every trial (and events)
    OUT/<grid>/<key>/seeds/seed-000007.trials.parquet   one record per trial
    OUT/<grid>/<key>/manifest.json             sha256 and size of every results and log file
    OUT/<grid>/<key>/errors.json               error records of failed jobs, if any

Integrity. Parquet files are written with page checksums and read with their verification, and
each file's sha256 and size go into the cell's ``manifest.json`` once the file is under its final
name (written to a temporary name, then renamed). A seed is complete when both of its files are
in the manifest and present; the manifest entry is the commit point, so a seed whose files were
written but not recorded (a kill in between) is recomputed. Every read checks the file against
its manifest entry: a damaged file is a one-line :class:`ResultsError` naming it for readers, and
``rewardlab run`` recomputes it (:func:`scan_seeds`). Every JSON file is read through
:func:`read_json`, which checks it against its schema (:mod:`bench.store.schema`).

Step rows run k = 0 … steps per trial: ``state.*`` is x_k, ``action.*`` is u_k and ``reward`` is
r_{k+1}; the last row of a trial (k = steps) holds x_N with NaN action and reward.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bench.config import canonical_json
from bench.errors import ResultsError
from bench.plan.grid import ResolvedCell
from bench.run.runner import Trajectories
from bench.store import arrow, atomic, schema
from bench.store.records import cell_record

SEED_RE = re.compile(r"^seed-(\d{6})\.trials\.parquet$")
MANIFEST = "manifest.json"
WRITE_OPTIONS = dict(compression="lz4", use_dictionary=False, write_statistics=True,
                     store_schema=False, write_page_checksum=True)
"""Fixed writer options and no pandas metadata: same arrays -> same bytes; page checksums so
that a flipped byte inside a data page is caught by the reader even without the manifest.
LZ4 rather than zstd: the step records are mostly float64 noise that neither compresses much,
and LZ4 encodes them in less CPU time for slightly larger files; the encoding runs beside the
compute on the same cores. Files written with another codec stay readable (the codec is in
each file)."""


def grid_dir(out: Path, grid: str) -> Path:
    return Path(out) / grid


def inside(folder: Path, rel: Any) -> Path | None:
    """``folder / rel`` if ``rel`` (a path read from a results file) is a relative POSIX path
    that stays inside ``folder`` once symlinks are resolved; None otherwise. A results folder
    from elsewhere is data: no path written in it may make a reader open a file outside it."""
    if not isinstance(rel, str) or not rel or "\\" in rel or "\0" in rel:
        return None
    parts = rel.split("/")
    if rel.startswith("/") or any(p in ("", ".", "..") for p in parts) or ":" in parts[0]:
        return None
    path = Path(folder) / rel
    try:
        path.resolve().relative_to(Path(folder).resolve())
    except (ValueError, OSError, RuntimeError):
        return None
    return path


def is_cell_key(key: Any) -> bool:
    """A cell key as :mod:`bench.plan.grid` makes them (the folder name of a cell)."""
    return schema.CELL_KEY.test(key)


def cell_dir(out: Path, cell: ResolvedCell) -> Path:
    return grid_dir(out, cell.grid) / cell.key


def seed_paths(folder: Path, seed: int) -> tuple[Path, Path]:
    base = folder / "seeds" / f"seed-{seed:06d}"
    return Path(f"{base}.steps.parquet"), Path(f"{base}.trials.parquet")


# files that `run` rewrites from the data when they are missing or corrupt (bench.store.repair)
DERIVED = ("trajectory_info.json", "meta.json", "index.json")


def _fix(name: str) -> str:
    return ("rerun `rewardlab run` on its grid (with the same --out): it rewrites it from the "
            "stored data" if name in DERIVED or name == "cell.json"
            else "delete it, or rerun with --force")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        state = "missing" if isinstance(err, FileNotFoundError) else \
            f"corrupt ({type(err).__name__})"
        raise ResultsError(f"results file {path} is {state}", _fix(path.name)) from None


def read_json(path: Path, name: str | None = None) -> Any:
    """A results file, parsed and checked against the schema of its name
    (:data:`bench.store.schema.FILES`): ResultsError naming the field if it does not match."""
    path = Path(path)
    doc = _read_json(path)
    why = schema.problem(doc, schema.FILES[name or path.name])
    if why is not None:
        raise ResultsError(f"results file {path} is corrupt ({why})", _fix(path.name))
    return doc


def cell_problem(folder: Path) -> str | None:
    """Why a cell folder's ``cell.json`` cannot be trusted (None if it can): unreadable, the
    wrong shape, a key or digest that does not name the folder, or a document whose sha256 is
    not its digest (an edited document)."""
    path = Path(folder) / "cell.json"
    try:
        record = read_json(path)
    except ResultsError as err:
        return err.problem.removeprefix(f"results file {path} is ")
    name = Path(folder).name
    if record["key"] != name:
        return f"key: names cell {record['key']}, not its folder {name}"
    if not record["digest"].startswith(name):
        return f"digest: does not start with its folder's name {name}"
    if sha256_bytes(canonical_json(record["document"]).encode("ascii")) != record["digest"]:
        return "digest: not the sha256 of the document (an edited document)"
    return None


def prepare_cell(out: Path, cell: ResolvedCell) -> tuple[Path, bool]:
    """Create the cell's folder and ``cell.json``; returns the folder and whether an existing
    ``cell.json`` was rewritten. The folder's name is the hash of the cell's document, which
    the grid resolves again: a ``cell.json`` that does not hold exactly that record (edited,
    truncated, of the wrong shape) is derived data and is rewritten from the grid."""
    folder = cell_dir(out, cell)
    path = folder / "cell.json"
    text = canonical_json(cell_record(cell)) + "\n"
    rewrite = path.exists() and cell_problem(folder) is not None
    if rewrite or not path.exists():
        atomic.write_text(path, text)
    elif read_json(path)["digest"] != cell.digest:
        # a well-formed record of another document under this cell's name: a prefix
        # collision of two digests, not damage; refuse rather than mix two cells
        raise ResultsError(f"results file {path} does not match cell {cell.key}",
                           "delete the folder, or rerun with --force")
    return folder, rewrite


# ---------------------------------------------------------------- manifest

def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: Path, strict: bool = True) -> dict[str, dict[str, Any]]:
    """relative path -> {"sha256", "bytes"} of a cell's recorded files ({} if none yet).

    A corrupt manifest raises :class:`ResultsError` when ``strict``; otherwise it counts as empty
    (``rewardlab run`` then recomputes the cell's seeds rather than trust unrecorded files)."""
    path = Path(folder) / MANIFEST
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        why = schema.problem(doc, schema.MANIFEST)
        if why is not None:
            raise ValueError(why)
        files = doc["files"]
        outside = next((rel for rel in files if inside(folder, rel) is None), None)
        if outside is not None:
            if strict:
                raise ResultsError(f"results file {path} names a path outside its cell "
                                   f"folder: {outside!r}", "rerun the grid to rebuild it "
                                   "(rewardlab run recomputes the cell's seeds)")
            return {}
    except (OSError, UnicodeDecodeError, ValueError) as err:
        if strict:
            why = f" ({err})" if type(err) is ValueError else ""
            raise ResultsError(f"results file {path} is corrupt{why}", "rerun the grid to "
                               "rebuild it (rewardlab run recomputes the cell's seeds)") from None
        return {}
    return files


def _write_manifest(folder: Path, files: dict[str, dict[str, Any]]) -> None:
    atomic.write_text(Path(folder) / MANIFEST,
                      json.dumps({"files": dict(sorted(files.items()))}, indent=1) + "\n")


def _rel(folder: Path, path: Path) -> str:
    return Path(path).relative_to(folder).as_posix()


def record_files(folder: Path, entries: dict[Path, tuple[str, int]]) -> None:
    """Add files (under their final names) to the cell's manifest: path -> (sha256, bytes)."""
    folder = Path(folder)
    files = read_manifest(folder, strict=False)
    for path, (digest, size) in entries.items():
        files[_rel(folder, path)] = {"sha256": digest, "bytes": int(size)}
    _write_manifest(folder, files)


def record_paths(folder: Path, paths: Iterable[Path]) -> None:
    """Hash files already written (logs) and add them to the manifest."""
    record_files(folder, {Path(p): (sha256_file(p), Path(p).stat().st_size) for p in paths})


def forget_files(folder: Path, paths: Iterable[Path]) -> None:
    """Drop deleted files from the manifest."""
    folder = Path(folder)
    files = read_manifest(folder, strict=False)
    rels = [_rel(folder, p) for p in paths]
    if any(r in files for r in rels):
        for r in rels:
            files.pop(r, None)
        _write_manifest(folder, files)


def check_file(folder: Path, path: Path, manifest: dict[str, dict[str, Any]]) -> str | None:
    """Why ``path`` does not match its manifest entry (None if it does)."""
    entry = manifest.get(_rel(Path(folder), path))
    if entry is None:
        return "not recorded in the manifest (an interrupted write)"
    try:
        size = Path(path).stat().st_size
    except OSError:
        return "missing"
    if size != entry["bytes"]:
        return f"size {size} bytes, recorded {entry['bytes']}"
    if sha256_file(path) != entry["sha256"]:
        return "sha256 differs from the manifest"
    return None


def read_verified(folder: Path, path: Path,
                  manifest: dict[str, dict[str, Any]] | None = None) -> bytes:
    """The bytes of a recorded file, checked against its manifest entry (ResultsError if not)."""
    folder = Path(folder)
    manifest = read_manifest(folder) if manifest is None else manifest
    entry = manifest.get(_rel(folder, path))
    if entry is None:
        raise ResultsError(f"results file {path} is not recorded in {folder / MANIFEST} "
                           "(an interrupted write)", "rerun the grid (rewardlab run) to "
                           "recompute it")
    try:
        data = Path(path).read_bytes()
    except OSError:
        raise ResultsError(f"results file {path} is missing",
                           "rerun the grid (rewardlab run) to recompute it") from None
    if len(data) != entry["bytes"] or sha256_bytes(data) != entry["sha256"]:
        raise ResultsError(f"results file {path} is damaged (sha256 differs from the manifest)",
                           "rerun the grid (rewardlab run) to recompute it")
    return data


@dataclass
class SeedScan:
    """The seeds of a cell folder: complete ones, and files found damaged (path, why)."""

    complete: set[int] = field(default_factory=set)
    damaged: list[tuple[Path, str]] = field(default_factory=list)


def scan_seeds(folder: Path, verify: bool = True) -> SeedScan:
    """Complete seeds: both files recorded in the manifest and present; with ``verify`` each
    file's size and sha256 are checked and a mismatch puts the seed among the damaged (to be
    recomputed by ``run``)."""
    folder = Path(folder)
    scan = SeedScan()
    manifest = read_manifest(folder, strict=False)
    seeds = {int(m.group(1)) for rel in manifest
             if (m := SEED_RE.match(rel.rpartition("/")[2])) and rel.startswith("seeds/")}
    for seed in sorted(seeds):
        paths = seed_paths(folder, seed)
        problems = []
        for p in paths:
            if verify:
                why = check_file(folder, p, manifest)
            else:
                why = None if _rel(folder, p) in manifest and p.exists() else "missing"
            if why is not None:
                problems.append((p, why))
        if not problems:
            scan.complete.add(seed)
        elif verify:
            scan.damaged += [(p, why) for p, why in problems if why != "missing"]
    return scan


def no_seeds_error(folder: Path) -> ResultsError:
    """The error of a reader that finds no complete seed: the manifest's damage if it is
    damaged (a reader names what is wrong), else that the grid has not run."""
    try:
        read_manifest(folder, strict=True)
    except ResultsError as err:
        return err
    return ResultsError(f"no complete seeds in {folder}", "run the grid first")


def completed_seeds(folder: Path, check: bool = True) -> set[int]:
    """Seeds with complete results in a cell folder; ``check`` verifies each file's sha256."""
    return scan_seeds(folder, verify=check).complete


def _table(cols: dict[str, np.ndarray]) -> pa.Table:
    return pa.Table.from_arrays([arrow.array(v) for v in cols.values()], names=list(cols))


def _step_table(traj: Trajectories, row: int) -> pa.Table:
    _, T, S1, n = traj.states.shape
    S = S1 - 1
    info = traj.info
    cols: dict[str, Any] = {
        "seed": np.full(T * S1, traj.seeds[row], dtype=np.int64),
        "trial": np.repeat(np.arange(T, dtype=np.int32), S1),
        "step": np.tile(np.arange(S1, dtype=np.int32), T),
    }
    for j, name in enumerate(info["state_names"]):
        cols[f"state.{name}"] = traj.states[row, :, :, j].reshape(-1)

    def padded(a: np.ndarray) -> np.ndarray:  # (T, S) -> (T*(S+1),) with NaN at k = S
        out = np.full((T, S1), np.nan)
        out[:, :S] = a
        return out.reshape(-1)

    for j, name in enumerate(info["action_names"]):
        cols[f"action.{name}"] = padded(traj.actions[row, :, :, j])
    cols["reward"] = padded(traj.rewards[row])
    for name, value in traj.components.items():
        cols[f"reward.{name}"] = padded(value[row])
    for name, value in traj.events.items():
        cols[f"event.{name}"] = padded(value[row])
    return _table(cols)


def _trial_table(traj: Trajectories, row: int) -> pa.Table:
    T = traj.returns.shape[1]
    first_bad = traj.diverged_trial[row]
    cols: dict[str, Any] = {
        "seed": np.full(T, traj.seeds[row], dtype=np.int64),
        "trial": np.arange(T, dtype=np.int32),
        "return": traj.returns[row],
        "discounted_return": traj.discounted[row],
        "diverged": (np.arange(T) >= first_bad) if first_bad >= 0 else np.zeros(T, bool),
    }
    for name, value in traj.diagnostics.items():
        cols[f"diag.{name}"] = value[row]
    return _table(cols)


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **WRITE_OPTIONS)
    return sink.getvalue().to_pybytes()


@dataclass(frozen=True)
class EncodedSeeds:
    """A job's seed files as bytes (``encode_seeds``), ready for ``write_encoded``: made
    where the job ran, so that the encoding runs on the workers in parallel and the parent
    only writes (and the compressed bytes travel instead of the arrays)."""

    info: dict[str, Any]
    files: tuple[tuple[int, tuple[bytes, str], tuple[bytes, str]], ...]
    """(seed, step records, trial records) per seed in the job's order, each file as (bytes,
    sha256)."""


def encode_seeds(traj: Trajectories) -> EncodedSeeds:
    """Each seed's step and trial records as Parquet bytes (the fixed writer options), with
    their digests."""
    def encoded(table: pa.Table) -> tuple[bytes, str]:
        data = _parquet_bytes(table)
        return data, sha256_bytes(data)
    return EncodedSeeds(dict(traj.info), tuple(
        (int(seed), encoded(_step_table(traj, row)), encoded(_trial_table(traj, row)))
        for row, seed in enumerate(traj.seeds)))


@dataclass(frozen=True)
class StagedSeeds:
    """A job's seed files written under temporary names in the cell's folder
    (``stage_seeds``, by the worker that ran the job, without fsync), ready for
    ``write_encoded``, which fsyncs and renames them: in a local pool the files need not travel
    through a pipe to the parent (the navigation grid has 200,000 steps per seed). Until
    renamed they are stray temporary files, deleted at the end of the run or by the next."""

    info: dict[str, Any]
    files: tuple[tuple[int, tuple[str, str, int], tuple[str, str, int]], ...]
    """(seed, step records, trial records) per seed in the job's order, each file as
    (temporary path, sha256, bytes)."""


def stage_seeds(folder: Path, traj: Trajectories) -> StagedSeeds:
    """:func:`encode_seeds`, each file written to a temporary name beside its final one."""
    files = []
    for row, seed in enumerate(traj.seeds):
        steps, trials = seed_paths(folder, int(seed))
        staged = []
        for path, table in ((steps, _step_table(traj, row)), (trials, _trial_table(traj, row))):
            data = _parquet_bytes(table)
            tmp = atomic.stage(path, lambda t, data=data: t.write_bytes(data), sync=False)
            staged.append((str(tmp), sha256_bytes(data), len(data)))
        files.append((int(seed), staged[0], staged[1]))
    return StagedSeeds(dict(traj.info), tuple(files))


def write_encoded(folder: Path, encoded: EncodedSeeds | StagedSeeds) -> list[int]:
    """Write each seed's files (or rename staged ones into place), then record them in the
    manifest (the commit point of the seeds); returns the seeds written."""
    written = []
    info_path = folder / "trajectory_info.json"
    if not info_path.exists():
        atomic.write_text(info_path, canonical_json(encoded.info) + "\n")
    entries: dict[Path, tuple[str, int]] = {}
    for seed, step_file, trial_file in encoded.files:
        steps, trials = seed_paths(folder, seed)
        for path, file in ((steps, step_file), (trials, trial_file)):
            if isinstance(encoded, StagedSeeds):
                tmp, digest, size = file
                atomic.commit(Path(tmp), path)
            else:
                data, digest = file
                atomic.write_bytes(path, data)
                size = len(data)
            entries[path] = (digest, size)
        written.append(seed)
    record_files(folder, entries)
    return written


def write_seeds(folder: Path, traj: Trajectories) -> list[int]:
    """``write_encoded`` of ``encode_seeds``: store a job's trajectories."""
    return write_encoded(folder, encode_seeds(traj))


def write_meta(folder: Path, meta: dict[str, Any]) -> None:
    atomic.write_text(folder / "meta.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")


def write_errors(folder: Path, errors: list[dict[str, Any]]) -> None:
    path = folder / "errors.json"
    if errors:
        atomic.write_text(path, json.dumps(errors, indent=2) + "\n")
    else:
        path.unlink(missing_ok=True)


def index_files(out: Path, grid_name: str, grid_source: str,
                cells: Iterable[ResolvedCell]) -> dict[Path, str]:
    """The grid-level files (path -> text) that :func:`write_index` writes: ``index.json`` with
    the cells of the last run and, under ``runs``, the cells of the last run under each base
    seed (so the results of a second base seed, ``rewardlab run GRID --seed N``, stay
    findable), and ``grid.toml``."""
    gdir = grid_dir(out, grid_name)
    cells = list(cells)
    entries = [{"key": c.key, "label": c.label, "axes": {k: v for k, v in c.axes},
                "plant": c.document["plant"]["name"], "learner": c.document["learner"]["name"],
                "reward": c.document["reward"]["name"]} for c in cells]
    path = gdir / "index.json"
    runs: dict[str, Any] = {}
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
            runs = dict(old.get("runs", {})) if isinstance(old, dict) else {}
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError, TypeError,
                ValueError):
            runs = {}  # a corrupt index is rebuilt from this run
    runs = {s: v for s, v in runs.items() if _valid_index_cells(v, path)}
    seed = cells[0].base_seed if cells else None
    if seed is not None:
        runs[str(seed)] = entries
    text = json.dumps({"grid": grid_name, "base_seed": seed, "cells": entries,
                       "runs": dict(sorted(runs.items()))}, indent=2) + "\n"
    return {path: text, gdir / "grid.toml": grid_source}


def write_index(out: Path, grid_name: str, grid_source: str,
                cells: Iterable[ResolvedCell]) -> None:
    """The grid-level index (:func:`index_files`). Cell folders of earlier versions of the grid
    stay (a cache) unindexed. A file that already holds what would be written is left alone
    (a complete results folder stays untouched, and may be read-only)."""
    for path, text in index_files(out, grid_name, grid_source, cells).items():
        atomic.write_text_if_changed(path, text)


# ---------------------------------------------------------------- reading

def read_index(out: Path, grid: str, seed: int | None = None) -> list[dict[str, Any]]:
    """The cells of ``grid`` as last run, or as last run under base seed ``seed``."""
    path = grid_dir(out, grid) / "index.json"
    if not path.exists():
        raise ResultsError(f"no results for grid '{grid}' under {out} (no {path.name})",
                           f"run it first: rewardlab run {grid} --out {out}")
    doc = read_json(path)
    if seed is None:
        return _index_cells(doc["cells"], path)
    runs = doc.get("runs", {})
    if not isinstance(runs, dict) or str(seed) not in runs:
        have = ", ".join(sorted(runs)) if isinstance(runs, dict) else ""
        raise ResultsError(f"no results for grid '{grid}' under base seed {seed} in {out}"
                           + (f" (stored base seeds: {have})" if have else ""),
                           f"run it first: rewardlab run {grid} --seed {seed} --out {out}")
    return _index_cells(runs[str(seed)], path)


def _valid_index_cells(cells: Any, path: Path) -> bool:
    try:
        _index_cells(cells, path)
    except ResultsError:
        return False
    return True


def _index_cells(cells: Any, path: Path) -> list[dict[str, Any]]:
    """The cell entries of ``index.json``, each checked: a key that is not a cell key (say
    ``../../elsewhere``) would make every reader open a folder outside the grid's."""
    why = schema.problem(cells, [schema.INDEX_CELL], "cells")
    if why is not None:
        raise ResultsError(f"results file {path} is corrupt ({why})",
                           "rerun the grid to rewrite it (rewardlab run GRID --out RESULTS)")
    return cells


def read_cell(folder: Path) -> dict[str, Any]:
    """A cell's ``cell.json``, checked (:func:`cell_problem`)."""
    path = Path(folder) / "cell.json"
    why = cell_problem(folder)
    if why is not None:
        raise ResultsError(f"results file {path} is {why}" if why.startswith(("missing",
                           "corrupt")) else f"results file {path} is corrupt ({why})",
                           _fix(path.name))
    return read_json(path)


def read_table(folder: Path, path: Path, columns: list[str] | None = None,
               manifest: dict[str, dict[str, Any]] | None = None) -> pa.Table:
    """A stored Parquet file of ``folder``, checked against the manifest and read with page
    checksum verification."""
    data = read_verified(folder, path, manifest)
    try:
        # no Arrow thread pool: a seed's file is small, and Arrow's reader threads still alive
        # at interpreter exit can abort the process ("terminate called without an active
        # exception", SIGABRT; apache/arrow#34314), which CI once saw after a clean exit 2
        return pq.read_table(pa.BufferReader(data), columns=columns,
                             page_checksum_verification=True, use_threads=False,
                             pre_buffer=False)
    except Exception:
        raise ResultsError(f"results file {path} is corrupt (not readable Parquet)",
                           "rerun the grid (rewardlab run) to recompute it") from None


def load_trials(folder: Path) -> "pandas.DataFrame":  # noqa: F821
    import pandas as pd  # lazy: only the loaders need it; every worker imports store
    seeds = sorted(completed_seeds(folder, check=False))
    manifest = read_manifest(folder)
    frames = [read_table(folder, seed_paths(folder, s)[1], manifest=manifest).to_pandas()
              for s in seeds]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load_steps(folder: Path, seeds: Iterable[int] | None = None) -> "pandas.DataFrame":  # noqa: F821
    import pandas as pd  # lazy: only the loaders need it; every worker imports store
    chosen = sorted(completed_seeds(folder, check=False) if seeds is None else seeds)
    manifest = read_manifest(folder)
    frames = [read_table(folder, seed_paths(folder, s)[0], manifest=manifest).to_pandas()
              for s in chosen]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load(out: Path, grid: str, what: str = "trials") -> "pandas.DataFrame":  # noqa: F821
    """A whole grid as one DataFrame: ``what`` = 'trials' (per-trial records) or 'steps'.

    Each row carries its cell key and the cell's axis values as columns.
    """
    import pandas as pd  # lazy: only the loaders need it; every worker imports store
    if what not in ("trials", "steps"):
        raise ResultsError(f"cannot load '{what}'", "use what='trials' or what='steps'")
    frames = []
    for c in read_index(out, grid):
        folder = grid_dir(out, grid) / c["key"]
        df = load_trials(folder) if what == "trials" else load_steps(folder)
        if df.empty:
            continue
        df.insert(0, "cell", c["key"])
        for axis, value in c["axes"].items():
            df[axis] = [value] * len(df) if isinstance(value, list) else value
        frames.append(df)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load_trajectories(folder: Path, seeds: Iterable[int] | None = None) -> Trajectories:
    """The stored seeds of a cell back as :class:`Trajectories` (for metrics and logging)."""
    folder = Path(folder)
    info = read_json(folder / "trajectory_info.json")
    chosen = sorted(completed_seeds(folder, check=False) if seeds is None else seeds)
    if not chosen:
        raise no_seeds_error(folder)
    T, S = info["trials"], info["steps"]
    n, m = len(info["state_names"]), len(info["action_names"])
    B = len(chosen)
    states = np.empty((B, T, S + 1, n))
    actions = np.empty((B, T, S, m))
    rewards = np.empty((B, T, S))
    comps = {c: np.empty((B, T, S)) for c in info["component_names"]}
    events = {e: np.empty((B, T, S)) for e in info.get("event_names", [])}
    returns = np.empty((B, T))
    discounted = np.empty((B, T))
    diverged_trial = np.full(B, -1, dtype=np.int64)
    diagnostics: dict[str, np.ndarray] = {}
    manifest = read_manifest(folder)
    for b, seed in enumerate(chosen):
        steps_path, trials_path = seed_paths(folder, seed)
        st = read_table(folder, steps_path, manifest=manifest)
        tr = read_table(folder, trials_path, manifest=manifest)
        if st.num_rows != T * (S + 1) or tr.num_rows != T:
            raise ResultsError(f"results of seed {seed} in {folder} have the wrong length",
                               "delete the seed's files and rerun")
        for j, name in enumerate(info["state_names"]):
            states[b, :, :, j] = st.column(f"state.{name}").to_numpy().reshape(T, S + 1)
        for j, name in enumerate(info["action_names"]):
            actions[b, :, :, j] = st.column(f"action.{name}").to_numpy().reshape(T, S + 1)[:, :S]
        rewards[b] = st.column("reward").to_numpy().reshape(T, S + 1)[:, :S]
        for c in comps:
            comps[c][b] = st.column(f"reward.{c}").to_numpy().reshape(T, S + 1)[:, :S]
        for e in events:
            events[e][b] = st.column(f"event.{e}").to_numpy().reshape(T, S + 1)[:, :S]
        returns[b] = tr.column("return").to_numpy()
        discounted[b] = tr.column("discounted_return").to_numpy()
        div = tr.column("diverged").to_numpy(zero_copy_only=False)
        if div.any():
            diverged_trial[b] = int(np.argmax(div))
        for name in tr.column_names:
            if name.startswith("diag."):
                diagnostics.setdefault(name[5:], np.empty((B, T)))[b] = tr.column(name).to_numpy()
    return Trajectories(seeds=np.asarray(chosen, dtype=np.int64), states=states, actions=actions,
                        rewards=rewards, components=comps, returns=returns, discounted=discounted,
                        diverged_trial=diverged_trial, diagnostics=diagnostics, info=info,
                        events=events)
