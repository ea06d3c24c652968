"""Compiled trial loops: an optional capability of plants, rewards and learners.

The runner's Python loop (``bench.runner``) calls the plugins once per step for the whole
batch. A plugin may also describe itself as a compiled kernel; when the plant, the reward and
the learner of a cell all do, and the learner has a compiled trial loop for that plant and
reward, the runner runs each experiment (row) through all its trials in one compiled call
instead: one row's memories stay in cache and no Python runs per step. Rows are independent
(row b reads and writes row b alone), so running them one after the other changes nothing.

The fast path must give the Python loop's arrays bit for bit (states, actions, rewards,
components, diagnostics, diverged trials): the compiled kernels perform the same
floating-point operations in the same order (``tests/harness/test_fused.py`` checks it on
every kernel combination). Every other plugin keeps the Python loop.

The protocol (all optional, duck-typed):

- ``plant.compiled_kernel() -> Kernel | None`` and ``reward.compiled_kernel() -> Kernel |
  None``: what the plugin computes, by kind and numeric parameters. A plugin returns None when
  it cannot promise the same numbers, e.g. a subclass that overrides the method the kernel
  stands for (:func:`unchanged`).
- ``learner.compiled_trials(plant_kernel, reward_kernel) -> Trials | None``: the learner's
  compiled loop for that pair, or None if it has none.

``REWARDLAB_FUSED=0`` in the environment switches the fast path off (the runner's ``fused``
argument overrides it).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numba
import numpy as np

ENV = "REWARDLAB_FUSED"


def row_kernel(fn: Callable) -> Callable:
    """``numba.njit(cache=True)`` for a kernel that allocates nothing and returns no array
    (numba then refuses to compile one that does): it takes its arrays from its caller, which
    holds them for the call, so it is compiled without NRT reference counting (numba's
    ``_nrt=False``). A compiled trial loop calls such kernels many times per step, and numba
    increments and decrements (atomically) the count of every array argument at every call it
    cannot prove redundant, a large share of a step of the LLR learners and of the navigation
    loop (``perf``; docs/performance.md; the shares are in the speed issue's notes). Same
    operations otherwise, so the same bits."""
    return numba.njit(cache=True, _nrt=False)(fn)


@dataclass(frozen=True, eq=False)
class Kernel:
    """A plant's or reward's compiled counterpart: ``kind`` names the computation (e.g.
    ``"arm"``, ``"setpoint"``), ``params`` are its numbers, ``flags`` its integer switches.
    ``components`` (rewards) are the names of the reward's components, in the order its
    ``components()`` returns them; ``events`` (plants) the names of the plant's events."""

    kind: str
    params: np.ndarray
    flags: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    components: tuple[str, ...] = ()
    events: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Outputs:
    """The runner's arrays that a compiled loop fills (rows are written, never reduced).

    ``x0 (B, R, n)`` are the start states: one per trial (R = T, episodic) or one (R = 1,
    ``continuing``: each trial starts where the last one ended); ``explore (T,)`` says which trials explore (False: the greedy final trial).
    ``components (C, B, T, S)`` and ``diagnostics (D, B, T)`` stack the named arrays in the
    order of the loop's ``component_names`` / ``diagnostic_names``; ``events (E, B, T, S)``
    those of ``event_names``.
    """

    x0: np.ndarray
    explore: np.ndarray
    continuing: bool
    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    components: np.ndarray
    events: np.ndarray
    diagnostics: np.ndarray
    diverged_trial: np.ndarray


class Trials(Protocol):
    """A learner's compiled trial loop for one plant and reward kernel."""

    component_names: tuple[str, ...]
    diagnostic_names: tuple[str, ...]
    event_names: tuple[str, ...]

    def run(self, out: Outputs, progress: Callable[[int], None] | None) -> None:
        """Run every row through every trial, writing ``out``; ``progress(steps)`` after each
        row."""
        ...


def enabled(fused: bool | None) -> bool:
    """Whether the runner may take the fast path: ``fused`` if given, else the environment."""
    if fused is not None:
        return fused
    return os.environ.get(ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def unchanged(obj: Any, base: type, *names: str) -> bool:
    """True if ``type(obj)`` inherits the methods ``names`` from ``base`` unchanged.

    A subclass that overrides one of them computes something else, so the kernel that
    stands for ``base``'s methods must not be used for it."""
    cls = type(obj)
    return isinstance(obj, base) and all(getattr(cls, n) is getattr(base, n) for n in names)


def find(plant: Any, reward: Any, learner: Any) -> Trials | None:
    """The learner's compiled trial loop for this plant and reward, or None (Python loop)."""
    make = getattr(learner, "compiled_trials", None)
    pk = getattr(plant, "compiled_kernel", None)
    rk = getattr(reward, "compiled_kernel", None)
    if make is None or pk is None or rk is None:
        return None
    plant_kernel, reward_kernel = pk(), rk()
    if plant_kernel is None or reward_kernel is None:
        return None
    return make(plant_kernel, reward_kernel)


def source_digest(*modules: str) -> int:
    """A 60-bit digest of the source files of ``modules`` (dotted names, this project).

    numba's cache (``cache=True``) is invalidated when the file of the compiled function
    changes, but not when a function it calls from another file does. A compiled loop that
    calls kernels of other modules captures this digest in its closure; numba hashes closure
    values into the cache key, so an edit of any of those files compiles the loop afresh
    instead of loading stale code."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in modules:
        path = root / (name.replace(".", "/") + ".py")
        h.update(name.encode())
        h.update(path.read_bytes())
    return int(h.hexdigest()[:15], 16)
