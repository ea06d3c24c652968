"""Grid files (TOML): a base experiment plus explicit axes, expanded into cells.

::

    name = "mygrid"         # names the results folder
    seed = 2014             # base seed of the seed tree
    experiments = 50        # seeds 0 .. experiments-1
    trials = 200
    steps = 100
    discount = 0.97         # gamma of the discounted return in the trial records
    continuing = false      # true: no reset between trials (a trial is a block of steps)
    greedy_final = true     # the final trial is a greedy test (no exploration, no actor update)

    [plant]
    name = "arm"            # entry-point name; other keys are the plugin's parameters
    [learner]
    name = "fixed"
    [reward]
    name = "quadratic"
    q = [5.0, 0.1]          # a list-valued parameter is a value, not an axis

    [grid]                  # axes: every leaf is a list of values, one cell per combination
    reward.name = ["quadratic", "absolute", "sqrt"]
    # a list of tables is a variant axis: each table's overrides apply together
    variant = [{}, { "reward.state" = "current" }, { "learner.sigma" = 0.5 }]
    learner = [{ name = "differential_ac" }, { name = "discounted_ac", gamma = 0.9 }]

Cells are the Cartesian product of the axes in file order. Validation happens here and in
:func:`resolve`, before anything is written.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from bench import config as cfg
from bench.errors import GridError, RewardlabError, did_you_mean
from bench.plan import catalog, fingerprint, registry

SECTIONS = ("plant", "learner", "reward")
TOP_KEYS = ("name", "description", "seed", "experiments", "trials", "steps", "discount",
            "continuing", "greedy_final", *SECTIONS, "grid")
KIND_OF = {"plant": "plant", "learner": "learner", "reward": "reward"}
KEY_LENGTH = 16  # hex digits of the sha256 that name a cell's folder


def builtin_grids() -> list[str]:
    return list(catalog.grids())


def find_grid(spec: str) -> Path:
    """A grid file path, or the built-in grid of that name (:mod:`bench.plan.catalog`)."""
    path = Path(spec)
    if path.is_file():
        return path
    builtin = catalog.grids().get(spec)
    if "/" not in spec and not spec.endswith(".toml") and builtin is not None:
        return builtin
    raise GridError(f"no grid file '{spec}'",
                    f"give the path of a .toml grid file or a built-in grid: "
                    f"{', '.join(builtin_grids())}")


def _check_finite(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise GridError(f"{where} is {value}, not a finite number", "write a finite number")
    if isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(v, f"{where}[{i}]")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{where}.{k}")


def _count(doc: dict, key: str, where: str, default: int | None = None) -> int:
    if key not in doc:
        if default is None:
            raise GridError(f"{where}: missing '{key}'", f"add {key} = <positive integer>")
        return default
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise GridError(f"{where}: '{key}' must be an integer, got {v!r}",
                        f"write {key} = <positive integer>")
    if v <= 0:
        raise GridError(f"{where}: '{key}' must be positive, got {v}",
                        f"write {key} = 1 or more")
    return v


def _flatten_axes(table: dict, prefix: str = "") -> list[tuple[str, list]]:
    axes = []
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            axes.extend(_flatten_axes(value, path + "."))
        else:
            axes.append((path, value))
    return axes


def _variant(axis: str, table: dict, where: str) -> dict:
    """A variant: a table of overrides applied together: ``"section.param" = value``, or, for an
    axis named after a section, that section's ``param = value`` (kept as written)."""
    flat: dict[str, Any] = {}
    for key, value in _flatten_axes(table):
        parts = (f"{axis}.{key}" if axis in SECTIONS else key).split(".")
        if len(parts) != 2 or parts[0] not in SECTIONS:
            raise GridError(f"{where}: override '{key}' in grid axis '{axis}' must be "
                            f"section.param", 'e.g. {"learner.sigma" = 0.5}')
        if key in flat:  # "learner.sigma" = 1 and learner = {sigma = 2} in one table
            raise GridError(f"{where}: a table of grid axis '{axis}' sets '{key}' twice",
                            "set each parameter once per table")
        flat[key] = value
    return flat


def _check_conflicts(axes: list[tuple[str, tuple]], where: str) -> None:
    """Two axes that can set the same parameter: the later would win silently in the cells
    where both do, and the cell label would name a value that was not used."""
    owner: dict[tuple[str, str], str] = {}
    for axis, values in axes:
        keys = {(sec, param) for v in values for sec, param, _ in _overrides(axis, v)}
        for key in sorted(keys):
            if key in owner and owner[key] != axis:
                raise GridError(f"{where}: grid axes '{owner[key]}' and '{axis}' both set "
                                f"{key[0]}.{key[1]} (the later would win silently and the "
                                f"cell label would be wrong)",
                                "set each parameter in one axis only (e.g. move its values "
                                "into the variant tables)")
            owner[key] = axis


