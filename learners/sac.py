"""Standard actor-critic (SAC) with LLR actor and critic (spec ``mlac.md``, "SAC baseline").

Also the machinery MLAC shares: the actor and critic LLRs, Gaussian exploration, the critic's
TD step, the act/update bookkeeping (:class:`ActorCritic`).

One step k of trial j, as the runner drives it (``act`` → plant → reward → ``update``):

- ``act(x_k)``: u_pol = sat(π̂(x_k)); Δu ~ N(0, σ²) on exploring steps (every
  ``explore_every``-th step of a trial, k % explore_every == 0, never in the final greedy
  trial), else 0; u_k = sat(u_pol + Δu) (MLAC step 1). The actor is not changed between the
  end of step k − 1 and this query, so π̂(x_k) here is libacrl's u_pol ← π̂(x_{k+1}) of step
  k − 1, and the query is kept for the actor's update at x_k.
- ``update``: V_prev = V̂(x_k), V_next = V̂(x_{k+1}), δ = r + γ V_next − V_prev; critic
  update(δ, x_k, V_prev); actor update(δ · Δu, x_k, u_k) with Δu the pre-saturation noise, not
  in the final trial.

Exploration noise: row i draws only from ``rngs[i]``, one standard normal per action column
and exploring step, in order (drawn in blocks; a block draw equals the same draws one by one),
so row i's noise does not depend on the batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec, Reward, Transition
from learners.llr import LLR, LLRQueries, LLRQuery, LLRSpec


@dataclass(frozen=True)
class SacConfig:
    """SAC parameters: the actor and critic rows of the spec's parameter table."""

    gamma: float = 0.97
    """Discount factor γ (spec; libacrl ``examples/mlac_llr.cpp``: ``rlcfg->gamma = 0.97``)."""
    sigma: float = 1.0
    """Exploration σ [action units, V] of Δu ~ N(0, σ²) (spec; ``mlac_llr.cpp``: ``esigma = 1``)."""
    explore_every: int = 1
    """Explore on steps k with k % explore_every == 0 (spec: every step, as in the paper;
    ``mlac_llr.cpp`` used ``erate = 3``)."""
    actor_size: int = 2000
    """Actor memory size N (spec table; ``mlac_llr.cpp``: ``actor_size = 2000``)."""
    actor_neighbours: int = 25
    """Actor neighbourhood K (spec table; ``mlac_llr.cpp``: ``actor_neigh = 25``)."""
    actor_alpha: float = 0.05
    """Actor learning rate α (spec table; ``mlac_llr.cpp``: ``actor_alpha = 0.05``)."""
    actor_lambda: float = 0.0
    """Actor trace λ (spec table; ``mlac_llr.cpp``: ``actorcfg_llr->lambda = 0``)."""
    actor_robust: bool = True
    """Actor robust fallback (spec table; ``mlac_llr.cpp``: ``robust = 1``)."""
    actor_score: Literal["distance", "misfit"] = "distance"
    """Actor redundancy score (spec table; ``mlac_llr.cpp``: ``measure = 2``, distance)."""
    critic_size: int = 2000
    """Critic memory size N (spec table; ``mlac_llr.cpp``: ``critic_size = 2000``)."""
    critic_neighbours: int = 15
    """Critic neighbourhood K (spec table; ``mlac_llr.cpp``: ``critic_neigh = 15``)."""
    critic_alpha: float = 0.3
    """Critic learning rate α (spec table; ``mlac_llr.cpp``: ``critic_alpha = .3``)."""
    critic_lambda: float = 0.65
    """Critic trace λ; traces decay by γλ (spec table; ``mlac_llr.cpp``: ``lambda = 0.65``)."""
    critic_robust: bool = True
    """Critic robust fallback (spec table; ``mlac_llr.cpp``: ``robust = 1``)."""
    critic_score: Literal["distance", "misfit"] = "distance"
    """Critic redundancy score (spec table; ``mlac_llr.cpp``: ``measure = 2``, distance)."""
    state_weights: tuple[float, ...] = (1.0, 0.1)
    """Distance weights W on the state (φ, ω) of actor and critic (spec table;
    ``mlac_llr.cpp``: ``weighting`` = diag(1, .1))."""
    wrap_angles: bool = True
    """Actor and critic wrap the plant's angle columns (spec table, wrap φ; ``mlac_llr.cpp``:
    ``wrapping`` = (1, 0))."""
    score_decay: float = 0.95
    """Neighbour score update m_i ← c m_i + (1 − c) s_i (spec, LLR insert step 2;
    ``src/fapprox/acrl_loclinreg.cpp``: ``.95*m + .05*s``)."""

    def __post_init__(self) -> None:
        name = type(self).__name__
        for field in ("actor_size", "actor_neighbours", "critic_size", "critic_neighbours",
                      "explore_every"):
            if getattr(self, field) < 1:
                raise ConfigError(f"{name}: {field} must be >= 1, got {getattr(self, field)}",
                                  f"set {field} to 1 or more")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"{name}: gamma must be in [0, 1], got {self.gamma}",
                              "use a discount factor in [0, 1]")
        if self.sigma < 0:
            raise ConfigError(f"{name}: sigma must be >= 0, got {self.sigma}",
                              "use a non-negative exploration sigma")
        for field in ("actor_lambda", "critic_lambda"):
            if not 0.0 <= getattr(self, field) <= 1.0:
                raise ConfigError(f"{name}: {field} must be in [0, 1], got "
                                  f"{getattr(self, field)}", "use a trace lambda in [0, 1]")
        if not 0.0 <= self.score_decay <= 1.0:
            raise ConfigError(f"{name}: score_decay must be in [0, 1], got {self.score_decay}",
                              "use a value in [0, 1]")
        if any(w < 0 for w in self.state_weights):
            raise ConfigError(f"{name}: state_weights must be >= 0", "use non-negative weights")


