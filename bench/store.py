"""The results store: ``OUT/<grid-name>/<cell-key>/`` with one pair of Parquet files per seed.

::

    OUT/<grid>/grid.toml                       the grid file of the last run, verbatim
    OUT/<grid>/index.json                      cell key -> axis values, labels
    OUT/<grid>/<key>/cell.json                 the resolved cell (canonical, hashed into key)
    OUT/<grid>/<key>/meta.json                 versions, git commit, platform, wall time
    OUT/<grid>/<key>/seeds/seed-000007.steps.parquet    every step of every trial (and events)
    OUT/<grid>/<key>/seeds/seed-000007.trials.parquet   one record per trial
    OUT/<grid>/<key>/errors.json               error records of failed jobs, if any

A seed is complete when its ``trials`` file exists (written after its ``steps`` file); both are
written under a temporary name and renamed. Step rows run k = 0 … steps per trial: ``state.*``
is x_k, ``action.*`` is u_k and ``reward`` is r_{k+1}; the last row of a trial (k = steps)
holds x_N with NaN action and reward.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bench import atomic
from bench.config import canonical_json
from bench.errors import ResultsError
from bench.grid import ResolvedCell
from bench.runner import Trajectories

SEED_RE = re.compile(r"^seed-(\d{6})\.trials\.parquet$")


def grid_dir(out: Path, grid: str) -> Path:
    return Path(out) / grid


def cell_dir(out: Path, cell: ResolvedCell) -> Path:
    return grid_dir(out, cell.grid) / cell.key


def seed_paths(folder: Path, seed: int) -> tuple[Path, Path]:
    base = folder / "seeds" / f"seed-{seed:06d}"
    return Path(f"{base}.steps.parquet"), Path(f"{base}.trials.parquet")


def cell_record(cell: ResolvedCell) -> dict[str, Any]:
    return {"grid": cell.grid, "key": cell.key, "digest": cell.digest,
            "axes": {k: v for k, v in cell.axes}, "document": cell.document}


# files that `run` rewrites from the data when they are missing or corrupt (bench.repair)
DERIVED = ("trajectory_info.json", "meta.json", "index.json")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        state = "missing" if isinstance(err, FileNotFoundError) else \
            f"corrupt ({type(err).__name__})"
        fix = ("rerun `rewardlab run` on its grid (with the same --out): it rewrites it from the "
               "stored data" if path.name in DERIVED else "delete it, or rerun with --force")
        raise ResultsError(f"results file {path} is {state}", fix) from None


def prepare_cell(out: Path, cell: ResolvedCell) -> Path:
    """Create the cell's folder and ``cell.json``, or check the existing one matches."""
    folder = cell_dir(out, cell)
    path = folder / "cell.json"
    if path.exists():
        record = _read_json(path)
        if not isinstance(record, dict) or record.get("digest") != cell.digest:
            raise ResultsError(f"results file {path} does not match cell {cell.key}",
                               "delete the folder, or rerun with --force")
    else:
        atomic.write_text(path, canonical_json(cell_record(cell)) + "\n")
    return folder


def completed_seeds(folder: Path, check: bool = True) -> set[int]:
    """Seeds with complete results in a cell folder; ``check`` reads each file's footer."""
    done = set()
    seeds_dir = folder / "seeds"
    if not seeds_dir.is_dir():
        return done
    for p in seeds_dir.iterdir():
        m = SEED_RE.match(p.name)
        if not m:
            continue
        seed = int(m.group(1))
        steps, trials = seed_paths(folder, seed)
        if not steps.exists():
            raise ResultsError(f"results of seed {seed} in {folder} lack {steps.name}",
                               "delete the seed's files, or rerun with --force")
        if check:
            for f in (steps, trials):
                try:
                    pq.read_metadata(f)
                except Exception:
                    raise ResultsError(f"results file {f} is corrupt (not readable Parquet)",
                                       "delete it, or rerun with --force") from None
        done.add(seed)
    return done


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
    return pa.table(cols)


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
    return pa.table(cols)


