"""Derived files of a results folder that ``run`` rewrites when they are missing, corrupt or of
the wrong shape (:mod:`bench.store.schema`: the readers' and ``verify``'s own check).

A cell's Parquet files are the data; ``trajectory_info.json`` (what the metrics need besides the
arrays) and ``meta.json`` (provenance) are derived. Were they written only next to newly
computed seeds, a complete cell that lost one (a kill between renames, a hand edit, a disk
that lied) would say "nothing to compute" forever while ``claims`` and ``report`` failed on it.
:func:`problems` finds them (reading only, so a complete folder needs no lock and may be
read-only); :func:`repair` rewrites them atomically:

- ``trajectory_info.json`` from the cell's plant (``dt``, names, units, which states wrap), the
  column order of one stored seed's step table (reward components, events) and the cell's
  schedule: exactly what the runner wrote (the same canonical JSON);
- ``meta.json`` from this run's provenance, marked ``"repaired": true`` (the original wall time
  is lost).

``cell.json`` is rewritten from the grid by :func:`bench.store.results.prepare_cell`;
``index.json`` and ``grid.toml`` are rewritten by every run that writes, and left alone when
they already hold what it would write (:func:`bench.store.atomic.write_text_if_changed`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from bench.config import canonical_json
from bench.errors import ResultsError
from bench.plan.grid import build_plugins
from bench.store import atomic
from bench.store import results as store

INFO = "trajectory_info.json"
META = "meta.json"


def _broken(path: Path) -> bool:
    try:
        store.read_json(path)
    except ResultsError:
        return True
    return False


def problems(folder: Path) -> list[str]:
    """Names of the derived files of a cell folder that are missing, corrupt or of the wrong
    shape (:mod:`bench.store.schema`; only for a cell with stored seeds: an empty cell gets
    them with its first seed)."""
    folder = Path(folder)
    if not store.completed_seeds(folder, check=False):
        # no data yet: the first stored seed writes trajectory_info.json, unless a broken one
        # is in the way (and a broken meta.json is rewritten by the first job's end)
        exists = (folder / INFO).exists()
        return [INFO] if exists and _broken(folder / INFO) else []
    return [name for name in (INFO, META) if _broken(folder / name)]


def trajectory_info(folder: Path, cell: Any) -> dict[str, Any]:
    """The runner's ``Trajectories.info`` of ``cell``, rebuilt without running it."""
    classes, configs = build_plugins(cell.document)
    plant = classes["plant"](configs["plant"])
    sspec, aspec = plant.state_spec, plant.action_spec
    seed = min(store.completed_seeds(folder, check=False))
    columns = pq.read_schema(store.seed_paths(folder, seed)[0]).names
    components = [c[len("reward."):] for c in columns if c.startswith("reward.")]
    events = tuple(getattr(plant, "event_names", ()))
    return {
        "dt": float(plant.dt),
        "state_names": list(sspec.names), "state_units": list(sspec.units),
        "state_wrap": list(sspec.wrap),
        "action_names": list(aspec.names), "action_units": list(aspec.units),
        "component_names": components, "event_names": list(events),
        "gamma": cell.discount, "trials": cell.trials, "steps": cell.steps,
        "continuing": cell.continuing, "greedy_final": cell.greedy_final,
    }


def repair(folder: Path, cell: Any, provenance: dict[str, Any]) -> list[str]:
    """Rewrite what :func:`problems` names; returns those names."""
    folder = Path(folder)
    bad = problems(folder)
    if INFO in bad and not store.completed_seeds(folder, check=False):
        (folder / INFO).unlink(missing_ok=True)
    elif INFO in bad:
        atomic.write_text(folder / INFO, canonical_json(trajectory_info(folder, cell)) + "\n")
    if META in bad:
        store.write_meta(folder, {**provenance, "grid": cell.grid, "key": cell.key,
                                  "repaired": True, "seeds_computed": [],
                                  "finished_unix": round(time.time(), 3)})
    return bad