class GaussianStream:
    """Standard normal draws of width ``width`` per row; row i draws from ``rngs[i]`` only.

    ``draw()`` returns the next (B, width) block row: row i's k-th draw is normals
    k·width … k·width + width − 1 of ``rngs[i]``, whatever B is (blocks of ``block`` draws
    are taken at once; a block draw equals the same draws one at a time).
    """

    def __init__(self, rngs: Sequence[np.random.Generator], width: int, block: int = 128):
        self._rngs = list(rngs)
        self._block = block
        self._width = width
        self._buf = np.empty((len(self._rngs), block, width))
        self._pos = block

    def draw(self) -> np.ndarray:
        if self._pos == self._block:
            for i, rng in enumerate(self._rngs):
                self._buf[i] = rng.standard_normal((self._block, self._width))
            self._pos = 0
        z = self._buf[:, self._pos, :].copy()
        self._pos += 1
        return z

    def take(self, count: int) -> np.ndarray:
        """The next ``count`` draws at once, (B, count, width): ``out[:, k]`` is what the k-th
        of ``count`` calls of :meth:`draw` would return (same blocks, same buffer position)."""
        out = np.empty((len(self._rngs), count, self._width))
        done = 0
        while done < count:
            if self._pos == self._block:
                for i, rng in enumerate(self._rngs):
                    self._buf[i] = rng.standard_normal((self._block, self._width))
                self._pos = 0
            n = min(self._block - self._pos, count - done)
            out[:, done:done + n] = self._buf[:, self._pos:self._pos + n]
            self._pos += n
            done += n
        return out


def row_norm(e: np.ndarray) -> np.ndarray:
    """‖e_b‖₂ of every row of e (B, n), column by column (elementwise only: batch-invariant)."""
    s = e[:, 0] * e[:, 0]
    for j in range(1, e.shape[1]):
        s = s + e[:, j] * e[:, j]
    return np.sqrt(s)


