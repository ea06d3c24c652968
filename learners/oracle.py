"""``oracle``: a near-optimal policy of the discounted problem, by value iteration on a grid.

What does a reward imply under optimal control, whatever learner is used? The oracle answers it
for any low-dimensional plant with a bounded action: it solves the Bellman equation of Eq. (1),

    V(x) = max_u [ ρ(x, u, f(x, u)) + γ V(f(x, u)) ],        γ = 0.97,

with the plant's own ``step`` as f and the reward plugin as ρ (so Eq. (3), (10) or (11), and the
reward's timing, x_{k+1} or x_k, exactly as a run uses them), and then acts greedily from the
first step: no learning trial, no exploration, no random numbers.

Method (a semi-Lagrangian scheme):

- Grid: ``points[d]`` nodes per state dimension. A wrapping dimension (an angle, the arm's φ)
  is periodic: N nodes −π + 2πi/N, so −π and π are one node. A dimension with finite bounds
  in the plant's spec uses them; an unbounded one (the arm's ω) covers [−extent, extent].
  Outside that range V is taken at the nearest edge (constant extrapolation); the reward of the
  transition itself is always exact. Choose ``extent`` so that the greedy trajectories stay well
  inside: ``python -m learners.oracle --convergence`` prints the peak |ω| of each trial.
- Actions: ``actions`` evenly spaced values per action dimension over the plant's bounds, both
  bounds included (bang-bang is available); a product grid for several action dimensions.
- Transitions: x' = f(x_i, u_a) and r = ρ(x_i, u_a, x') for every node × action in one batched
  ``plant.step`` call and one reward call (rows in chunks of ``CHUNK_ROWS`` when the grid is
  larger, to bound memory; rows are independent, so chunking changes no bit).
- V at x' by multilinear interpolation of the node values (periodic in wrapping dimensions).
  The weights are non-negative and sum to one, so the discretised problem is itself a finite
  MDP (nodes, actions, transition probabilities = the weights) whose Bellman operator is a
  γ-contraction: value iteration converges to its fixed point from any start.
- Solver: modified policy iteration (Puterman 1994, Sec. 6.5): a full sweep over all actions
  (the Bellman operator T), then ``evaluation_sweeps`` cheap sweeps with the greedy actions held;
  ``evaluation_sweeps = 0`` is plain value iteration. V starts at min r / (1 − γ) (below V*, so
  T V₀ ≥ V₀ and the iterates increase monotonically to V*). It stops when a full sweep changes V
  by less than ``tolerance`` in the sup norm, which bounds the error of V against the
  discretised problem's V* by γ · tolerance / (1 − γ).
- Acting: an ℓ-step lookahead with the exact model (``lookahead`` = ℓ; Bertsekas, *Dynamic
  Programming and Optimal Control*, Vol. I, Sec. 6.3): Q₁(x, u) = ρ(x, u, x') + γ V(x') and
  Q_ℓ(x, u) = ρ(x, u, x') + γ max_u' Q_{ℓ−1}(x', u'), x' = f(x, u); the action is the argmax of
  Q_ℓ(x, ·). Every max is a search over ``search_actions`` discrete actions followed (one action
  dimension) by a golden-section search of ``refine`` iterations on [u* − Δu, u* + Δu] around the
  best one, kept only where it scores higher. Lookahead rather than an interpolated policy: the
  greedy action is a discontinuous function of x (bang-bang switching), which interpolation
  smears, while V is continuous. Two steps rather than one: near the target, where the arm
  moves less than a cell per sample, the interpolated V is too flat to pull a state at rest
  between nodes onto the target (a one-step greedy policy stops there, an error of a fraction
  of a cell); a two-step search sees the exact cost of "start, then stop on the target".

The value function is computed once per configuration: an in-process cache and an on-disk cache
``$XDG_CACHE_HOME/rewardlab/oracle/<sha256>.npz`` (``~/.cache`` without XDG_CACHE_HOME;
``REWARDLAB_ORACLE_CACHE=<folder>`` moves it, ``=off`` disables it), written atomically, with a
lock so that the worker processes of a grid compute each cell's V once. The key is the sha256
of the oracle's VERSION and solver config (``SOLVER_FIELDS``: the act-time search does not change
V), this module's source, the plant's and the reward's classes, VERSIONs, configs and specs, and
a probe: the bits of ``plant.step`` and the reward on a fixed sample of the grid's transitions,
so a change of their numbers without a VERSION bump also misses the cache. Nothing else
invalidates it; delete the folder to reclaim the space.

Convergence criterion, fixed before any result was seen: between the two finest resolutions of
``python -m learners.oracle --convergence`` the steady-state error (Table 3's measure) changes by
less than 0.01 rad and the undiscounted and discounted returns by less than 1 %. Why: 0.01 rad is
under a quarter of the smallest Table 3 value (0.0452, absolute) and a fourteenth of the
quadratic one (0.1416), so a change below it cannot move the oracle across the paper's numbers;
1 % of the return is well below the differences between policies that the report compares. The
command prints two tables per reward, each judged by this criterion: the grid levels (nodes and
VI actions doubling, the act-time search at its defaults) and the act-time searches (lookahead,
search actions, refinement) at the default grid.

Plants with events or observations (``step_events``, ``observe``) are refused: the oracle plans
on the state with ``step`` alone, and a reward of events would need the events of every node.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from bench import atomic
from bench import config as bconfig
from bench.errors import ConfigError, RewardlabError
from bench.types import ArraySpec, Transition

VERSION = "1"
CHUNK_ROWS = 1 << 22
"""Rows per ``plant.step`` call when building the transitions (4 Mi rows, ~0.3 GB of arrays)."""
MAX_TRANSITIONS = 30_000_000
"""Nodes × actions above this need more than ~1 GB for the transition tables: refused."""
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
SOLVER_FIELDS = ("gamma", "points", "extent", "actions", "tolerance", "evaluation_sweeps",
                 "max_sweeps")
"""The config fields that the value function depends on (the cache key's part of the config)."""
CACHE_ENV = "REWARDLAB_ORACLE_CACHE"
_MEMO_SIZE = 8


@dataclass(frozen=True)
class OracleConfig:
    """Resolution and solver settings. The defaults are the resolution chosen from the
    convergence table (``python -m learners.oracle --convergence``; see docs/oracle.md)."""

    gamma: float = 0.97
    """Discount factor γ of Eq. (1): 0.97, the learner's γ (``docs/design.md``, "Parameters",
    from the author's code). The grid's ``discount`` only weights the stored discounted return."""
    points: tuple[int, ...] = (256, 257)
    """Grid nodes per state dimension (one value for all, or one per dimension). Arm: φ, ω.
    Odd counts over a symmetric range put a node at 0; a multiple of 4 for φ puts one at π/2."""
    extent: tuple[float, ...] = (30.0,)
    """Half-width of the grid over each unbounded, non-wrapping state dimension, in their order
    (one value for all). Arm: ω ∈ [−30, 30] rad/s, above the peak |ω| of the greedy trials."""
    actions: int = 41
    """Discrete actions per action dimension, evenly spaced over the plant's bounds, both
    included (arm: 0.5 V apart over [−10, 10] V)."""
    lookahead: int = 2
    """Depth ℓ of the act-time search (1 = the one-step greedy policy). Its cost per experiment
    and step is (search_actions + refine)^ℓ plant steps: 1 to 3."""
    search_actions: int = 81
    """Discrete actions per action dimension at every level of the act-time search, evenly
    spaced over the bounds (arm: 0.25 V apart)."""
    refine: int = 16
    """Golden-section iterations refining each level's best discrete action (one action
    dimension only; 0 = the discrete actions only): the bracket 2 Δu shrinks by 0.618¹⁶ ≈ 5e-4."""
    tolerance: float = 1e-8
    """Stop when a full sweep changes V by less than this (sup norm); V is then within
    γ · tolerance / (1 − γ) of the discretised problem's fixed point."""
    evaluation_sweeps: int = 20
    """Policy-evaluation sweeps after each full sweep (modified policy iteration; 0 = plain VI).
    They change the speed, not the fixed point."""
    max_sweeps: int = 20000
    """Full sweeps before giving up (γ = 0.97 needs a few hundred at most)."""

    def __post_init__(self) -> None:
        def bad(problem: str, fix: str) -> None:
            raise ConfigError(f"learner oracle: {problem}", fix)

        if not (math.isfinite(self.gamma) and 0.0 < self.gamma < 1.0):
            bad(f"gamma must be in (0, 1), got {self.gamma}", "set gamma = 0.97")
        if not self.points or any(p < 2 for p in self.points):
            bad(f"points must be >= 2 per dimension, got {list(self.points)}",
                "e.g. points = [256, 257]")
        if not self.extent or any(not (math.isfinite(e) and e > 0) for e in self.extent):
            bad(f"extent must be finite and > 0, got {list(self.extent)}",
                "e.g. extent = [30.0] (rad/s for the arm's omega)")
        if self.actions < 2:
            bad(f"actions must be >= 2 (both bounds), got {self.actions}", "e.g. actions = 41")
        if not 1 <= self.lookahead <= 3:
            bad(f"lookahead must be 1, 2 or 3, got {self.lookahead}", "e.g. lookahead = 2")
        if self.search_actions < 2:
            bad(f"search_actions must be >= 2 (both bounds), got {self.search_actions}",
                "e.g. search_actions = 81")
        if self.refine < 0:
            bad(f"refine must be >= 0, got {self.refine}", "0 turns the refinement off")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            bad(f"tolerance must be finite and > 0, got {self.tolerance}",
                "e.g. tolerance = 1e-8")
        if self.evaluation_sweeps < 0:
            bad(f"evaluation_sweeps must be >= 0, got {self.evaluation_sweeps}",
                "0 is plain value iteration")
        if self.max_sweeps < 1:
            bad(f"max_sweeps must be >= 1, got {self.max_sweeps}", "e.g. max_sweeps = 20000")


# --- the grid and multilinear interpolation --------------------------------------------------

@dataclass(frozen=True)
class StateGrid:
    """Nodes ``lo + i h`` (i = 0 … N − 1) per dimension; periodic where ``wrap``.

    V is held on an extended grid with one ghost layer at i = N in each periodic dimension (a
    copy of node 0), so that the upper neighbour of every cell is i + 1 in every dimension and
    the interpolation needs no branch."""

    lo: np.ndarray        # (n,)
    h: np.ndarray         # (n,)
    dims: np.ndarray      # (n,) int64 nodes per dimension
    wrap: np.ndarray      # (n,) bool

    @property
    def size(self) -> int:
        return int(np.prod(self.dims))

    @property
    def ext_dims(self) -> np.ndarray:
        return self.dims + self.wrap.astype(np.int64)

    @property
    def ext_strides(self) -> np.ndarray:
        """Row-major strides of the extended grid."""
        e = self.ext_dims
        strides = np.ones(len(e), dtype=np.int64)
        for d in range(len(e) - 2, -1, -1):
            strides[d] = strides[d + 1] * e[d + 1]
        return strides

    def _coords(self, dims: np.ndarray) -> np.ndarray:
        mesh = np.meshgrid(*[np.arange(k) for k in dims], indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)

    def nodes(self) -> np.ndarray:
        """All nodes, (size, n), in row-major order of their indices."""
        return self.lo + self._coords(self.dims) * self.h

    def ext_of_nodes(self) -> np.ndarray:
        """The extended-grid flat index of every node, (size,)."""
        return self._coords(self.dims) @ self.ext_strides

    def ghosts(self) -> tuple[np.ndarray, np.ndarray]:
        """(ghost, source) flat indices in the extended grid: V[ghost] = V[source]."""
        c = self._coords(self.ext_dims)
        is_ghost = (self.wrap & (c == self.dims)).any(axis=1)
        src = np.where(self.wrap & (c == self.dims), 0, c)
        strides = self.ext_strides
        return c[is_ghost] @ strides, src[is_ghost] @ strides

    def extend(self, V: np.ndarray) -> np.ndarray:
        """Node values (size,) on the extended grid, ghosts filled."""
        ext = np.zeros(int(np.prod(self.ext_dims)))
        ext[self.ext_of_nodes()] = V
        dst, src = self.ghosts()
        ext[dst] = ext[src]
        return ext

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower corners (rows,) as extended-grid flat indices (int64) and fractions (rows, n)
        in [0, 1].

        Periodic dimensions wrap (node N − 1's upper neighbour is the ghost of node 0); the
        others clamp to the grid, so V beyond an edge is the edge's value. Elementwise: row i
        of the result depends on row i of x only."""
        pos = (x - self.lo) / self.h
        base = np.zeros(x.shape[0], dtype=np.int64)
        frac = np.empty(x.shape)
        strides = self.ext_strides
        for d in range(x.shape[1]):
            n = int(self.dims[d])
            if self.wrap[d]:
                p = np.mod(pos[:, d], n)
                k = np.floor(p)
                k = np.where(k >= n, 0.0, k)  # np.mod may round up to exactly n
            else:
                p = np.clip(pos[:, d], 0.0, n - 1.0)
                k = np.minimum(np.floor(p), n - 2.0)
            frac[:, d] = np.clip(p - k, 0.0, 1.0)
            base += k.astype(np.int64) * strides[d]
        return base, frac


@numba.njit(cache=True, inline="always")
def _interp_row(V, base, frac, t, strides):  # pragma: no cover - jit
    # Multilinear interpolation in the cell whose lower corner is base[t]: Σ over its 2^n
    # corners of Π_d (f_d or 1 − f_d) · V[corner]. One and two dimensions are written out
    # (the arm's case dominates the run time); they sum in the same order as the general loop.
    n = frac.shape[1]
    b = base[t]
    if n == 1:
        f = frac[t, 0]
        return (1.0 - f) * V[b] + f * V[b + strides[0]]
    if n == 2:
        f0 = frac[t, 0]
        f1 = frac[t, 1]
        s0 = strides[0]
        s1 = strides[1]
        return ((1.0 - f0) * (1.0 - f1) * V[b] + f0 * (1.0 - f1) * V[b + s0]
                + (1.0 - f0) * f1 * V[b + s1] + f0 * f1 * V[b + s0 + s1])
    val = 0.0
    for c in range(1 << n):
        off = 0
        w = 1.0
        for d in range(n):
            if (c >> d) & 1:
                off += strides[d]
                w *= frac[t, d]
            else:
                w *= 1.0 - frac[t, d]
        val += w * V[b + off]
    return val


@numba.njit(cache=True)
def _interp_rows(V, base, frac, strides, out):  # pragma: no cover - jit
    for t in range(base.shape[0]):
        out[t] = _interp_row(V, base, frac, t, strides)


@numba.njit(cache=True)
def _solve(V, ext_of, ghost, source, rew, base, frac, strides, n_actions, gamma, tol,
           eval_sweeps, max_sweeps):  # pragma: no cover - jit
    """Modified policy iteration on the extended-grid values ``V`` (start value, updated in
    place; Jacobi sweeps: every node's new value is computed from the previous sweep's V).

    Returns (full sweeps, evaluation sweeps, last full sweep's sup-norm change)."""
    S = ext_of.shape[0]
    n = frac.shape[1]
    Vn = np.empty(S)
    pol = np.zeros(S, dtype=np.int64)
    # The greedy transitions, gathered into contiguous arrays for the evaluation sweeps (a
    # stride of n_actions through the full tables would miss the cache on every node).
    p_base = np.empty(S, dtype=np.int64)
    p_frac = np.empty((S, n))
    p_rew = np.empty(S)
    full = 0
    evals = 0
    res = np.inf
    while full < max_sweeps:
        res = 0.0
        for s in range(S):
            t0 = s * n_actions
            best = -np.inf
            arg = 0
            for a in range(n_actions):
                q = rew[t0 + a] + gamma * _interp_row(V, base, frac, t0 + a, strides)
                if q > best:  # strict: the lowest action index wins a tie
                    best = q
                    arg = a
            Vn[s] = best
            pol[s] = arg
            d = abs(best - V[ext_of[s]])
            if d > res:
                res = d
        for s in range(S):
            V[ext_of[s]] = Vn[s]
        for g in range(ghost.shape[0]):
            V[ghost[g]] = V[source[g]]
        full += 1
        if res < tol:
            break
        if eval_sweeps > 0:
            for s in range(S):
                t = s * n_actions + pol[s]
                p_base[s] = base[t]
                p_rew[s] = rew[t]
                for d in range(n):
                    p_frac[s, d] = frac[t, d]
        for _ in range(eval_sweeps):
            for s in range(S):
                Vn[s] = p_rew[s] + gamma * _interp_row(V, p_base, p_frac, s, strides)
            for s in range(S):
                V[ext_of[s]] = Vn[s]
            for g in range(ghost.shape[0]):
                V[ghost[g]] = V[source[g]]
            evals += 1
    return full, evals, res


# --- the solution, its key and its caches ----------------------------------------------------

@dataclass
class Solution:
    """The value function on the grid and how it was obtained."""

    key: str
    grid: StateGrid
    actions: np.ndarray  # (A, m)
    V: np.ndarray        # (grid.size,) node values, in the order of grid.nodes()
    info: dict[str, Any]

    def __post_init__(self) -> None:
        self._ext = self.grid.extend(self.V)
        self._strides = self.grid.ext_strides

    def value(self, x: np.ndarray) -> np.ndarray:
        """Interpolated V at states ``x`` (rows, n) → (rows,); row i depends on row i only.
        A non-finite row gives NaN (the kernel does not check indices, so it never sees one)."""
        bad = ~np.isfinite(x).all(axis=1)
        if bad.any():
            x = np.where(bad[:, None], self.grid.lo, x)
        base, frac = self.grid.locate(x)
        out = np.empty(x.shape[0])
        _interp_rows(self._ext, base, frac, self._strides, out)
        out[bad] = np.nan
        return out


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


def _plain(v: Any) -> Any:
    """JSON-able and canonical: tuples as lists, non-finite floats as strings."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else repr(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def _describe(obj: Any) -> dict[str, Any]:
    cls = type(obj)
    conf = getattr(obj, "config", None)
    return {"class": f"{cls.__module__}:{cls.__qualname__}",
            "version": str(getattr(cls, "VERSION", "?")),
            "config": _plain(bconfig.to_dict(conf)) if dataclasses.is_dataclass(conf) else None}


def _source_digest() -> str:
    try:
        return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    except OSError:  # e.g. a zipped install: the VERSION alone then guards the numbers
        return "unavailable"


# --- the learner -----------------------------------------------------------------------------

class Oracle:
    """Greedy ℓ-step lookahead on the value function of Eq. (1) solved on a grid.

    Built by the runner with ``plant=`` (``needs_plant``); acts greedily from the first step,
    learns nothing and draws no random numbers (``rngs`` and ``explore`` are ignored)."""

    Config = OracleConfig
    VERSION = VERSION
    needs_plant = True
    # The contract checker builds the learner several times; a coarse grid keeps it in seconds
    # (the rules it checks, shapes, determinism and batch invariance, do not depend on it).
    TEST_CONFIG = OracleConfig(points=(24, 25), actions=9, search_actions=9, refine=4,
                               tolerance=1e-6)

    def __init__(self, config: OracleConfig, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Any = None, *,
                 plant: Any = None) -> None:
        if plant is None:
            raise ConfigError("learner oracle needs the plant (it plans with plant.step)",
                              "run it through bench.runner, which passes plant= to learners "
                              "with needs_plant = True")
        if reward is None:
            raise ConfigError("learner oracle needs the reward", "pass the reward plugin")
        if hasattr(plant, "step_events") or hasattr(plant, "observe"):
            raise ConfigError(f"learner oracle: plant {type(plant).__name__} has events or "
                              "observations; the oracle plans on the state with step() only",
                              "use a plant without step_events/observe")
        if state_spec != plant.state_spec or action_spec != plant.action_spec:
            raise ConfigError("learner oracle: the specs it was given are not the plant's",
                              "build it from plant.state_spec and plant.action_spec")
        low, high = action_spec.low_array, action_spec.high_array
        if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
            raise ConfigError("learner oracle needs finite action bounds with low < high",
                              "use a plant with a bounded action")
        if config.refine and action_spec.size != 1:
            raise ConfigError(f"learner oracle: refine works for one action dimension, the "
                              f"plant has {action_spec.size}", "set refine = 0")
        self.config = config
        self._plant = plant
        self._reward = reward
        self._gamma = float(config.gamma)
        self._low, self._high = low, high
        self.grid = _state_grid(config, state_spec)
        self.actions = _action_set(config.actions, action_spec)
        self.search_set = _action_set(config.search_actions, action_spec)
        if self.grid.size * len(self.actions) > MAX_TRANSITIONS:
            raise ConfigError(f"learner oracle: {self.grid.size} nodes x {len(self.actions)} "
                              f"actions = {self.grid.size * len(self.actions)} transitions, more "
                              f"than {MAX_TRANSITIONS}", "lower points or actions")
        self.solution = self._solution()

    # The protocol ------------------------------------------------------------------------

    def reset_trial(self, trial: int, explore: bool) -> None:
        pass

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        """The action of the ℓ-step lookahead at every row of x (explore is ignored)."""
        u, _ = self._search(x, self.config.lookahead)
        return np.clip(u, self._low, self._high)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        return {}

    # Values ------------------------------------------------------------------------------

    def value(self, x: np.ndarray) -> np.ndarray:
        """Interpolated V(x), (B,)."""
        return self.solution.value(x)

    def q_values(self, x: np.ndarray, u: np.ndarray, depth: int | None = None) -> np.ndarray:
        """Q_ℓ(x, u) per row, (rows,): ρ(x, u, x') + γ V(x') for ℓ = 1, else
        ρ(x, u, x') + γ max_u' Q_{ℓ−1}(x', u') (ℓ = ``lookahead`` unless given)."""
        depth = self.config.lookahead if depth is None else depth
        x_next = self._plant.step(x, u)
        r = self._reward(x, u, x_next, {})
        if depth <= 1:
            return r + self._gamma * self.solution.value(x_next)
        return r + self._gamma * self._search(x_next, depth - 1)[1]

    def _search(self, x: np.ndarray, depth: int) -> tuple[np.ndarray, np.ndarray]:
        """(argmax_u, max_u) of Q_depth(x, ·) per row: the discrete actions, then the
        golden-section refinement. Every step is per row: a row never sees another."""
        R = x.shape[0]
        acts = self.search_set
        A = len(acts)
        q = self.q_values(np.repeat(x, A, axis=0), np.tile(acts, (R, 1)), depth).reshape(R, A)
        best = np.argmax(q, axis=1)  # the first maximum: deterministic ties
        u, q0 = acts[best].copy(), q[np.arange(R), best]
        if not (self.config.refine and acts.shape[1] == 1):
            return u, q0
        du = (self._high[0] - self._low[0]) / (A - 1)
        a = np.maximum(u[:, 0] - du, self._low[0])
        b = np.minimum(u[:, 0] + du, self._high[0])

        def f(v: np.ndarray) -> np.ndarray:
            return self.q_values(x, v[:, None], depth)

        c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
        qc, qd = f(c), f(d)
        for _ in range(self.config.refine - 1):
            left = qc > qd  # the maximum is in [a, d]
            a, b = np.where(left, a, c), np.where(left, d, b)
            new = np.where(left, b - GOLDEN * (b - a), a + GOLDEN * (b - a))
            qn = f(new)
            c, d, qc, qd = (np.where(left, new, d), np.where(left, c, new),
                            np.where(left, qn, qd), np.where(left, qc, qn))
        pick = np.where(qc > qd, c, d)
        qp = np.maximum(qc, qd)
        better = qp > q0
        return np.where(better[:, None], pick[:, None], u), np.where(better, qp, q0)

    # Solving -----------------------------------------------------------------------------

    def _key(self) -> str:
        # A probe of the plant's and the reward's numbers: a strided sample of nodes × all
        # actions (at most ~4096 rows), hashed bit for bit with the configs.
        nodes = self.grid.nodes()
        sample = nodes[:: max(1, len(nodes) // max(1, 4096 // len(self.actions)))]
        xs = np.repeat(sample, len(self.actions), axis=0)
        us = np.tile(self.actions, (len(sample), 1))
        x1 = self._plant.step(xs, us)
        r = np.asarray(self._reward(xs, us, x1, {}), dtype=np.float64)
        probe = hashlib.sha256(np.ascontiguousarray(x1).tobytes()
                               + np.ascontiguousarray(r).tobytes()).hexdigest()
        spec = {name: _plain(dataclasses.asdict(getattr(self._plant, name)))
                for name in ("state_spec", "action_spec")}
        # Only the fields that change V: the act-time search (lookahead, search_actions,
        # refine) reuses the same solution.
        solver = {k: v for k, v in bconfig.to_dict(self.config).items() if k in SOLVER_FIELDS}
        doc = {"oracle": {"version": VERSION, "config": _plain(solver),
                          "source": _source_digest()},
               "plant": {**_describe(self._plant), **spec, "dt": _plain(self._plant.dt)},
               "reward": _describe(self._reward), "probe": probe}
        return hashlib.sha256(bconfig.canonical_json(doc).encode("ascii")).hexdigest()

    def _solution(self) -> Solution:
        key = self._key()
        if key in _memo:
            _memo.move_to_end(key)
            return _memo[key]
        folder = cache_folder()
        sol = None
        if folder is not None:
            path = folder / f"{key}.npz"
            sol = self._load(path, key)
            if sol is None:
                with _lock(folder / f"{key}.lock"):
                    sol = self._load(path, key)  # another process may have finished it
                    if sol is None:
                        sol = self._compute(key)
                        self._store(path, sol)
        else:
            sol = self._compute(key)
        _memo[key] = sol
        while len(_memo) > _MEMO_SIZE:
            _memo.popitem(last=False)
        return sol

    def _compute(self, key: str) -> Solution:
        t0 = time.perf_counter()
        grid, acts = self.grid, self.actions
        S, A = grid.size, len(acts)
        n = len(grid.dims)
        nodes = grid.nodes()
        base = np.empty(S * A, dtype=np.int64)
        frac = np.empty((S * A, n))
        rew = np.empty(S * A)
        per_chunk = max(1, CHUNK_ROWS // A)
        for s0 in range(0, S, per_chunk):
            s1 = min(S, s0 + per_chunk)
            xs = np.repeat(nodes[s0:s1], A, axis=0)
            us = np.tile(acts, (s1 - s0, 1))
            x1 = self._plant.step(xs, us)
            r = self._reward(xs, us, x1, {})
            if not (np.isfinite(x1).all() and np.isfinite(r).all()):
                raise RewardlabError("learner oracle: the plant or the reward gives non-finite "
                                     "values on the oracle's grid",
                                     "lower extent or check the plant's bounds")
            rows = slice(s0 * A, s1 * A)
            base[rows], frac[rows] = grid.locate(x1)
            rew[rows] = r
            del xs, us, x1, r
        t1 = time.perf_counter()
        gamma = self._gamma
        ext_of = grid.ext_of_nodes()
        ghost, source = grid.ghosts()
        V = grid.extend(np.full(S, rew.min() / (1.0 - gamma)))
        full, evals, res = _solve(V, ext_of, ghost, source, rew, base, frac, grid.ext_strides,
                                  A, gamma, float(self.config.tolerance),
                                  int(self.config.evaluation_sweeps),
                                  int(self.config.max_sweeps))
        t2 = time.perf_counter()
        if not res < self.config.tolerance:
            raise RewardlabError(f"learner oracle: value iteration did not converge in "
                                 f"{full} sweeps (last change {res:.3g})",
                                 "raise max_sweeps or tolerance")
        V = np.ascontiguousarray(V[ext_of])
        info = {"nodes": S, "actions": A, "sweeps": int(full), "evaluation_sweeps": int(evals),
                "residual": float(res), "seconds_transitions": t1 - t0,
                "seconds_solve": t2 - t1, "source": "computed"}
        return Solution(key=key, grid=grid, actions=acts, V=V, info=info)

    def _load(self, path: Path, key: str) -> Solution | None:
        """The stored solution, or None when missing, unreadable or not this key's."""
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                V = np.array(data["V"], dtype=np.float64)
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            return None
        if meta.get("key") != key or V.shape != (self.grid.size,) or not np.isfinite(V).all():
            return None
        info = dict(meta.get("info", {}))
        info["source"] = "disk"
        return Solution(key=key, grid=self.grid, actions=self.actions, V=V, info=info)

    def _store(self, path: Path, sol: Solution) -> None:
        meta = json.dumps({"key": sol.key, "info": sol.info,
                           "config": bconfig.to_dict(self.config)})

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz" to a name
                np.savez(fh, V=sol.V, meta=np.array(meta))

        try:
            atomic.write_with(path, write)
        except OSError as err:  # the cache is an optimisation: the run goes on without it
            warnings.warn(f"learner oracle: cannot write the cache {path}: {err}", stacklevel=2)


def _state_grid(config: OracleConfig, spec: ArraySpec) -> StateGrid:
    n = spec.size
    points = config.points * n if len(config.points) == 1 else config.points
    if len(points) != n:
        raise ConfigError(f"learner oracle: points has {len(config.points)} entries, the plant "
                          f"has {n} state dimensions ({', '.join(spec.names)})",
                          f"give 1 or {n} values")
    low, high = spec.low_array, spec.high_array
    open_dims = [d for d in range(n) if not spec.wrap[d]
                 and not (np.isfinite(low[d]) and np.isfinite(high[d]))]
    extent = config.extent * len(open_dims) if len(config.extent) == 1 else config.extent
    if len(extent) != len(open_dims):
        raise ConfigError(f"learner oracle: extent has {len(config.extent)} entries for "
                          f"{len(open_dims)} unbounded state dimensions "
                          f"({', '.join(spec.names[d] for d in open_dims) or 'none'})",
                          f"give 1 or {len(open_dims)} values")
    lo, h = np.empty(n), np.empty(n)
    for d in range(n):
        N = points[d]
        if spec.wrap[d]:
            if N < 3:
                raise ConfigError(f"learner oracle: a periodic dimension needs >= 3 points, "
                                  f"{spec.names[d]} has {N}", "raise points")
            lo[d], h[d] = -np.pi, 2.0 * np.pi / N
        else:
            if d in open_dims:
                e = extent[open_dims.index(d)]
                a, b = -e, e
            else:
                a, b = low[d], high[d]
            lo[d], h[d] = a, (b - a) / (N - 1)
    return StateGrid(lo=lo, h=h, dims=np.asarray(points, dtype=np.int64),
                     wrap=np.asarray(spec.wrap, dtype=bool))


def _action_set(count: int, spec: ArraySpec) -> np.ndarray:
    """``count`` evenly spaced values per action dimension, bounds included; their product."""
    axes = [np.linspace(lo, hi, count) for lo, hi in zip(spec.low, spec.high)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


@contextlib.contextmanager
def _lock(path: Path) -> Iterator[None]:
    """An exclusive advisory lock (POSIX flock) while a solution is computed; none elsewhere."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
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


# --- the convergence table (python -m learners.oracle --convergence) -------------------------

DEFAULT_LEVELS = ("64x65x11", "128x129x21", "256x257x41", "512x513x81")
"""Grid levels NODESxNODESxACTIONS of the first table: nodes and actions double per level."""
DEFAULT_SEARCHES = ("1x81x16", "2x41x8", "2x81x16", "2x161x24")
"""Act-time searches LOOKAHEADxSEARCH_ACTIONSxREFINE of the second table, coarse to fine."""
SSE_TOLERANCE = 0.01
"""rad: the SSE may change by less than this between the two finest levels (module docstring)."""
RETURN_TOLERANCE = 0.01
"""Relative: the returns may change by less than 1 % between the two finest levels."""


def _parse(text: str, what: str, example: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        values = ()
    if len(values) < 2:
        raise RewardlabError(f"bad {what} '{text}'", f"write e.g. {example}")
    return values


def evaluate(grid_spec: str, reward: str, seen: set[str] | None = None,
             **learner: Any) -> dict[str, Any]:
    """Run the oracle grid's cell for ``reward`` with the learner parameters ``learner``
    through the runner (one experiment: the problem is deterministic); its metrics (Table 3's
    SSE, the trial's returns), the oracle's V(x0) and the solver's statistics. ``solved`` is
    False when the value function came from a cache or is in ``seen`` (keys already solved)."""
    from bench import metrics, runner
    from bench.grid import Grid, build_plugins, resolve

    grid = Grid.load(grid_spec).with_overrides(experiments=1)
    sections = {s: dict(t) for s, t in grid.sections.items()}
    sections["reward"]["name"] = reward
    sections["learner"].update(learner)
    grid = dataclasses.replace(grid, sections=sections, axes=())
    cell = resolve(grid, grid.cells()[0])
    t0 = time.perf_counter()
    traj = runner.run(cell, [0])
    wall = time.perf_counter() - t0
    # The runner's learner solved V (in-process cache): build it again to read its statistics.
    classes, configs = build_plugins(cell.document)
    plant = classes["plant"](configs["plant"])
    rew = classes["reward"](configs["reward"], plant.state_spec, plant.action_spec)
    oracle = classes["learner"](configs["learner"], plant.state_spec, plant.action_spec, [], [],
                                rew, plant=plant)
    info = dict(oracle.solution.info)
    target = float(cell.document["reward"]["config"]["target"][0])
    final = traj.states[:, -1]
    seen = set() if seen is None else seen
    solved = info["source"] == "computed" and oracle.solution.key not in seen
    seen.add(oracle.solution.key)
    return {"sse": float(metrics.steady_state_error(final[:, :, 0], target)[0]),
            "return": float(traj.returns[0, -1]), "discounted": float(traj.discounted[0, -1]),
            "v0": float(oracle.value(final[:, 0])[0]),
            "peak_omega": float(np.abs(final[0, :, 1]).max()),
            "trial_seconds": wall - (info["seconds_transitions"] + info["seconds_solve"]
                                     if solved else 0.0), "solved": solved, **info}


def convergence(grid_spec: str = "engel2014-oracle",
                rewards: Sequence[str] = ("quadratic", "absolute", "sqrt"),
                levels: Sequence[str] = DEFAULT_LEVELS,
                searches: Sequence[str] = DEFAULT_SEARCHES, level_search: str | None = None,
                out: Any = sys.stdout) -> bool:
    """Print, per reward, two Markdown tables: the oracle at each grid level (the act-time
    search at its defaults), and at the default grid with each act-time search; and whether the
    two finest rows of each agree within SSE_TOLERANCE and RETURN_TOLERANCE. ``level_search``
    (LOOKAHEADxSEARCH_ACTIONSxREFINE) replaces the defaults' search in the first table. Every
    solve is fresh (no disk cache), so the times are compute times."""
    grid_levels = [_parse(v, "level", "256x257x41") for v in levels]
    search_levels = [_parse(v, "search", "2x81x16") for v in searches]
    d = OracleConfig()
    fixed = _parse(level_search, "search", "2x81x16") if level_search else (
        d.lookahead, d.search_actions, d.refine)
    if len(grid_levels) < 2 or any(len(v) != 3 for v in (*search_levels, fixed)) or (
            search_levels and len(search_levels) < 2):
        raise RewardlabError("give two or more --levels (NODESx...xACTIONS) and none or two or "
                             "more --searches (LOOKAHEADxSEARCH_ACTIONSxREFINE)",
                             "e.g. --levels 128x129x21 256x257x41 --searches 2x41x8 2x81x16")
    with _no_disk_cache():
        _warm_up()
        return _convergence(grid_spec, rewards, grid_levels, search_levels, fixed, out)


@contextlib.contextmanager
def _no_disk_cache() -> Iterator[None]:
    old = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = "off"
    try:
        yield
    finally:
        if old is None:
            del os.environ[CACHE_ENV]
        else:
            os.environ[CACHE_ENV] = old


def _warm_up() -> None:
    """Compile the kernels (numba) on a tiny problem, so that no table row times the JIT."""
    V = np.zeros(3)
    base = np.zeros(2, dtype=np.int64)
    frac = np.zeros((2, 1))
    strides = np.ones(1, dtype=np.int64)
    _solve(V, np.arange(2), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
           np.zeros(2), base, frac, strides, 1, 0.5, 1.0, 1, 1)
    _interp_rows(V, base, frac, strides, np.empty(2))


def _verdict(rows: list[dict[str, Any]], what: str, out: Any) -> bool:
    a, b = rows[-2], rows[-1]
    d_sse = abs(b["sse"] - a["sse"])
    d_ret = abs(b["return"] - a["return"]) / max(abs(b["return"]), 1e-12)
    d_dis = abs(b["discounted"] - a["discounted"]) / max(abs(b["discounted"]), 1e-12)
    ok = d_sse < SSE_TOLERANCE and d_ret < RETURN_TOLERANCE and d_dis < RETURN_TOLERANCE
    print(f"\nTwo finest {what}: |dSSE| = {d_sse:.4f} rad (limit {SSE_TOLERANCE}), "
          f"|dreturn| = {100 * d_ret:.2f} % and |ddiscounted| = {100 * d_dis:.2f} % "
          f"(limit {100 * RETURN_TOLERANCE:.0f} %): {'converged' if ok else 'NOT converged'}.",
          file=out)
    return ok


def _convergence(grid_spec: str, rewards: Sequence[str], levels: Sequence[tuple[int, ...]],
                 searches: Sequence[tuple[int, ...]], fixed: tuple[int, ...], out: Any) -> bool:
    d = OracleConfig()
    search = dict(zip(("lookahead", "search_actions", "refine"), fixed))
    ok_all = True
    cols = ("| SSE [rad] | return | discounted | V(x0) | peak abs(omega) | full sweeps | "
            "eval sweeps | transitions [s] | solve [s] | trial [s] |")

    def row(label: str, r: dict[str, Any]) -> str:
        times = (f"{r['seconds_transitions']:.1f} | {r['seconds_solve']:.1f}" if r["solved"]
                 else "same V | same V")
        return (f"| {label} | {r['sse']:.2e} | {r['return']:.4f} | {r['discounted']:.4f} | "
                f"{r['v0']:.4f} | {r['peak_omega']:.2f} | {r['sweeps']} | "
                f"{r['evaluation_sweeps']} | {times} | {r['trial_seconds']:.1f} |")

    seen: set[str] = set()

    print(f"Oracle convergence on grid {grid_spec}: one greedy trial of 100 samples from x0; "
          f"SSE = mean |wrap(phi_d - phi)| over its last 25 samples (Table 3); return and "
          f"discounted return (gamma = {d.gamma}) of that trial; V(x0) the oracle's value at x0. "
          f"Times are wall-clock seconds of this process (VI: transitions + solve; trial: the "
          f"100 act-time searches).", file=out)
    for reward in rewards:
        print(f"\n### reward {reward}\n", file=out)
        print(f"Grid levels (act-time search: lookahead {search['lookahead']}, search_actions "
              f"{search['search_actions']}, refine {search['refine']}):\n", file=out)
        print(f"| nodes x actions {cols}", file=out)
        print("|---" * 11 + "|", file=out)
        rows = []
        for *pts, acts in levels:
            clear_memory_cache()
            r = evaluate(grid_spec, reward, seen, points=list(pts), actions=acts, **search)
            rows.append(r)
            print(row(f"{'x'.join(map(str, pts))} x {acts}", r), file=out, flush=True)
        ok_all &= _verdict(rows, "grid levels", out)
        if not searches:
            continue
        print(f"\nAct-time searches at the default grid ({'x'.join(map(str, d.points))} nodes x "
              f"{d.actions} actions):\n", file=out)
        print(f"| lookahead x search_actions x refine {cols}", file=out)
        print("|---" * 11 + "|", file=out)
        rows = []
        clear_memory_cache()
        for depth, acts, refine in searches:
            r = evaluate(grid_spec, reward, seen, lookahead=depth, search_actions=acts,
                         refine=refine)
            rows.append(r)
            print(row(f"{depth} x {acts} x {refine}", r), file=out, flush=True)
        ok_all &= _verdict(rows, "searches", out)
    return ok_all


def summary(results: str | Path, grid: str = "engel2014-oracle", out: Any = sys.stdout) -> None:
    """Per reward, the stored oracle runs' SSE (Table 3's measure, mean over experiments) and
    returns of the final trial, beside the paper's Table 3 value (read from the engel2014
    claims file)."""
    import tomllib

    from bench import metrics, store
    from bench.grid import PAPERS

    claims = tomllib.loads((PAPERS / "engel2014" / "claims.toml").read_text(encoding="utf-8"))
    paper = {c["id"]: c.get("paper") for c in claims["claim"]}
    root = store.grid_dir(Path(results), grid)
    print("| reward | resolution | experiments | SSE [rad] | return | discounted | "
          "paper Table 3 SSE [rad] |", file=out)
    print("|---|---|---|---|---|---|---|", file=out)
    for entry in store.read_index(Path(results), grid):
        folder = root / entry["key"]
        doc = store.read_cell(folder)["document"]
        lc = doc["learner"]["config"]
        traj = store.load_trajectories(folder)
        target = float(doc["reward"]["config"]["target"][0])
        sse = metrics.steady_state_error(traj.states[:, -1, :, 0], target)
        name = doc["reward"]["name"]
        res = (f"{'x'.join(map(str, lc['points']))} x {lc['actions']}, lookahead "
               f"{lc['lookahead']}, {lc['search_actions']} x {lc['refine']}")
        print(f"| {name} | {res} | {len(traj.seeds)} | {sse.mean():.2e} | "
              f"{traj.returns[:, -1].mean():.4f} | {traj.discounted[:, -1].mean():.4f} | "
              f"{paper.get(f'T3-{name}', 'n.a.')} |", file=out)


def main(argv: Sequence[str] | None = None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m learners.oracle",
                                description="The optimal-control oracle's convergence tables "
                                            "and the summary of a stored oracle grid.")
    p.add_argument("--convergence", action="store_true", help="print the convergence tables")
    p.add_argument("--grid", default="engel2014-oracle", help="grid file or built-in name")
    p.add_argument("--rewards", nargs="+", default=["quadratic", "absolute", "sqrt"])
    p.add_argument("--levels", nargs="+", default=list(DEFAULT_LEVELS),
                   help="grid levels NODESxNODESxACTIONS, coarse to fine")
    p.add_argument("--searches", nargs="*", default=list(DEFAULT_SEARCHES),
                   help="act-time searches LOOKAHEADxSEARCH_ACTIONSxREFINE, coarse to fine")
    p.add_argument("--level-search", default=None, metavar="LxAxR",
                   help="the act-time search of the grid-level table (default: the defaults)")
    p.add_argument("--summary", metavar="RESULTS", default=None,
                   help="print the SSE and returns per reward of a stored run of --grid")
    args = p.parse_args(argv)
    try:
        if args.summary:
            from bench.grid import Grid
            summary(args.summary, Grid.load(args.grid).name)
            return 0
        if args.convergence:
            return 0 if convergence(args.grid, args.rewards, args.levels, args.searches,
                                    args.level_search) else 1
    except RewardlabError as err:
        print(f"oracle: {err}", file=sys.stderr)
        return 2
    p.print_help()
    return 0


if __name__ == "__main__":
    # Run the imported module's main, not this copy's: the runner loads the learner through its
    # entry point (learners.oracle), and the in-process cache must be that module's.
    from learners import oracle as _module
    sys.exit(_module.main())
