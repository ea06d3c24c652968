"""The built-in grids and the installed papers, by name.

A paper is a package registered in the entry-point group ``rewardlab.papers`` (name ->
package), so another distribution adds one without the harness knowing its name. Its folder
(the package's directory) holds:

- ``grid.toml``: the paper's grid, named after the paper;
- ``<study>/grid.toml``: its variant grids, named ``<paper>-<study>`` (e.g. the ablations of a
  paper's grid are the paper's, and travel with it);
- ``claims.toml`` and the module ``<package>.paper`` (:mod:`bench.claims.paper`), optionally
  ``<package>.report`` (:mod:`reports.report`: its report sections and figures);
- in the package's ``__init__``, optionally ``GYM_ENVS`` (Gymnasium id -> (grid, reward name),
  :mod:`bench.gymenv`) and ``PROFILE_GRID`` (the grid whose first cell ``python -m bench.perf
  --profile`` measures).

Grids that are no paper's (``smoke``) live in ``bench/grids/<name>/grid.toml``.

Nothing here imports a paper's modules: packages are located with :func:`importlib.util.find_spec`
(which imports their parent packages only) so that finding a grid by name stays cheap.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any

from bench.errors import RewardlabError, did_you_mean

GROUP = "rewardlab.papers"
GRIDS = Path(__file__).parent.parent / "grids"
"""Folder of the grids that are no paper's: ``GRIDS/<name>/grid.toml``."""


class CatalogError(RewardlabError):
    """A registered paper whose package cannot be found."""


@dataclass(frozen=True)
class PaperPackage:
    """A registered paper: its name, package and folder."""

    name: str
    package: str
    folder: Path

    @property
    def claims(self) -> Path:
        return self.folder / "claims.toml"

    @property
    def module(self) -> str:
        """The paper module's default name (a claims file may name another)."""
        return f"{self.package}.paper"

    def submodule(self, name: str) -> ModuleType | None:
        """``<package>.<name>`` imported, or None when the package has no such module."""
        target = f"{self.package}.{name}"
        if importlib.util.find_spec(target) is None:
            return None
        return importlib.import_module(target)

    def declared(self, attr: str, default: Any = None) -> Any:
        """An attribute of the package's ``__init__`` (``GYM_ENVS``, ``PROFILE_GRID``)."""
        return getattr(importlib.import_module(self.package), attr, default)

    def grids(self) -> dict[str, Path]:
        out = {}
        if (self.folder / "grid.toml").is_file():
            out[self.name] = self.folder / "grid.toml"
        for path in sorted(self.folder.glob("*/grid.toml")):
            out[f"{self.name}-{path.parent.name}"] = path
        return out


_papers: dict[str, PaperPackage] | None = None


def _folder(name: str, package: str) -> Path:
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError) as err:
        spec, why = None, f" ({err})"
    else:
        why = ""
    if spec is None or not spec.submodule_search_locations:
        raise CatalogError(f"paper '{name}' names package {package}, which cannot be found{why}",
                           f"install the package or fix its entry point in group {GROUP}")
    return Path(next(iter(spec.submodule_search_locations)))


def papers() -> dict[str, PaperPackage]:
    """The registered papers by name, sorted (one scan of the entry points per process: what
    is installed does not change while a command runs)."""
    global _papers
    if _papers is None:
        found = {ep.name: ep.value for ep in entry_points(group=GROUP)}
        _papers = {name: PaperPackage(name, found[name], _folder(name, found[name]))
                   for name in sorted(found)}
    return _papers


def paper(name: str) -> PaperPackage:
    known = papers()
    if name not in known:
        raise CatalogError(f"no paper named '{name}'.{did_you_mean(name, known)}",
                           f"papers: {', '.join(known) or '(none: pip install -e .)'}")
    return known[name]


def grids() -> dict[str, Path]:
    """Every built-in grid by name: ``bench/grids`` and every paper's grids."""
    out = {p.parent.name: p for p in sorted(GRIDS.glob("*/grid.toml"))}
    for pkg in papers().values():
        out.update(pkg.grids())
    return dict(sorted(out.items()))


def grid_owner(grid: str) -> PaperPackage | None:
    """The paper whose folder holds the built-in grid ``grid``, if any."""
    for pkg in papers().values():
        if grid in pkg.grids():
            return pkg
    return None
