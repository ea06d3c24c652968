"""Checks at plan time, before anything is written: every cell's plugins start, and every job
fits in memory.

:func:`check_plugins` builds each cell's plant, reward and learner once, on a batch of one
experiment, exactly as the runner does: a parameter that only a plugin's ``__init__`` can
judge (``q = [5.0]`` for a two-state plant) or a plugin that raises there is refused with the
cell named (exit 2), instead of failing each of that cell's jobs after the results folder was
written. (A plugin that crashes the interpreter in ``__init__`` would crash this process too;
one that crashes while running is the job's error record, see :mod:`bench.run.pool`.)

:func:`check_memory` estimates each job's peak memory from the arrays the runner allocates for
its batch of B seeds (``bench.run.runner.run``: states (B, T, S+1, n), actions (B, T, S, m),
rewards, one (B, T, S) array per reward component and per plant event, the per-trial records),
twice (the worker's arrays and their pickled copy on the way to the parent), plus the learner's
memory: its ``memory_bytes(batch)`` if it has one, otherwise the NumPy arrays that a learner of
one experiment holds, times B. With ``workers`` jobs at once and the parent receiving one, a run
over the limit is refused with the job, the estimate and the limit named. The limit is
``--memory-limit`` / ``REWARDLAB_MEMORY_LIMIT`` (e.g. ``8GiB``), by default 80 % of the memory
this process may use (physical RAM, or the cgroup's limit when smaller).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.errors import PluginError, RewardlabError
from bench.plan.grid import build_plugins
from bench.plan.seeding import Role, generators

MEMORY_ENV = "REWARDLAB_MEMORY_LIMIT"
DEFAULT_FRACTION = 0.8
DIAGNOSTICS_GUESS = 8   # per-trial diagnostics a learner reports (small: (B, T) each)
_UNITS = {"": 1, "b": 1, "k": 1000, "kb": 1000, "kib": 1024, "m": 1000 ** 2, "mb": 1000 ** 2,
          "mib": 1024 ** 2, "g": 1000 ** 3, "gb": 1000 ** 3, "gib": 1024 ** 3,
          "t": 1000 ** 4, "tb": 1000 ** 4, "tib": 1024 ** 4}


def parse_size(text: str, where: str = "--memory-limit") -> int:
    """``8GiB``, ``512M``, ``2e9`` -> bytes."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    if not m or m.group(2).lower() not in _UNITS:
        raise RewardlabError(f"{where} '{text}' is not a size", "write e.g. 8GiB, 512MiB or 2e9")
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not math.isfinite(value) or value <= 0:
        raise RewardlabError(f"{where} must be positive, got '{text}'", "write e.g. 8GiB")
    return int(value)


def fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def available_memory() -> tuple[int, str]:
    """(bytes, where from) of the memory this process may use: RAM or a smaller cgroup limit."""
    total, source = 0, "RAM"
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 0
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < (total or 1 << 62):
            total, source = int(text), "the cgroup's memory limit"
    return total, source


def memory_limit(explicit: str | int | None = None) -> tuple[int, str]:
    """(bytes, how it was chosen)."""
    if explicit is not None:
        value = explicit if isinstance(explicit, int) else parse_size(explicit)
        return value, "--memory-limit"
    env = os.environ.get(MEMORY_ENV)
    if env:
        return parse_size(env, MEMORY_ENV), MEMORY_ENV
    total, source = available_memory()
    if total <= 0:
        return 1 << 62, "no limit known"
    return int(total * DEFAULT_FRACTION), f"{DEFAULT_FRACTION:.0%} of {source}"


# ------------------------------------------------------------------ plugins

@dataclass
class Probe:
    """What a cell's plugins say about the arrays of one experiment."""

    n: int
    m: int
    components: int
    events: int
    learner_bytes: int        # per experiment (NumPy arrays of a one-experiment learner)
    learner: Any              # the instance, for its optional memory_bytes(batch)