class ActorCritic:
    """What SAC and MLAC share: actor and critic LLRs, exploration, the critic's TD step."""

    Config: ClassVar[type] = SacConfig
    VERSION: ClassVar[str] = "2"  # 2: LLR fits by the centred normal equations
    _fused_base: ClassVar[type | None] = None
    """The class whose ``act``/``update`` the compiled loop mirrors (Sac, Mlac); a subclass
    that overrides one of them gets the Python loop."""

    def __init__(self, config: Any, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Reward) -> None:
        c = config
        self.config = c
        self.state_spec = state_spec
        self.action_spec = action_spec
        self.reward = reward
        self.batch = B = len(rngs)
        self.n = n = state_spec.size
        self.m = m = action_spec.size
        if len(c.state_weights) != n:
            raise ConfigError(f"{type(self).__name__}: state_weights has "
                              f"{len(c.state_weights)} entries, the plant has {n} states",
                              f"give {n} weights")
        self._wrap = tuple(state_spec.wrap) if c.wrap_angles else ()
        self._low = action_spec.low_array
        self._high = action_spec.high_array
        self.actor = LLR(LLRSpec(
            in_dim=n, out_dim=m, capacity=c.actor_size, neighbours=c.actor_neighbours,
            weights=tuple(c.state_weights), wrap=self._wrap, robust=c.actor_robust,
            score=c.actor_score, low=tuple(action_spec.low), high=tuple(action_spec.high),
            alpha=c.actor_alpha, trace_decay=c.gamma * c.actor_lambda,
            score_decay=c.score_decay), B)
        self.critic = LLR(LLRSpec(
            in_dim=n, out_dim=1, capacity=c.critic_size, neighbours=c.critic_neighbours,
            weights=tuple(c.state_weights), wrap=self._wrap, robust=c.critic_robust,
            score=c.critic_score, alpha=c.critic_alpha, trace_decay=c.gamma * c.critic_lambda,
            score_decay=c.score_decay), B)
        self._noise = GaussianStream(rngs, m)
        self._init_rngs = list(init_rngs)  # unused: memories start empty (spec)
        self._actor_q = LLRQuery(B, n, m, c.actor_neighbours)
        self._critic_q = LLRQueries(self._critic_points, B, n, 1, c.critic_neighbours)
        self._active = np.ones(B, dtype=bool)
        self._step = 0
        self._x_act: np.ndarray | None = None
        self._u_pol = np.zeros((B, m))
        self._du = np.zeros((B, m))

    # -- Learner protocol -------------------------------------------------------------------

    def reset_trial(self, trial: int, explore: bool) -> None:
        """Traces reset at the start of every trial (spec); memories persist."""
        for llr in self._approximators():
            llr.reset_traces(self._active)
        self._step = 0
        self._x_act = None

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        """u_k = sat(sat(π̂(x_k)) + Δu) (MLAC step 1); keeps u_pol, Δu and the actor query."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        q = self.actor.query(x, out=self._actor_q)
        self._u_pol = np.clip(q.output, self._low, self._high)
        if explore and self._step % self.config.explore_every == 0:
            self._du = self.config.sigma * self._noise.draw()
        else:
            self._du = np.zeros((self.batch, self.m))
        self._x_act = x.copy()
        self._step += 1
        return np.clip(self._u_pol + self._du, self._low, self._high)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def diagnostic_names(self) -> tuple[str, ...]:
        """The keys of ``update``'s diagnostics, in order."""
        return ("td_error", "value")

    # -- compiled trial loop (bench.kernels) --------------------------------------------------

    def compiled_trials(self, plant_kernel: Any, reward_kernel: Any) -> Any:
        """The compiled trial loop (:mod:`learners.fused`) for the arm and a set-point reward,
        or None: another plant or reward, or a subclass that changes what is computed."""
        from bench import kernels
        base = type(self)._fused_base
        if base is None or not kernels.unchanged(
                self, base, "act", "update", "reset_trial", "_begin", "_critic_step",
                "diagnostic_names", "_approximators"):
            return None
        if (plant_kernel.kind != "arm" or reward_kernel.kind != "setpoint"
                or self.n != 2 or self.m != 1):
            return None
        from learners.fused import ArmActorCriticTrials
        return ArmActorCriticTrials(self, plant_kernel, reward_kernel)

    # -- shared steps -----------------------------------------------------------------------

    _critic_points = 2
    """How many points the critic is queried at per step, in one pass (x_k, x_{k+1})."""

    def _approximators(self) -> list[LLR]:
        return [self.actor, self.critic]

    def _begin(self, tr: Transition) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                               np.ndarray]:
        """(x, u, r, x_next, active) as contiguous float arrays; re-derives u_pol and Δu if the
        transition does not start where the last ``act`` was (Δu = u − u_pol then)."""
        x = np.ascontiguousarray(tr.x, dtype=np.float64)
        u = np.ascontiguousarray(tr.u, dtype=np.float64)
        xn = np.ascontiguousarray(tr.x_next, dtype=np.float64)
        r = np.asarray(tr.reward, dtype=np.float64)
        active = np.ascontiguousarray(tr.active, dtype=np.bool_)
        self._active = active.copy()
        if self._x_act is None or not np.array_equal(self._x_act, x, equal_nan=True):
            q = self.actor.query(x, out=self._actor_q)
            self._u_pol = np.clip(q.output, self._low, self._high)
            self._du = u - self._u_pol
        self._x_act = None
        return x, u, r, xn, active

    def _critic_step(self, qx: LLRQuery, qn: LLRQuery, x: np.ndarray, r: np.ndarray,
                     active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MLAC step 9 given the critic's queries at x_k and x_{k+1}: δ = r + γ V̂(x_{k+1}) −
        V̂(x_k); critic update(δ, x_k, V̂(x_k)). Returns (δ, V̂(x_k))."""
        v_prev = qx.output.copy()
        delta = r + self.config.gamma * qn.output[:, 0] - v_prev[:, 0]
        self.critic.update(delta[:, None], x, v_prev, active, query=qx)
        return delta, v_prev[:, 0]


class Sac(ActorCritic):
    """Standard actor-critic with LLR actor and critic (spec "SAC baseline")."""

    Config = SacConfig
    VERSION = "2"  # 2: LLR fits by the centred normal equations (llr._fit_beta)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        """Critic TD update, then actor update(δ · Δu, x_k, u_k) unless in the final trial."""
        x, u, r, xn, active = self._begin(transition)
        qx, qn = self.critic.query_many([x, xn], self._critic_q)
        delta, v_prev = self._critic_step(qx, qn, x, r, active)
        if transition.explore:
            self.actor.update(delta[:, None] * self._du, x, u, active, query=self._actor_q)
        return {"td_error": delta, "value": v_prev}


Sac._fused_base = Sac
