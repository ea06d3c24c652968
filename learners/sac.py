"""Standard actor-critic (SAC) with LLR actor and critic (the "SAC baseline" of the MLAC design
note, docs/design.md).

Also the machinery MLAC shares: the actor and critic LLRs, Gaussian exploration, the critic's
TD step, the act/update bookkeeping (:class:`ActorCritic`). The math is written once, as row
kernels (``bench.kernels``): ``_act_row`` and ``_sac_update_row`` here, ``_mlac_update_row`` in
:mod:`learners.mlac`; ``act``/``update`` loop the batch's rows through them, and the compiled
trial loop calls the same functions.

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
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec, Reward, Transition, clip_kernel
from learners.llr import (
    LLR,
    LLRSpec,
    Memory,
    Query,
    query_buffers,
    query_into,
    row_scratch,
    update_from,
)
from learners.llr.query import _query_row, _query_row_spare, _requery_row


@dataclass(frozen=True)
class SacConfig:
    """SAC parameters: the actor and critic rows of the parameter table of ``docs/design.md``
    ("design table" below)."""

    gamma: float = 0.97
    """Discount factor γ (design note; libacrl ``examples/mlac_llr.cpp``:
    ``rlcfg->gamma = 0.97``)."""
    sigma: float = 1.0
    """Exploration σ [action units, V] of Δu ~ N(0, σ²) (design note; ``mlac_llr.cpp``:
    ``esigma = 1``)."""
    explore_every: int = 1
    """Explore on steps k with k % explore_every == 0 (design note: every step, as in the paper;
    ``mlac_llr.cpp`` used ``erate = 3``)."""
    actor_size: int = 2000
    """Actor memory size N (design table; ``mlac_llr.cpp``: ``actor_size = 2000``)."""
    actor_neighbours: int = 25
    """Actor neighbourhood K (design table; ``mlac_llr.cpp``: ``actor_neigh = 25``)."""
    actor_alpha: float = 0.05
    """Actor learning rate α (design table; ``mlac_llr.cpp``: ``actor_alpha = 0.05``)."""
    actor_lambda: float = 0.0
    """Actor trace λ (design table; ``mlac_llr.cpp``: ``actorcfg_llr->lambda = 0``)."""
    actor_robust: bool = True
    """Actor robust fallback (design table; ``mlac_llr.cpp``: ``robust = 1``)."""
    actor_score: Literal["distance", "misfit"] = "distance"
    """Actor redundancy score (design table; ``mlac_llr.cpp``: ``measure = 2``, distance)."""
    critic_size: int = 2000
    """Critic memory size N (design table; ``mlac_llr.cpp``: ``critic_size = 2000``)."""
    critic_neighbours: int = 15
    """Critic neighbourhood K (design table; ``mlac_llr.cpp``: ``critic_neigh = 15``)."""
    critic_alpha: float = 0.3
    """Critic learning rate α (design table; ``mlac_llr.cpp``: ``critic_alpha = .3``)."""
    critic_lambda: float = 0.65
    """Critic trace λ; traces decay by γλ (design table; ``mlac_llr.cpp``: ``lambda = 0.65``)."""
    critic_robust: bool = True
    """Critic robust fallback (design table; ``mlac_llr.cpp``: ``robust = 1``)."""
    critic_score: Literal["distance", "misfit"] = "distance"
    """Critic redundancy score (design table; ``mlac_llr.cpp``: ``measure = 2``, distance)."""
    state_weights: tuple[float, ...] = (1.0, 0.1)
    """Distance weights W on the state (φ, ω) of actor and critic (design table;
    ``mlac_llr.cpp``: ``weighting`` = diag(1, .1))."""
    wrap_angles: bool = True
    """Actor and critic wrap the plant's angle columns (design table, wrap φ; ``mlac_llr.cpp``:
    ``wrapping`` = (1, 0))."""
    score_decay: float = 0.95
    """Neighbour score update m_i ← c m_i + (1 − c) s_i (design note, LLR insert step 2;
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


class ActorCriticState(NamedTuple):
    """What SAC's row kernels read and write, batch first (one row per experiment), and what
    MLAC's state (``learners.mlac.MlacState``) starts with. ``qa`` is the actor's query at x_k
    (from ``act`` to the actor's update); ``qx``, ``qn`` the critic's at x_k and x_{k+1}
    (``qn`` is kept for the next step's query at x_k, :func:`_critic_at_x`). ``noise (B,
    draws, m)`` holds the row's standard normals from ``cursor`` on; ``step`` counts the steps
    of the trial."""

    actor: Memory
    critic: Memory
    qa: Query
    qx: Query
    qn: Query
    noise: np.ndarray
    cursor: np.ndarray
    step: np.ndarray
    u_pol: np.ndarray
    du: np.ndarray
    c_prev: np.ndarray
    c_prev_n: np.ndarray
    c_prev_sel: np.ndarray
    err1: np.ndarray
    v1: np.ndarray
    aerr: np.ndarray
    low: np.ndarray
    high: np.ndarray
    sigma: float
    gamma: float
    explore_every: int
    critic_reuse: bool


class ActorCritic:
    """What SAC and MLAC share: actor and critic LLRs, exploration, the critic's TD step."""

    Config: ClassVar[type] = SacConfig
    VERSION: ClassVar[str] = "2"  # 2: LLR fits by the centred normal equations
    _kernel_base: ClassVar[type | None] = None
    """The class whose ``act``/``update`` the row kernels are (Sac, Mlac); a subclass that
    overrides one of them gets the Python loop with its own code."""
    _update_kernel: ClassVar[Any] = None
    _reset_kernel: ClassVar[Any] = None

    def __init__(self, config: Any, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Reward) -> None:
        c = self.config = config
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
        model = self._model()
        if model is not None:
            self.model = model
        self._noise = GaussianStream(rngs, m)
        self._init_rngs = list(init_rngs)  # unused: memories start empty (design note)
        self._active = np.ones(B, dtype=bool)
        self._x_act: np.ndarray | None = None
        # The reward's ∂ρ/∂u (MLAC step 5) through its kernel; a reward without one gives it
        # by its own method, into ``ag`` (``_gradient_given``).
        rk = reward.kernel() if hasattr(reward, "kernel") else None
        self._reward_kernel = rk if rk is not None and rk.gradient is not None else None
        self._state = self._make_state()
        self._lk = kernels.LearnerKernel(self._state, type(self)._reset_kernel, _act_row,
                                         self._update(), self.diagnostic_names(),
                                         self._prepare)

    def _model(self) -> LLR | None:
        return None

    def _update(self) -> Any:
        """The update kernel (MLAC's binds its reward's gradient kernel)."""
        return type(self)._update_kernel

    def _make_state(self) -> ActorCriticState:
        c, B, n, m = self.config, self.batch, self.n, self.m
        spare = 0 if self.critic.spec.score == "misfit" else 1
        return ActorCriticState(
            actor=self.actor.memory(), critic=self.critic.memory(),
            qa=query_buffers(B, n, m, c.actor_neighbours),
            qx=query_buffers(B, n, 1, c.critic_neighbours, 1),
            qn=query_buffers(B, n, 1, c.critic_neighbours, 1),
            noise=np.zeros((B, 1, m)), cursor=np.zeros(B, dtype=np.int64),
            step=np.zeros(B, dtype=np.int64), u_pol=np.zeros((B, m)), du=np.zeros((B, m)),
            c_prev=np.full((B, n), np.nan), c_prev_n=np.full(B, -1, dtype=np.int64),
            c_prev_sel=np.zeros(B, dtype=np.int64), err1=np.zeros((B, 1)),
            v1=np.zeros((B, 1)), aerr=np.zeros((B, m)), low=self._low, high=self._high,
            sigma=float(c.sigma), gamma=float(c.gamma), explore_every=int(c.explore_every),
            critic_reuse=spare == 1)

    # -- Learner protocol -------------------------------------------------------------------

    def reset_trial(self, trial: int, explore: bool) -> None:
        """Traces reset at the start of every trial (design note); memories persist."""
        kernels.reset_rows(self._kernel(), self.batch, trial, explore)
        self._x_act = None

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        """u_k = sat(sat(π̂(x_k)) + Δu) (MLAC step 1), ``_act_row`` on every row."""
        s = self._state
        x = np.ascontiguousarray(x, dtype=np.float64)
        if explore and _exploring_step(int(s.step[0]), int(s.explore_every)):
            s.noise[:, 0, :] = self._noise.draw()
        s.cursor[:] = 0
        self._x_act = x.copy()
        return kernels.act_rows(self._kernel(), x, explore, self.m)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        """The learner's step (``_sac_update_row`` / ``_mlac_update_row``) on every active
        row. A transition that does not start where the last ``act`` was takes the applied
        action as the sample: u_pol = sat(π̂(x)), Δu = u − u_pol."""
        tr = transition
        x = np.ascontiguousarray(tr.x, dtype=np.float64)
        u = np.ascontiguousarray(tr.u, dtype=np.float64)
        active = np.ascontiguousarray(tr.active, dtype=np.bool_)
        self._active = active.copy()
        s = self._state
        if self._x_act is None or not np.array_equal(self._x_act, x, equal_nan=True):
            _rederive_rows(s, x, u)
        self._x_act = None
        self._before_update(s)
        diag = kernels.update_rows(self._kernel(), x, u, np.asarray(tr.reward, dtype=np.float64),
                                   tr.x_next, None, bool(tr.explore), active)
        return {name: diag[:, i].copy() for i, name in enumerate(self.diagnostic_names())}

    def diagnostic_names(self) -> tuple[str, ...]:
        """The keys of ``update``'s diagnostics, in order."""
        return ("td_error", "value")

    def _before_update(self, s: Any) -> None:
        """What the Python path does before the update kernels (MLAC: ∂ρ/∂u of a reward
        without a gradient kernel)."""

    # -- row kernels (bench.kernels) --------------------------------------------------------

    def _kernel(self) -> kernels.LearnerKernel:
        return self._lk

    def _prepare(self, trials: int, steps: int, explore: np.ndarray) -> kernels.LearnerKernel:
        """The kernel for a compiled run of ``trials`` × ``steps``: every trial's exploration
        noise drawn now (``GaussianStream.take``: the same numbers as step by step)."""
        per_trial = -(-steps // int(self.config.explore_every))
        draws = int(np.sum(explore)) * per_trial
        state = self._state._replace(noise=self._noise.take(draws),
                                     cursor=np.zeros(self.batch, dtype=np.int64))
        return self._kernel().with_state(state)

    def kernel(self) -> kernels.LearnerKernel | None:
        """The row kernels (``bench.kernels``), or None for a subclass that changes what is
        computed."""
        base = type(self)._kernel_base
        if base is None or not kernels.unchanged(
                self, base, "act", "update", "reset_trial", "diagnostic_names", "_kernel",
                "_prepare", "kernel", "_model", "_update", "_make_state"):
            return None
        return self._kernel()


@kernels.inline
def _exploring_step(step, every):  # pragma: no cover - jit
    """Whether step ``step`` of an exploring trial explores (every ``explore_every``-th)."""
    return step % every == 0


@kernels.inline
def _reset_row(s, b, trial, explore):  # pragma: no cover - jit
    """Start of a trial: every eligibility trace of row b to 0 (memories persist)."""
    s.actor.trace[b][:] = 0.0
    s.critic.trace[b][:] = 0.0
    s.step[b] = 0


@kernels.row_kernel
def _act_row(s, b, x, explore, u):  # pragma: no cover - jit
    """MLAC step 1 on row b: u_pol = sat(π̂(x_k)); Δu = σ z on exploring steps (z the row's
    next standard normal), else 0; u_k = sat(u_pol + Δu). The actor's query at x_k is kept in
    ``qa`` for its update."""
    m = u.shape[0]
    query_into(s.actor, b, x, s.qa, row_scratch(s.actor, b))
    u_pol = s.u_pol[b]
    du = s.du[b]
    for j in range(m):
        u_pol[j] = clip_kernel(s.qa.y[b, j], s.low[j], s.high[j])
    if explore and _exploring_step(s.step[b], s.explore_every):
        e = s.cursor[b]
        for j in range(m):
            du[j] = s.sigma * s.noise[b, e, j]
        s.cursor[b] = e + 1
    else:
        for j in range(m):
            du[j] = 0.0
    s.step[b] += 1
    for j in range(m):
        u[j] = clip_kernel(u_pol[j] + du[j], s.low[j], s.high[j])


@kernels.row_kernel
def _rederive_row(s, b, x, u):  # pragma: no cover - jit
    """u_pol = sat(π̂(x)) and Δu = u − u_pol of row b (an update without its act)."""
    query_into(s.actor, b, x, s.qa, row_scratch(s.actor, b))
    for j in range(u.shape[0]):
        s.u_pol[b, j] = clip_kernel(s.qa.y[b, j], s.low[j], s.high[j])
        s.du[b, j] = u[j] - s.u_pol[b, j]


@kernels.jit
def _rederive_rows(s, x, u):  # pragma: no cover - jit
    for b in range(x.shape[0]):
        _rederive_row(s, b, x[b], u[b])


@kernels.inline
def _critic_at_x(s, b, x, sc):  # pragma: no cover - jit
    """The critic's query at x_k into ``qx``: ``_requery_row`` from the previous step's query
    at x_{k+1} (``qn``: its ``c_prev_sel`` nearest and distances; the scratch holds its
    distances) when x_k is that point and the memory had a sample then, else a fresh query.
    The same results either way; returns the count."""
    c, qx, qn = s.critic, s.qx, s.qn
    same = s.critic_reuse and s.c_prev_n[b] > 0
    for i in range(x.shape[0]):
        same &= x[i] == s.c_prev[b, i]
    if same:
        for t in range(s.c_prev_sel[b]):
            qx.nb[b, t] = qn.nb[b, t]
            qx.meas[b, t] = qn.meas[b, t]
        cnt, _st = _requery_row(c.XT[b], c.IX[b], c.Y[b], c.fill[b], x, c.W, c.wrap, c.robust,
                                c.misfit, c.K, qx.y[b], qx.g[b], qx.nb[b], qx.fit[b],
                                qx.meas[b], sc, s.c_prev_n[b], c.last[b], s.c_prev_sel[b])
    else:
        cnt, _st = _query_row(c.XT[b], c.IX[b], c.Y[b], c.fill[b], x, c.W, c.wrap, c.robust,
                              c.misfit, c.K, qx.y[b], qx.g[b], qx.nb[b], qx.fit[b], qx.meas[b],
                              sc)
    qx.cnt[b] = cnt
    return cnt


@kernels.inline
def _critic_at_next(s, b, x_next, sc):  # pragma: no cover - jit
    """The critic's query at x_{k+1} into ``qn``, with a spare neighbour for the next step's
    requery at x_k (a distance-scored critic); remembers the point and the fill."""
    c, qn = s.critic, s.qn
    cnt, _st, sel = _query_row_spare(c.XT[b], c.IX[b], c.Y[b], c.fill[b], x_next, c.W, c.wrap,
                                     c.robust, c.misfit, c.K, 1 if s.critic_reuse else 0,
                                     qn.y[b], qn.g[b], qn.nb[b], qn.fit[b], qn.meas[b], sc)
    qn.cnt[b] = cnt
    s.c_prev_sel[b] = sel
    for i in range(x_next.shape[0]):
        s.c_prev[b, i] = x_next[i]
    s.c_prev_n[b] = c.fill[b]


@kernels.inline
def _critic_step(s, b, x, r):  # pragma: no cover - jit
    """MLAC step 9 given the critic's queries at x_k and x_{k+1}: δ = r + γ V̂(x_{k+1}) −
    V̂(x_k); critic update(δ, x_k, V̂(x_k)). Returns (δ, V̂(x_k))."""
    v_prev = s.qx.y[b, 0]
    delta = r + s.gamma * s.qn.y[b, 0] - v_prev
    s.err1[b, 0] = delta
    s.v1[b, 0] = v_prev
    update_from(s.critic, b, s.err1[b], x, s.v1[b], s.qx)
    return delta, v_prev


@kernels.row_kernel
def _sac_update_row(s, b, x, u, r, x_next, events, explore, diag):  # pragma: no cover - jit
    """SAC's step on row b: the critic's TD update (step 9), then, unless in the final greedy
    trial, the actor's update(δ · Δu, x_k, u_k) with Δu the pre-saturation noise. Diagnostics:
    δ, V̂(x_k)."""
    sc = row_scratch(s.critic, b)
    _critic_at_x(s, b, x, sc)
    _critic_at_next(s, b, x_next, sc)
    delta, v_prev = _critic_step(s, b, x, r)
    if explore:
        for j in range(u.shape[0]):
            s.aerr[b, j] = delta * s.du[b, j]
        update_from(s.actor, b, s.aerr[b], x, u, s.qa)
    diag[0] = delta
    diag[1] = v_prev


class Sac(ActorCritic):
    """Standard actor-critic with LLR actor and critic (``docs/design.md``, "SAC baseline")."""

    Config = SacConfig
    VERSION = "2"  # 2: LLR fits by the centred normal equations (llr._fit_beta)
    _update_kernel = _sac_update_row
    _reset_kernel = _reset_row


Sac._kernel_base = Sac
