"""Plugins by name, through the entry-point groups ``rewardlab.{plants,rewards,learners}``.

Lookups are lazy: :func:`load` imports one plugin, :func:`available` imports none.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from bench.errors import PluginError, did_you_mean

KINDS = {"plant": "rewardlab.plants", "reward": "rewardlab.rewards",
         "learner": "rewardlab.learners"}

_cache: dict[tuple[str, str], Any] = {}


def _group(kind: str) -> str:
    if kind not in KINDS:
        raise PluginError(f"no plugin kind '{kind}'.{did_you_mean(kind, KINDS)}",
                          f"kinds: {', '.join(KINDS)}")
    return KINDS[kind]


_scanned: dict[str, dict[str, Any]] = {}


def _entry_points(kind: str) -> dict[str, Any]:
    # One scan of the installed distributions per kind and process (each costs tens of ms, and
    # a run asks many times); what is installed does not change while a command runs.
    group = _group(kind)
    if group not in _scanned:
        _scanned[group] = {ep.name: ep for ep in entry_points(group=group)}
    return _scanned[group]


def available(kind: str) -> list[str]:
    """The names registered for ``kind`` ('plant', 'reward' or 'learner'), sorted."""
    return sorted(_entry_points(kind))


def load(kind: str, name: str) -> Any:
    """The plugin class registered as ``name`` for ``kind``."""
    key = (kind, name)
    if key in _cache:
        return _cache[key]
    eps = _entry_points(kind)
    if not eps:
        raise PluginError(f"no {kind} plugins are registered (group {KINDS[kind]} is empty)",
                          "the project is not installed: run pip install -e .")
    if name not in eps:
        raise PluginError(
            f"no {kind} named '{name}'.{did_you_mean(name, eps)} Available: {', '.join(sorted(eps))}",
            "")
    ep = eps[name]
    try:
        obj = ep.load()
    except Exception as err:  # a broken plugin must not look like a missing one
        raise PluginError(f"{kind} '{name}' failed to import from {ep.value}: "
                          f"{type(err).__name__}: {err}", "fix or reinstall that package") from None
    for attr in ("Config", "VERSION"):
        if not hasattr(obj, attr):
            raise PluginError(f"{kind} '{name}' ({ep.value}) has no {attr}",
                              f"give the plugin class a {attr}")
    _cache[key] = obj
    return obj


def in_process() -> dict[tuple[str, str], Any]:
    """Plugins known to this process that are not entry points (registered by a test or a
    notebook straight into the cache), which a worker process must be told about; only those
    that can be pickled by reference (module-level classes)."""
    import pickle
    out = {}
    for (kind, name), klass in list(_cache.items()):
        try:
            eps = _entry_points(kind)
        except PluginError:
            continue
        if name in eps and eps[name].value == f"{klass.__module__}:{klass.__qualname__}":
            continue
        try:
            pickle.dumps(klass)
        except Exception:  # noqa: BLE001 - a local class: the worker reports it as unknown
            continue
        out[(kind, name)] = klass
    return out


def install(plugins: dict[tuple[str, str], Any]) -> None:
    """Make ``plugins`` (from :func:`in_process` of the parent) known in this process."""
    for key, klass in plugins.items():
        _cache.setdefault(key, klass)


def target(kind: str, name: str) -> str:
    """The ``module:attr`` an entry point names (for error messages and meta.json)."""
    eps = _entry_points(kind)
    return eps[name].value if name in eps else "?"
