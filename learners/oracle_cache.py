"""The oracle's caches (:mod:`learners.oracle`): solutions in memory and on disk.

The value function is computed once per configuration: an in-process cache and an on-disk cache
``$XDG_CACHE_HOME/rewardlab/oracle/<sha256>.npz`` (``~/.cache`` without XDG_CACHE_HOME;
``REWARDLAB_ORACLE_CACHE=<folder>`` moves it, ``=off`` disables it), written atomically, with a
lock so that the worker processes of a grid compute each cell's V once. The key (computed by the
learner, ``Oracle._key``) is the sha256 of the oracle's VERSION and solver config
(``SOLVER_FIELDS``: the act-time search does not change V), the sources of the learner's and the
solver's modules, the plant's and the reward's classes, VERSIONs, configs and specs, and
a probe: the bits of ``plant.step`` and the reward on a fixed sample of the grid's transitions,
so a change of their numbers without a VERSION bump also misses the cache. Nothing else
invalidates it; delete the folder to reclaim the space.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from bench import config as bconfig
from bench.store import atomic
from learners.oracle_solver import Solution, StateGrid

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock (see lock())
    fcntl = None

CACHE_ENV = "REWARDLAB_ORACLE_CACHE"
_MEMO_SIZE = 8


_memo: OrderedDict[str, Solution] = OrderedDict()


def clear_memory_cache() -> None:
    """Forget the in-process solutions (the on-disk cache stays)."""
    _memo.clear()


def cache_folder() -> Path | None:
    """The on-disk cache folder, or None when ``REWARDLAB_ORACLE_CACHE=off``."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rewardlab" / "oracle"


def plain(v: Any) -> Any:
    """JSON-able and canonical: tuples as lists, non-finite floats as strings."""
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else repr(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def describe(obj: Any) -> dict[str, Any]:
    cls = type(obj)
    conf = getattr(obj, "config", None)
    return {"class": f"{cls.__module__}:{cls.__qualname__}",
            "version": str(getattr(cls, "VERSION", "?")),
            "config": plain(bconfig.to_dict(conf)) if dataclasses.is_dataclass(conf) else None}


def source_digest(*modules: ModuleType) -> str:
    """The sha256 of the source files of ``modules`` (those that compute V)."""
    h = hashlib.sha256()
    try:
        for mod in modules:
            h.update(Path(mod.__file__).read_bytes())
    except (OSError, TypeError):  # e.g. a zipped install: the VERSION alone then guards V
        return "unavailable"
    return h.hexdigest()


def remember(sol: Solution) -> Solution:
    """Keep ``sol`` in memory (the last few solutions of this process)."""
    _memo[sol.key] = sol
    while len(_memo) > _MEMO_SIZE:
        _memo.popitem(last=False)
    return sol


def recall(key: str) -> Solution | None:
    """The in-memory solution of ``key``, if any."""
    if key in _memo:
        _memo.move_to_end(key)
        return _memo[key]
    return None


def load(path: Path, key: str, grid: StateGrid, actions: np.ndarray) -> Solution | None:
    """The stored solution, or None when missing, unreadable or not this key's."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            V = np.array(data["V"], dtype=np.float64)
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    if meta.get("key") != key or V.shape != (grid.size,) or not np.isfinite(V).all():
        return None
    info = dict(meta.get("info", {}))
    info["source"] = "disk"
    return Solution(key=key, grid=grid, actions=actions, V=V, info=info)


def store(path: Path, sol: Solution, config: Any) -> None:
    """Write ``sol`` atomically (with the learner's ``config`` for the reader's benefit); a
    failure is a warning: the cache is an optimisation, the run goes on without it."""
    meta = json.dumps({"key": sol.key, "info": sol.info, "config": bconfig.to_dict(config)})

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
            np.savez(fh, V=sol.V, meta=np.array(meta))

    try:
        atomic.write_with(path, write)
    except OSError as err:
        warnings.warn(f"learner oracle: cannot write the cache {path}: {err}", stacklevel=3)


@contextlib.contextmanager
def lock(path: Path) -> Iterator[None]:
    """An exclusive advisory lock (POSIX flock) while a solution is computed; none elsewhere."""
    if fcntl is None:  # pragma: no cover - not POSIX
        yield
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(path, "a+b")
    except OSError:
        yield
        return
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()


@contextlib.contextmanager
def no_disk_cache() -> Iterator[None]:
    """The disk cache off while the block runs (fresh solves, e.g. to time them)."""
    old = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = "off"
    try:
        yield
    finally:
        if old is None:
            del os.environ[CACHE_ENV]
        else:
            os.environ[CACHE_ENV] = old
