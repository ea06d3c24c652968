"""A paper as a plugin: what the claims engine needs from a paper's folder (:mod:`bench.plan.catalog`).

A paper folder holds ``grid.toml`` (the exact source of every number), ``claims.toml`` (the
published values, tolerances with their reasons, and the verdicts recorded by
``rewardlab claims … --record``) and a Python module (by default ``<package>.paper`` of the
paper's package, registered in the entry-point group ``rewardlab.papers``: :mod:`bench.plan.catalog`;
a claims file may name another with ``metrics = "module"``) that provides:

- ``load_cells(results, grid, seed) -> list[Cell]``: the stored cells of the grid as last run
  under that base seed, read from the results store only (no plugin is built);
- ``METRICS``: name -> :class:`ExperimentMetric` or :class:`CurveMetric`;
- optionally ``KINDS``: paper-specific claim kinds (name -> function, as in
  :mod:`bench.claims.kinds`), and ``READINGS``: option -> allowed values, the named readings of
  the paper's definitions that a claims file chooses among (``[reading]``).

So a new paper adds files; the harness core does not grow.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import ModuleType
from typing import Any, Union

import numpy as np

from bench.errors import RewardlabError
from bench.plan import catalog

Reading = Mapping[str, Any]


@dataclass
class Cell:
    """One stored cell as the claims see it: E experiments (rows), sorted by seed."""

    key: str
    axes: dict[str, Any]
    document: dict[str, Any]
    seeds: np.ndarray
    diverged: np.ndarray

    @property
    def base_seed(self) -> int:
        return int(self.document["schedule"]["base_seed"])

    def first(self, n: int) -> Cell:
        """The cell restricted to its seeds 0 … n−1 (a claims file's ``experiments``), so a
        verdict never depends on how many more seeds happen to be stored."""
        rows = np.flatnonzero(self.seeds < n)
        if rows.size == self.seeds.size:
            return self
        changes = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray) and value.shape[:1] == self.seeds.shape:
                changes[f.name] = value[rows]
            elif isinstance(value, dict) and value and all(
                    isinstance(v, np.ndarray) and v.shape[:1] == self.seeds.shape
                    for v in value.values()) and f.name not in ("axes", "document"):
                changes[f.name] = {k: v[rows] for k, v in value.items()}
        return replace(self, **changes)


@dataclass(frozen=True)
class Values:
    """A per-experiment metric: ``values`` (E,) with NaN where undefined; where ``censored``
    is True the value is a bound (the true value is at least it: e.g. a level never reached
    within the trial is given the trial's length)."""

    values: np.ndarray
    censored: np.ndarray | None = None


@dataclass(frozen=True)
class ExperimentMetric:
    """A metric with one value per experiment; claims use its mean over experiments."""

    name: str
    unit: str
    values: Callable[[Cell, Reading], Values]
    doc: str = ""


@dataclass(frozen=True)
class CurveMetric:
    """A statistic of the mean curve over experiments (e.g. the learning curve's settling time,
    Eq. (A.3)): ``rows(cell, reading)`` gives the per-experiment curves (E, T), and
    ``statistic(cell, reading)`` the function of the mean curve (T,) → float, NaN where
    undefined and +inf where censored late (a curve that never settles)."""

    name: str
    unit: str
    rows: Callable[[Cell, Reading], np.ndarray]
    statistic: Callable[[Cell, Reading], Callable[[np.ndarray], float]]
    doc: str = ""


Metric = Union[ExperimentMetric, CurveMetric]


@dataclass(frozen=True)
class Paper:
    """A loaded paper module."""

    name: str
    module: ModuleType
    metrics: dict[str, Metric] = field(default_factory=dict)
    kinds: dict[str, Callable[..., Any]] = field(default_factory=dict)
    readings: dict[str, tuple[Any, ...]] = field(default_factory=dict)

    def load_cells(self, results: Any, grid: str, seed: int | None) -> list[Cell]:
        return self.module.load_cells(results, grid, seed)


class PaperError(RewardlabError):
    """A paper module that cannot be imported or lacks what the claims engine needs."""


def load(name: str, module: str | None = None) -> Paper:
    if module is None:
        pkg = catalog.papers().get(name)
        if pkg is None:
            raise PaperError(f"paper '{name}' is not registered (entry-point group "
                             f"{catalog.GROUP})",
                             "register its package there, or name its module with "
                             "metrics = \"package.module\" in claims.toml")
        module = pkg.module
    target = module
    try:
        mod = importlib.import_module(target)
    except ImportError as err:
        raise PaperError(f"paper '{name}': cannot import its module {target} ({err})",
                         "name the module with metrics = \"package.module\" in claims.toml"
                         ) from None
    for attr in ("load_cells", "METRICS"):
        if not hasattr(mod, attr):
            raise PaperError(f"paper module {target} has no {attr}",
                             "define load_cells(results, grid, seed) and METRICS")
    return Paper(name=name, module=mod, metrics=dict(mod.METRICS),
                 kinds=dict(getattr(mod, "KINDS", {})),
                 readings={k: tuple(v) for k, v in getattr(mod, "READINGS", {}).items()})
