"""Code fingerprints: which source produced a cell's numbers.

A cell's key covers its configuration; this covers its code. A module's digest is the sha256 of
its syntax tree (:mod:`ast`) with docstrings removed, so editing a comment, a docstring or the
layout keeps the cache while any change to what runs recomputes.

A plugin's fingerprint covers:

- its own module, without the classes it does not use: every top-level statement but class
  definitions, the plugin class, and the classes those refer to by name, transitively (its
  bases, its ``Config``); so changing the quadratic reward's formula does not touch the cells
  of the absolute-value reward that lives in the same module;
- every module of the project's packages (``bench``, ``plants``, ``learners``, ``rewards``) or
  of the plugin's own top-level package that it imports, transitively, whole;
- modules a plugin names itself with a classmethod ``code_modules(config) -> list[str]`` (e.g.
  an external policy it loads by name), whole, with their local imports.

:data:`HARNESS` lists the harness modules on the computation path (runner, seeding, grid
resolution, configs, specs); their imports are followed too.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.machinery
import importlib.util
import sys
from collections.abc import Iterable
from pathlib import Path

PROJECT_PACKAGES = ("bench", "plants", "learners", "rewards")
HARNESS = ("bench.run.runner", "bench.plan.seeding", "bench.plan.grid", "bench.config", "bench.types")
_DOC_OWNERS = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)

_trees: dict[tuple[str, str], ast.Module] = {}
_parts: dict[tuple[int, str | None, str], tuple[str, set[str]]] = {}
"""(tree, class kept or None, module name) -> (digest, imports): a grid resolves the same
modules for every cell and plugin, and dumping a tree costs more than parsing it."""


def _source_file(module: str) -> Path | None:
    """The ``.py`` file of ``module``, found without importing it or its parents
    (``importlib.util.find_spec`` imports the parent packages)."""
    parts = module.split(".")
    try:
        spec = importlib.util.find_spec(parts[0]) if parts[0] not in sys.modules else \
            getattr(sys.modules[parts[0]], "__spec__", None)
        for i in range(1, len(parts)):
            if spec is None or spec.submodule_search_locations is None:
                return None
            spec = importlib.machinery.PathFinder.find_spec(
                ".".join(parts[:i + 1]), list(spec.submodule_search_locations))
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _tree(path: Path) -> ast.Module:
    """The module's tree without docstrings, memoised by the source's hash (parsing is the
    cost; a fresh copy would be needed only by a caller that mutates it, and none does)."""
    source = path.read_bytes()
    key = (str(path), hashlib.sha256(source).hexdigest())
    if key not in _trees:
        tree = ast.parse(source, filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, _DOC_OWNERS):
                body = node.body
                if body and isinstance(body[0], ast.Expr) and isinstance(
                        body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
                    node.body = body[1:] or [ast.Pass()]
        _trees[key] = tree
    return _trees[key]


def _imports(nodes: Iterable[ast.AST], module: str, is_package: bool) -> set[str]:
    out: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]
    for top in nodes:
        for node in ast.walk(top):
            if isinstance(node, ast.Import):
                out.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1])
                    target = f"{base}.{node.module}" if node.module else base
                else:
                    target = node.module or ""
                out.add(target)
                # `from pkg import mod` may name a submodule.
                out.update(f"{target}.{alias.name}" for alias in node.names)
    return out


def _names(nodes: Iterable[ast.AST]) -> set[str]:
    return {n.id for top in nodes for n in ast.walk(top) if isinstance(n, ast.Name)}


def _used_part(tree: ast.Module, klass: str) -> list[ast.stmt]:
    """The top-level statements of a module that class ``klass`` can depend on: all but the
    class definitions, plus ``klass`` and the classes named in what is kept, transitively."""
    classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    if klass not in classes:
        return list(tree.body)
    keep = {klass}
    while True:
        kept = [n for n in tree.body if not isinstance(n, ast.ClassDef) or n.name in keep]
        more = (_names(kept) & set(classes)) - keep
        if not more:
            return kept
        keep |= more


def _digest(nodes: list[ast.stmt]) -> str:
    dump = "\n".join(ast.dump(n) for n in nodes)
    return hashlib.sha256(dump.encode("utf-8")).hexdigest()


def modules(roots: Iterable[str], klass: tuple[str, str] | None = None) -> dict[str, str]:
    """module name -> digest, for ``roots`` and the local modules they import, transitively.

    Local: of the project's packages or of a root's own top-level package. Names that do not
    resolve to a ``.py`` file (a class imported by ``from m import C``, C extensions) are
    skipped. ``klass`` = (module, class): that module counts only the part the class uses.
    """
    roots = list(roots)
    local = set(PROJECT_PACKAGES) | {r.split(".")[0] for r in roots}
    seen: dict[str, str] = {}
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen or name.split(".")[0] not in local:
            continue
        path = _source_file(name)
        if path is None:
            continue
        tree = _tree(path)  # memoised and kept alive in _trees, so its id names it
        part = klass[1] if klass and klass[0] == name else None
        key = (id(tree), part, name)
        if key not in _parts:
            nodes = _used_part(tree, part) if part else list(tree.body)
            _parts[key] = (_digest(nodes), _imports(nodes, name, path.name == "__init__.py"))
        seen[name], imports = _parts[key]
        todo.extend(imports)
    return seen


def combine(digests: dict[str, str]) -> str:
    """One sha256 over (module, digest) pairs in name order."""
    h = hashlib.sha256()
    for name in sorted(digests):
        h.update(f"{name}\0{digests[name]}\n".encode())
    return h.hexdigest()


def of_plugin(klass: type, config: object) -> str:
    """Fingerprint of a plugin class's code (see the module docstring)."""
    roots = [klass.__module__]
    extra = getattr(klass, "code_modules", None)
    if callable(extra):
        roots += list(extra(config))
    return combine(modules(roots, (klass.__module__, klass.__qualname__.split(".")[0])))


def of_harness() -> str:
    """Fingerprint of the harness modules on the computation path (:data:`HARNESS`)."""
    return combine(modules(HARNESS))