def _overrides(axis: str, value: Any) -> list[tuple[str, str, Any]]:
    if isinstance(value, dict):
        if axis in SECTIONS:
            return [(axis, key, v) for key, v in value.items()]
        return [(*path.split(".", 1), v) for path, v in value.items()]
    sec, param = axis.split(".", 1)
    return [(sec, param, value)]


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={v}" for k, v in value.items()) + "}" if value else "{}"
    return str(value)


@dataclass(frozen=True)
class Cell:
    """One combination of axis values, with the plugin sections it produces."""

    index: int
    axes: tuple[tuple[str, Any], ...]
    sections: dict[str, dict[str, Any]] = field(compare=False)

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={_show(v)}" for k, v in self.axes) or "(single cell)"


@dataclass(frozen=True)
class Grid:
    name: str
    description: str
    base_seed: int
    experiments: int
    trials: int
    steps: int
    discount: float
    continuing: bool
    greedy_final: bool
    sections: dict[str, dict[str, Any]] = field(compare=False)
    axes: tuple[tuple[str, tuple], ...]
    source: str = field(compare=False, repr=False)
    path: str = ""

    @classmethod
    def load(cls, spec: str | Path) -> Grid:
        path = find_grid(str(spec))
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise GridError(f"cannot read grid file {path}: {err}", "check the file") from None
        return cls.parse(text, str(path))

    @classmethod
    def parse(cls, text: str, path: str = "<grid>") -> Grid:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise GridError(f"{path} is not valid TOML: {err}", "fix the TOML syntax") from None
        where = path
        for key in doc:
            if key not in TOP_KEYS:
                raise GridError(f"{where}: unknown key '{key}'.{did_you_mean(key, TOP_KEYS)}",
                                f"Known keys: {', '.join(TOP_KEYS)}")
        _check_finite(doc, where)
        name = doc.get("name")
        if not isinstance(name, str) or not name or not all(
                c.isalnum() or c in "_-." for c in name) or name.startswith("."):
            raise GridError(f"{where}: 'name' must be a non-empty string of letters, digits, "
                            f"'_', '-', '.', got {name!r}", 'write name = "my-grid"')
        description = doc.get("description", "")
        if not isinstance(description, str):
            raise GridError(f"{where}: 'description' must be a string", "quote it")
        seed = doc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise GridError(f"{where}: 'seed' must be a non-negative integer, got {seed!r}",
                            "write seed = 0 or another whole number")
        experiments = _count(doc, "experiments", where)
        trials = _count(doc, "trials", where)
        steps = _count(doc, "steps", where)
        discount = doc.get("discount", 0.97)
        if isinstance(discount, bool) or not isinstance(discount, (int, float)) or not (
                0.0 <= discount <= 1.0):
            raise GridError(f"{where}: 'discount' must be a number in [0, 1], got {discount!r}",
                            "write discount = 0.97")
        flags = {}
        for key, default in (("continuing", False), ("greedy_final", True)):
            flags[key] = doc.get(key, default)
            if not isinstance(flags[key], bool):
                raise GridError(f"{where}: '{key}' must be true or false, got {flags[key]!r}",
                                f"write {key} = {str(default).lower()}")
        sections = {}
        for sec in SECTIONS:
            table = doc.get(sec)
            if not isinstance(table, dict):
                raise GridError(f"{where}: missing [{sec}] table" if table is None else
                                f"{where}: '{sec}' must be a table", f'add [{sec}] with name = "..."')
            if not isinstance(table.get("name"), str):
                raise GridError(f"{where}: [{sec}] needs a plugin name",
                                f'add name = "..." under [{sec}] '
                                f"(see rewardlab list)")
            sections[sec] = dict(table)
        grid_table = doc.get("grid", {})
        if not isinstance(grid_table, dict):
            raise GridError(f"{where}: 'grid' must be a table of axes",
                            '[grid] then e.g. reward.name = ["quadratic", "absolute"]')
        axes = []
        for axis, values in _flatten_axes(grid_table):
            if isinstance(values, list) and values and all(isinstance(v, dict) for v in values):
                values = [_variant(axis, v, where) for v in values]
            else:
                sec = axis.split(".", 1)[0]
                if sec not in SECTIONS or "." not in axis:
                    raise GridError(f"{where}: grid axis '{axis}' must name a plugin parameter "
                                    f"as section.param, or list tables of overrides",
                                    'e.g. reward.name = [...] or variant = [{"learner.sigma" '
                                    '= 0.5}, ...]')
                if len(axis.split(".")) != 2:
                    raise GridError(f"{where}: grid axis '{axis}' is nested too deep",
                                    "write section.param")
            if not isinstance(values, list) or not values:
                raise GridError(f"{where}: grid axis '{axis}' must be a non-empty list of values",
                                f"write {axis} = [value1, value2]")
            keys = [repr(v) for v in values]
            if len(set(keys)) != len(keys):
                raise GridError(f"{where}: grid axis '{axis}' repeats a value",
                                "list each value once")
            axes.append((axis, tuple(values)))
        _check_conflicts(axes, where)
        return cls(name=name, description=description, base_seed=seed,
                   experiments=experiments, trials=trials, steps=steps, discount=float(discount),
                   continuing=flags["continuing"], greedy_final=flags["greedy_final"],
                   sections=sections, axes=tuple(axes), source=text, path=path)

    def with_overrides(self, experiments: int | None = None, trials: int | None = None,
                       steps: int | None = None, seed: int | None = None) -> Grid:
        """The grid with counts or the base seed replaced (``rewardlab run --seed N``: the
        seed-stability check runs a grid under a second base seed; the seed is in every cell's
        key, so both sets of results live side by side)."""
        changes: dict[str, int] = {}
        for key, value in (("experiments", experiments), ("trials", trials), ("steps", steps)):
            if value is not None:
                if value <= 0:
                    raise GridError(f"--{key} must be positive, got {value}",
                                    f"give --{key} 1 or more")
                changes[key] = value
        if seed is not None:
            if seed < 0:
                raise GridError(f"--seed must be a non-negative integer, got {seed}",
                                "give --seed 0 or another whole number")
            changes["base_seed"] = seed
        return replace(self, **changes)

    def cells(self) -> list[Cell]:
        names = [a for a, _ in self.axes]
        out = []
        for i, combo in enumerate(itertools.product(*[v for _, v in self.axes])):
            sections = {s: dict(t) for s, t in self.sections.items()}
            for axis, value in zip(names, combo):
                for sec, param, v in _overrides(axis, value):
                    sections[sec][param] = v
            out.append(Cell(index=i, axes=tuple(zip(names, combo)), sections=sections))
        return out

    @property
    def schedule(self) -> dict[str, Any]:
        return {"base_seed": self.base_seed, "trials": self.trials, "steps": self.steps,
                "discount": self.discount, "continuing": self.continuing,
                "greedy_final": self.greedy_final}