def _write_parquet(path: Path, table: pa.Table) -> None:
    # Fixed writer options and no pandas metadata: same arrays -> same bytes.
    atomic.write_with(path, lambda tmp: pq.write_table(
        table, tmp, compression="zstd", use_dictionary=False, write_statistics=True,
        store_schema=False))


def write_seeds(folder: Path, traj: Trajectories) -> list[int]:
    """Write each seed's step and trial records; returns the seeds written."""
    written = []
    info_path = folder / "trajectory_info.json"
    if not info_path.exists():
        atomic.write_text(info_path, canonical_json(traj.info) + "\n")
    for row, seed in enumerate(traj.seeds):
        steps, trials = seed_paths(folder, int(seed))
        _write_parquet(steps, _step_table(traj, row))
        _write_parquet(trials, _trial_table(traj, row))
        written.append(int(seed))
    return written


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
    """The grid-level files (path -> text) that :func:`write_index` writes."""
    gdir = grid_dir(out, grid_name)
    entries = [{"key": c.key, "label": c.label, "axes": {k: v for k, v in c.axes},
                "plant": c.document["plant"]["name"], "learner": c.document["learner"]["name"],
                "reward": c.document["reward"]["name"]} for c in cells]
    return {gdir / "index.json": json.dumps({"grid": grid_name, "cells": entries},
                                            indent=2) + "\n",
            gdir / "grid.toml": grid_source}


def write_index(out: Path, grid_name: str, grid_source: str,
                cells: Iterable[ResolvedCell]) -> None:
    """The grid-level index: the cells of the grid as last run, with their axis values, so one
    call loads a grid. Cell folders of earlier versions of the grid stay (a cache) unindexed.
    A file that already holds what would be written is left alone (a complete results folder
    stays untouched, and may be read-only)."""
    for path, text in index_files(out, grid_name, grid_source, cells).items():
        atomic.write_text_if_changed(path, text)


# ---------------------------------------------------------------- reading

def read_index(out: Path, grid: str) -> list[dict[str, Any]]:
    path = grid_dir(out, grid) / "index.json"
    if not path.exists():
        raise ResultsError(f"no results for grid '{grid}' under {out} (no {path.name})",
                           f"run it first: rewardlab run {grid} --out {out}")
    doc = _read_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("cells"), list):
        raise ResultsError(f"results file {path} is corrupt (no cell list)",
                           "delete it and rerun the grid")
    return doc["cells"]


def read_cell(folder: Path) -> dict[str, Any]:
    record = _read_json(Path(folder) / "cell.json")
    if not isinstance(record, dict) or "document" not in record:
        raise ResultsError(f"results file {folder}/cell.json is corrupt",
                           "delete the cell folder and rerun")
    return record


def _read_table(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except Exception:
        raise ResultsError(f"results file {path} is corrupt (not readable Parquet)",
                           "delete it, or rerun with --force") from None


def load_trials(folder: Path) -> "pandas.DataFrame":  # noqa: F821
    import pandas as pd
    seeds = sorted(completed_seeds(folder, check=False))
    frames = [_read_table(seed_paths(folder, s)[1]).to_pandas() for s in seeds]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load_steps(folder: Path, seeds: Iterable[int] | None = None) -> "pandas.DataFrame":  # noqa: F821
    import pandas as pd
    chosen = sorted(completed_seeds(folder, check=False) if seeds is None else seeds)
    frames = [_read_table(seed_paths(folder, s)[0]).to_pandas() for s in chosen]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load(out: Path, grid: str, what: str = "trials") -> "pandas.DataFrame":  # noqa: F821
    """A whole grid as one DataFrame: ``what`` = 'trials' (per-trial records) or 'steps'.

    Each row carries its cell key and the cell's axis values as columns.
    """
    import pandas as pd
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
    info = _read_json(folder / "trajectory_info.json")
    chosen = sorted(completed_seeds(folder, check=False) if seeds is None else seeds)
    if not chosen:
        raise ResultsError(f"no complete seeds in {folder}", "run the grid first")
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
    for b, seed in enumerate(chosen):
        steps_path, trials_path = seed_paths(folder, seed)
        st = _read_table(steps_path)
        tr = _read_table(trials_path)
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
