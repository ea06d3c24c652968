"""The compiled trial loop: the runner's loop for one row, composed from the plugins' kernels.

When the plant, the reward and the learner of a cell all describe themselves by row kernels
(:mod:`bench.kernels`), the runner runs each experiment (row) through all its trials in one
compiled call instead of one Python step for the whole batch: one row's memories stay in cache
and no Python runs per step. The loop is the runner's (:func:`bench.run.runner.run`): per step the
learner's ``act``, the runner's clip to the action bounds, the plant's ``step`` (with its
events), the reward's ``row``, the plant's ``observe`` and the learner's ``update``, then the
runner's divergence check, storage and diagnostic means, in the Python loop's order. It knows
no plugin: the kernels arrive as first-class functions, so the results are those of the
plugins' own code, bit for bit the Python loop's (``tests/harness/test_fused.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from bench import kernels
from bench.types import clip_kernel


class Schedule(NamedTuple):
    """What the loop runs: ``x0 (B, R, n)`` the start state of every trial (R = T) or of the run
    (R = 1, ``continuing``), ``explore (T,)`` per trial, the action bounds, and the sizes of
    the plant's observation and the reward's parts."""

    x0: np.ndarray
    explore: np.ndarray
    continuing: bool
    low: np.ndarray
    high: np.ndarray
    observation_size: int
    parts: int


class Trajectories(NamedTuple):
    """The runner's arrays the loop writes, batch first: ``states (B, T, S+1, n)``,
    ``actions (B, T, S, m)``, ``rewards (B, T, S)``, ``components (C, B, T, S)``,
    ``events (E, B, T, S)`` and ``diagnostics (D, B, T)`` stacked in the kernels' order, and
    ``diverged (B,)``: the trial where a row diverged, or −1."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    components: np.ndarray
    events: np.ndarray
    diagnostics: np.ndarray
    diverged: np.ndarray


class Scratch(NamedTuple):
    """One row's working values: x, x', u, the events, the reward's parts, the observations
    of x and x', a step's diagnostics and their sums over the trial."""

    x: np.ndarray
    x_next: np.ndarray
    u: np.ndarray
    events: np.ndarray
    parts: np.ndarray
    obs: np.ndarray
    obs_next: np.ndarray
    diag: np.ndarray
    diag_sum: np.ndarray


@kernels.row_kernel
def _trial_row(ps, rs, ls, b, sched, out, w):  # pragma: no cover - jit
    """Row b through all trials (module docstring): ``sched`` a :class:`Schedule`, ``out``
    the :class:`Trajectories` it writes, ``w`` the row's :class:`Scratch`. The kernels it
    calls (the plant's ``step`` and ``observe``, the reward's ``reward``, the learner's
    ``reset``, ``act`` and ``update``) are bound by :func:`bench.kernels.compose`."""
    states, actions, rewards = out.states[b], out.actions[b], out.rewards[b]
    comps, events, diag = out.components, out.events, out.diagnostics
    x, xn, u, ev, parts, obs, obsn, dval, acc = w
    x0, low, high, continuing = sched.x0[b], sched.low, sched.high, sched.continuing
    T = states.shape[0]
    S = states.shape[1] - 1
    n = states.shape[2]
    m = actions.shape[2]
    C = comps.shape[0]
    E = events.shape[0]
    D = diag.shape[0]
    for t in range(T):
        expl = sched.explore[t]
        if t == 0 or not continuing:
            r0 = 0 if continuing else t
            for i in range(n):
                x[i] = x0[r0, i]
        for i in range(n):
            states[t, 0, i] = x[i]
        reset(ls, b, t, expl)  # noqa: F821 - bound by compose
        observe(ps, b, x, obs)  # noqa: F821
        for i in range(D):
            acc[i] = 0.0
        for k in range(S):
            act(ls, b, obs, expl, u)  # noqa: F821
            for j in range(m):
                u[j] = clip_kernel(u[j], low[j], high[j])
            step(ps, b, x, u, xn, ev)  # noqa: F821
            r = reward(rs, b, x, u, xn, ev, parts)  # noqa: F821
            observe(ps, b, xn, obsn)  # noqa: F821
            update(ls, b, obs, u, r, obsn, ev, expl, dval)  # noqa: F821
            ok = np.isfinite(r)
            for i in range(n):
                ok &= np.isfinite(xn[i])
            for j in range(m):
                ok &= np.isfinite(u[j])
            for i in range(D):
                ok &= np.isfinite(dval[i])
            if not ok:
                # The trial's earlier samples of a diverged row are not a full trial.
                out.diverged[b] = t
                states[t] = np.nan
                actions[t] = np.nan
                rewards[t] = np.nan
                comps[:, b, t] = np.nan
                events[:, b, t] = np.nan
                return
            for i in range(n):
                states[t, k + 1, i] = xn[i]
            for j in range(m):
                actions[t, k, j] = u[j]
            rewards[t, k] = r
            for i in range(C):
                comps[i, b, t, k] = parts[i]
            for i in range(E):
                events[i, b, t, k] = ev[i]
            for i in range(D):
                acc[i] += dval[i]
            for i in range(n):
                x[i] = xn[i]
            for i in range(sched.observation_size):
                obs[i] = obsn[i]
        for i in range(D):
            diag[i, b, t] = acc[i] / S


@kernels.row_kernel
def _copy_observation(state, b, x, obs):  # pragma: no cover - jit
    """The observation of a plant without one: its state."""
    for i in range(x.shape[0]):
        obs[i] = x[i]


def schedule(plant: kernels.PlantKernel, reward: kernels.RewardKernel, x0: np.ndarray,
             explore: np.ndarray, continuing: bool, low: np.ndarray, high: np.ndarray,
             state_size: int) -> Schedule:
    """The :class:`Schedule` of a run, its arrays contiguous as the compiled loop is typed."""
    return Schedule(
        np.ascontiguousarray(x0, dtype=np.float64), np.ascontiguousarray(explore, dtype=np.bool_),
        bool(continuing), np.ascontiguousarray(low, dtype=np.float64),
        np.ascontiguousarray(high, dtype=np.float64),
        plant.observation_size if plant.observe is not None else state_size,
        max(reward.parts, 1))


def run(plant: kernels.PlantKernel, reward: kernels.RewardKernel,
        learner: kernels.LearnerKernel, sched: Schedule, out: Trajectories,
        progress: Callable[[int], None] | None = None) -> None:
    """Every row through every trial: ``out`` is written in place; ``progress(steps)`` after
    each row."""
    B, T, S = out.rewards.shape
    learner = learner.for_run(T, S, sched.explore)
    observe = plant.observe if plant.observe is not None else _copy_observation
    loop = kernels.compose(_trial_row, step=plant.step, observe=observe, reward=reward.row,
                           reset=learner.reset, act=learner.act, update=learner.update)
    n, m = out.states.shape[3], out.actions.shape[3]
    D, k = out.diagnostics.shape[0], sched.observation_size
    work = Scratch(np.empty(n), np.empty(n), np.empty(m), np.zeros(out.events.shape[0]),
                   np.zeros(sched.parts), np.empty(k), np.empty(k), np.zeros(D), np.zeros(D))
    entry = None
    for b in range(B):
        args = (plant.state, reward.state, learner.state, b, sched, out, work)
        if entry is None:
            entry = kernels.entry(loop, (plant.state_type, reward.state_type,
                                         learner.state_type,
                                         *(kernels.typeof(a) for a in args[3:])))
        kernels.guarded(entry, *args)
        if progress is not None:
            progress(T * S)