@dataclass(frozen=True)
class ResolvedCell:
    """A cell with its plugins resolved and defaults filled; ``key`` names its results folder."""

    grid: str
    axes: tuple[tuple[str, Any], ...]
    document: dict[str, Any] = field(compare=False)
    key: str
    digest: str

    @property
    def trials(self) -> int:
        return self.document["schedule"]["trials"]

    @property
    def steps(self) -> int:
        return self.document["schedule"]["steps"]

    @property
    def base_seed(self) -> int:
        return self.document["schedule"]["base_seed"]

    @property
    def discount(self) -> float:
        return self.document["schedule"]["discount"]

    @property
    def continuing(self) -> bool:
        return self.document["schedule"]["continuing"]

    @property
    def greedy_final(self) -> bool:
        return self.document["schedule"]["greedy_final"]

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={_show(v)}" for k, v in self.axes) or "(single cell)"


def build_plugins(document: dict[str, Any]) -> tuple[dict[str, type], dict[str, Any]]:
    """Plugin classes and config objects of a resolved document."""
    classes, configs = {}, {}
    for sec in SECTIONS:
        part = document[sec]
        klass = registry.load(KIND_OF[sec], part["name"])
        classes[sec] = klass
        configs[sec] = cfg.build(klass.Config, part["config"], f"{sec} {part['name']}")
    return classes, configs


def resolve(grid: Grid, cell: Cell) -> ResolvedCell:
    """Resolve one cell: load its plugins, fill defaults, compute its key.

    The key covers the configuration (plugin names, VERSIONs, every parameter, the schedule and
    base seed) and the code (``document["code"]``: fingerprints of each plugin's modules and of
    the harness modules on the computation path, :mod:`bench.plan.fingerprint`), so changing a
    formula without bumping VERSION recomputes the cells it affects, and restoring it finds the
    old results again."""
    document: dict[str, Any] = {}
    code: dict[str, str] = {}
    for sec in SECTIONS:
        params = dict(cell.sections[sec])
        name = params.pop("name")
        if not isinstance(name, str):
            raise GridError(f"{sec}.name must be a string, got {name!r}", "quote the name")
        klass = registry.load(KIND_OF[sec], name)
        config = cfg.build(klass.Config, params, f"{sec} {name}")
        document[sec] = {"name": name, "version": str(klass.VERSION),
                         "config": cfg.to_dict(config)}
        code[sec] = fingerprint.of_plugin(klass, config)
    code["harness"] = fingerprint.of_harness()
    document["schedule"] = grid.schedule
    document["code"] = code
    canonical = cfg.canonical_json(document)
    digest = hashlib.sha256(canonical.encode("ascii")).hexdigest()
    return ResolvedCell(grid=grid.name, axes=cell.axes, document=document,
                        key=digest[:KEY_LENGTH], digest=digest)


def resolve_all(grid: Grid) -> list[ResolvedCell]:
    """Every cell of the grid, resolved; the first bad cell raises before anything runs."""
    cells = []
    for cell in grid.cells():
        try:
            cells.append(resolve(grid, cell))
        except RewardlabError as err:
            if cell.axes:
                raise type(err)(f"cell {cell.label}: {err.problem}", err.fix) from None
            raise
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise GridError(f"grid {grid.name}: two cells resolve to the same configuration",
                        "remove the duplicate axis values (e.g. a value equal to the default)")
    return cells