def _arrays_bytes(obj: Any, depth: int = 0, seen: set[int] | None = None) -> int:
    """NumPy bytes reachable from ``obj``'s attributes (a few levels deep)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 4:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if isinstance(obj, (list, tuple)):
        return sum(_arrays_bytes(v, depth + 1, seen) for v in obj[:64])
    if isinstance(obj, dict):
        return sum(_arrays_bytes(v, depth + 1, seen) for v in list(obj.values())[:64])
    attrs = getattr(obj, "__dict__", None)
    if attrs is None or isinstance(obj, (type, np.random.Generator)):
        return 0
    return sum(_arrays_bytes(v, depth + 1, seen) for v in attrs.values())


def probe(cell: Any) -> Probe:
    """Build the cell's plugins for one experiment as the runner does; raises RewardlabError
    (with the cell named) if one refuses its configuration or fails to start."""
    where = f"cell {cell.label}" if cell.axes else f"grid {cell.grid}"
    step = "plant"
    try:
        classes, configs = build_plugins(cell.document)
        plant = classes["plant"](configs["plant"])
        sspec, aspec = plant.state_spec, plant.action_spec
        ospec = getattr(plant, "observation_spec", sspec)
        step = "reward"
        reward = classes["reward"](configs["reward"], sspec, aspec)
        step = "learner"
        base, seeds = cell.base_seed, [0]
        # as the runner does: a planning learner (needs_plant) is given the plant
        extra = {"plant": plant} if getattr(classes["learner"], "needs_plant", False) else {}
        learner = classes["learner"](configs["learner"], ospec, aspec,
                                     generators(base, seeds, Role.LEARNER_EXPLORE),
                                     generators(base, seeds, Role.LEARNER_INIT), reward,
                                     **extra)
    except RewardlabError as err:
        raise type(err)(f"{where}: {err.problem}", err.fix) from None
    except Exception as err:  # noqa: BLE001 - a plugin's own failure, named
        name = cell.document[step]["name"]
        raise PluginError(f"{where}: {step} '{name}' failed to start: "
                          f"{type(err).__name__}: {err}",
                          "fix the plugin or its parameters (rewardlab show GRID lists them)"
                          ) from None
    n, m = sspec.size, aspec.size
    kernel = getattr(reward, "kernel", lambda: None)()
    if kernel is not None:
        # The parts its kernel names are the parts ``components`` returns; calling the kernel
        # here would load numba's compiler into the parent, whose workers do the running.
        components = len(kernel.components)
    else:
        try:  # the reward's parts, from one call on zeros (a reward is a pure function)
            zeros_x, zeros_u = np.zeros((1, n)), np.zeros((1, m))
            ev = {e: np.zeros(1) for e in getattr(plant, "event_names", ())}
            components = len(reward.components(zeros_x, zeros_u, zeros_x.copy(), ev))
        except Exception:  # noqa: BLE001 - an estimate: one part per state and action
            components = n + m
    return Probe(n=n, m=m, components=components,
                 events=len(tuple(getattr(plant, "event_names", ()))),
                 learner_bytes=_arrays_bytes(learner), learner=learner)


def check_plugins(cells: Sequence[Any]) -> list[Probe]:
    return [probe(c) for c in cells]


# ------------------------------------------------------------------ memory

def arrays_bytes(cell: Any, p: Probe, batch: int) -> int:
    """The runner's arrays for ``batch`` experiments of ``cell`` (see the module docstring)."""
    T, S = cell.trials, cell.steps
    per_step = p.m + 1 + p.components + p.events + 1   # + the discounted-return temporary
    per_seed = T * (S + 1) * p.n + T * S * per_step + T * (2 + DIAGNOSTICS_GUESS)
    return 8 * batch * per_seed


def learner_bytes(p: Probe, batch: int) -> int:
    own = getattr(p.learner, "memory_bytes", None)
    if callable(own):
        try:
            return int(own(batch))
        except Exception:  # noqa: BLE001 - an optional hint; fall back to the measured size
            pass
    return p.learner_bytes * batch


# bench.run.executor.plan splits a cell's seeds into at most this many chunks; the early check
# (before the seed lists are built, which alone takes minutes for 10**7 experiments) assumes
# it, so that it refuses only what no plan could fit. If the planner may split finer, raise it.
PLAN_MAX_CHUNKS = 8


@dataclass(frozen=True)
class _Batch:
    cell: int
    seeds: range


def check_memory_early(cells: Sequence[Any], probes: Sequence[Probe], experiments: int,
                       limit: tuple[int, str]) -> None:
    """What :func:`check_memory` would refuse for any plan: a job of at least
    ``experiments / PLAN_MAX_CHUNKS`` seeds, alone."""
    batch = -(-experiments // PLAN_MAX_CHUNKS)
    check_memory(cells, probes, [_Batch(i, range(batch)) for i in range(len(cells))], 1, limit)


def check_memory(cells: Sequence[Any], probes: Sequence[Probe], jobs: Sequence[Any],
                 workers: int, limit: tuple[int, str]) -> None:
    """Refuse (exit 2) a plan whose jobs would not fit in ``limit`` (bytes, source)."""
    if not jobs:
        return
    per_job = []
    for j in jobs:
        arrays = arrays_bytes(cells[j.cell], probes[j.cell], len(j.seeds))
        learner = learner_bytes(probes[j.cell], len(j.seeds))
        per_job.append((2 * arrays + learner, arrays, j, learner))
    per_job.sort(key=lambda t: t[0], reverse=True)
    at_once = per_job[:max(1, min(workers, len(per_job)))]
    # the parent holds one job's arrays twice while it receives them (bytes, then arrays),
    # and once more on the way to the Rerun writer process
    parent = 3 * max(t[1] for t in per_job)
    peak = sum(t[0] for t in at_once) + parent
    value, source = limit
    if peak <= value:
        return
    big, arrays, job, learner = per_job[0]
    cell = cells[job.cell]
    what = f"cell {cell.label}" if cell.axes else f"grid {cell.grid}"
    shape = (len(job.seeds), cell.trials, cell.steps + 1, probes[job.cell].n)
    together = (f"; at the peak ({len(at_once)} job(s) at once, and the copies the parent "
                f"receives) about {fmt_bytes(peak)}" if len(at_once) > 1 or peak > big else "")
    raise RewardlabError(
        f"{what}: a job of {len(job.seeds)} experiments x {cell.trials} trials x {cell.steps} "
        f"steps needs about {fmt_bytes(big)} ({fmt_bytes(2 * arrays)} of trajectories, states "
        f"{shape}; {fmt_bytes(learner)} of learner){together}, more than the memory limit "
        f"{fmt_bytes(value)} ({source})",
        "use fewer experiments, trials or steps, or fewer --workers, or raise the limit "
        "(--memory-limit SIZE or REWARDLAB_MEMORY_LIMIT)")
