"""``oracle``: a near-optimal policy of the discounted problem, by value iteration on a grid.

What does a reward imply under optimal control, whatever learner is used? The oracle answers it
for any low-dimensional plant with a bounded action: it solves the Bellman equation of Eq. (1),

    V(x) = max_u [ ρ(x, u, f(x, u)) + γ V(f(x, u)) ],        γ = 0.97,

with the plant's own ``step`` as f and the reward plugin as ρ (so Eq. (3), (10) or (11), and the
reward's timing, x_{k+1} or x_k, exactly as a run uses them), and then acts greedily from the
first step: no learning trial, no exploration, no random numbers.

Acting: an ℓ-step lookahead with the exact model (``lookahead`` = ℓ; Bertsekas, *Dynamic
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

The value function comes from :mod:`learners.oracle_solver` (the grid, modified policy
iteration) and is cached by :mod:`learners.oracle_cache`.

Plants with events or observations (``step_events``, ``observe``) are refused: the oracle plans
on the state with ``step`` alone, and a reward of events would need the events of every node.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench import config as bconfig
from bench.errors import ConfigError, RewardlabError
from bench.types import ArraySpec, Transition
from learners import oracle_cache, oracle_solver
from learners.oracle_solver import Solution, _solve, action_set, state_grid

VERSION = "1"
CHUNK_ROWS = 1 << 22
"""Rows per ``plant.step`` call when building the transitions (4 Mi rows, ~0.3 GB of arrays)."""
MAX_TRANSITIONS = 30_000_000
"""Nodes × actions above this need more than ~1 GB for the transition tables: refused."""
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
SOLVER_FIELDS = ("gamma", "points", "extent", "actions", "tolerance", "evaluation_sweeps",
                 "max_sweeps")
"""The config fields that the value function depends on (the cache key's part of the config)."""


@dataclass(frozen=True)
class OracleConfig:
    """Resolution and solver settings. The defaults are the resolution chosen from the
    convergence table (``python -m bench.papers.engel2014.oracle_study --convergence``; see
    docs/oracle.md)."""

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
                              "run it through bench.run.runner, which passes plant= to learners "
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
        self.grid = state_grid(config, state_spec)
        self.actions = action_set(config.actions, action_spec)
        self.search_set = action_set(config.search_actions, action_spec)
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
        spec = {name: oracle_cache.plain(dataclasses.asdict(getattr(self._plant, name)))
                for name in ("state_spec", "action_spec")}
        # Only the fields that change V: the act-time search (lookahead, search_actions,
        # refine) reuses the same solution.
        solver = {k: v for k, v in bconfig.to_dict(self.config).items() if k in SOLVER_FIELDS}
        doc = {"oracle": {"version": VERSION, "config": oracle_cache.plain(solver),
                          "source": oracle_cache.source_digest(oracle_solver,
                                                               sys.modules[__name__])},
               "plant": {**oracle_cache.describe(self._plant), **spec,
                         "dt": oracle_cache.plain(self._plant.dt)},
               "reward": oracle_cache.describe(self._reward), "probe": probe}
        return hashlib.sha256(bconfig.canonical_json(doc).encode("ascii")).hexdigest()

    def _solution(self) -> Solution:
        key = self._key()
        sol = oracle_cache.recall(key)
        if sol is not None:
            return sol
        folder = oracle_cache.cache_folder()
        if folder is not None:
            path = folder / f"{key}.npz"
            sol = oracle_cache.load(path, key, self.grid, self.actions)
            if sol is None:
                with oracle_cache.lock(folder / f"{key}.lock"):
                    # another process may have finished it
                    sol = oracle_cache.load(path, key, self.grid, self.actions)
                    if sol is None:
                        sol = self._compute(key)
                        oracle_cache.store(path, sol, self.config)
        else:
            sol = self._compute(key)
        return oracle_cache.remember(sol)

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


