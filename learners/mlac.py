"""Model-learning actor-critic (MLAC) with LLR actor, critic and process model.

Grondman et al. 2012, as run by Engel et al. (``001_04568ab9104054c1``); the design note
``docs/design.md``, "One MLAC step", parameters from libacrl (``examples/mlac_llr.cpp``,
``src/algorithms/acrl_actorcritic.cpp``).

The note's step k maps onto the runner's ``act`` → plant → reward → ``update`` as follows:

- ``act(x_k)`` (step 1 and step 8 of the previous step): u_pol = sat(π̂(x_k)) (libacrl computes
  π̂(x_{k+1}) at the end of step k − 1 and saturates it at the start of step k; the actor does
  not change in between, so the value is the same; at k = 0 it is π̂(x_0)); Δu ~ N(0, σ²) on
  exploring steps; u_k = sat(u_pol + Δu). The actor's query at x_k is kept for step 7.
- plant and reward (step 2) are the runner's.
- ``update`` (steps 3–9):
  3. p, ∂f̂/∂(x, u) = f̂(x_k, u_pol); also f̂(x_k, u_k) (the model-error diagnostic, and the
     model's own query for its update: same point, same memory).
  4. if any |u_pol| component is beyond ``saturation_guard`` × its bound, ∂f̂/∂u = 0.
  5. g = γ (∂V̂/∂x at p) · ∂f̂/∂u + ∂ρ/∂u (``reward.action_gradient(u_pol)``; 0 when P = 0).
  6. model update(x̃_{k+1} − f̂(x_k, u_k), (x_k, u_k), x̃_{k+1}) with x̃_{k+1} the unwrapped
     next state φ_k + wrap(φ_{k+1} − φ_k) (α = 0: insertion and smoothing only).
  7. actor update(g, x_k, u_k) unless in the final (greedy) trial.
  9. critic: δ = r + γ V̂(x_{k+1}) − V̂(x_k); update(δ, x_k, V̂(x_k)); also in the final trial.

Diagnostics per row: ``td_error`` (δ), ``value`` (V̂(x_k)), ``model_error``
(‖x̃_{k+1} − f̂(x_k, u_k)‖₂, the one-step prediction error before the model sees the sample)
and ``actor_gradient`` (g; one key per action column, ``actor_gradient_<name>``, if there are
several).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import wrap_angle_kernel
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
from learners.sac import (
    ActorCritic,
    SacConfig,
    _critic_at_next,
    _critic_at_x,
    _critic_step,
)


@dataclass(frozen=True)
class MlacConfig(SacConfig):
    """MLAC parameters: the SAC ones (actor, critic, exploration) and the process model row of
    the parameter table of ``docs/design.md``."""

    model_size: int = 100
    """Process model memory size N (design table; ``mlac_llr.cpp``: ``process_size = 100``)."""
    model_neighbours: int = 10
    """Process model neighbourhood K (design table; ``mlac_llr.cpp``: ``process_neigh = 10``)."""
    model_alpha: float = 0.0
    """Process model learning rate α (design table; ``mlac_llr.cpp``: ``process_alpha = 0``, the
    samples are true values)."""
    model_lambda: float = 0.0
    """Process model trace λ (design table; ``mlac_llr.cpp``: ``processcfg_llr->lambda = 0``)."""
    model_robust: bool = False
    """Process model robust fallback (design table; ``mlac_llr.cpp``: ``robust = 0``)."""
    model_score: Literal["distance", "misfit"] = "misfit"
    """Process model redundancy score (design table; ``mlac_llr.cpp``: ``measure = 1``, misfit)."""
    model_weights: tuple[float, ...] = (1.0, 0.1, 1.0)
    """Distance weights W on (φ, ω, u) (design table; ``mlac_llr.cpp``: ``proweighting`` =
    diag(1, .1, 1))."""
    saturation_guard: float = 0.92
    """∂f̂/∂u = 0 when u_pol is beyond this fraction of its bounds (design step 4;
    ``acrl_actorcritic.cpp``: ``satbound`` = 0.92 · ``inputbound``)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for field in ("model_size", "model_neighbours"):
            if getattr(self, field) < 1:
                raise ConfigError(f"MlacConfig: {field} must be >= 1, got "
                                  f"{getattr(self, field)}", f"set {field} to 1 or more")
        if not 0.0 <= self.model_lambda <= 1.0:
            raise ConfigError(f"MlacConfig: model_lambda must be in [0, 1], got "
                              f"{self.model_lambda}", "use a trace lambda in [0, 1]")
        if any(w < 0 for w in self.model_weights):
            raise ConfigError("MlacConfig: model_weights must be >= 0",
                              "use non-negative weights")
        if self.saturation_guard < 0:
            raise ConfigError(f"MlacConfig: saturation_guard must be >= 0, got "
                              f"{self.saturation_guard}", "use a fraction such as 0.92")


class MlacState(NamedTuple):
    """SAC's state (``ActorCriticState``, the same fields first) and MLAC's: the process
    model, the queries of the critic at the model's prediction p (``qp``) and of the model at
    (x_k, u_pol) and (x_k, u_k) (``qo``, ``qk``), the step's vectors, the saturation guard's
    bounds, the plant's angle columns and the reward's state (for its ∂ρ/∂u kernel)."""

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
    model: Memory
    qp: Query
    qo: Query
    qk: Query
    xu: np.ndarray
    xpol: np.ndarray
    dfdu: np.ndarray
    g: np.ndarray
    ag: np.ndarray
    x_unw: np.ndarray
    merr: np.ndarray
    guard_low: np.ndarray
    guard_high: np.ndarray
    angle: np.ndarray
    reward: tuple


class Mlac(ActorCritic):
    """Model-learning actor-critic (``docs/design.md``, "One MLAC step"); see the module
    docstring."""

    Config = MlacConfig
    VERSION = "2"  # 2: LLR fits by the centred normal equations (llr._fit_beta)

    def _model(self) -> LLR:
        c, n, m = self.config, self.n, self.m
        if len(c.model_weights) != n + m:
            raise ConfigError(f"Mlac: model_weights has {len(c.model_weights)} entries for "
                              f"{n} states + {m} actions", f"give {n + m} weights")
        return LLR(LLRSpec(
            in_dim=n + m, out_dim=n, capacity=c.model_size, neighbours=c.model_neighbours,
            weights=tuple(c.model_weights), robust=c.model_robust, score=c.model_score,
            alpha=c.model_alpha, trace_decay=c.gamma * c.model_lambda,
            score_decay=c.score_decay), self.batch)

    def _make_state(self) -> MlacState:
        c, B, n, m = self.config, self.batch, self.n, self.m
        guard = float(c.saturation_guard)
        rk = self._reward_kernel
        return MlacState(
            *super()._make_state(), model=self.model.memory(),
            qp=query_buffers(B, n, 1, c.critic_neighbours),
            qo=query_buffers(B, n + m, n, c.model_neighbours),
            qk=query_buffers(B, n + m, n, c.model_neighbours), xu=np.zeros((B, n + m)),
            xpol=np.zeros((B, n + m)), dfdu=np.zeros((B, m, n)), g=np.zeros((B, m)),
            ag=np.zeros((B, m)), x_unw=np.zeros((B, n)), merr=np.zeros((B, n)),
            guard_low=guard * self._low, guard_high=guard * self._high,
            angle=np.asarray(self.state_spec.wrap, dtype=np.bool_),
            reward=rk.state if rk is not None else ())

    def _update(self) -> Any:
        """``_mlac_update_row`` with the reward's ∂ρ/∂u kernel bound (``_gradient_given``
        for a reward without one: the Python path then puts its ∂ρ/∂u into ``ag``)."""
        rk = self._reward_kernel
        return kernels.compose(_mlac_update_row, reward_gradient=(
            rk.gradient if rk is not None else _gradient_given))

    def _before_update(self, s: Any) -> None:
        if self._reward_kernel is None:
            s.ag[...] = self.reward.action_gradient(s.u_pol.copy())

    def kernel(self) -> kernels.LearnerKernel | None:
        """The row kernels, or None (a subclass, or a reward without a kernel for ∂ρ/∂u)."""
        if self._reward_kernel is None:
            return None
        return super().kernel()

    def diagnostic_names(self) -> tuple[str, ...]:
        names = ("td_error", "value", "model_error")
        if self.m == 1:
            return names + ("actor_gradient",)
        return names + tuple(f"actor_gradient_{name}" for name in self.action_spec.names)


@kernels.row_kernel
def _gradient_given(s, b, u, out):  # pragma: no cover - jit
    """For a reward without a gradient kernel: ``ag`` holds ∂ρ/∂u already."""


@kernels.inline
def _mlac_reset_row(s, b, trial, explore):  # pragma: no cover - jit
    """Start of a trial: every eligibility trace of row b to 0 (memories persist)."""
    s.actor.trace[b][:] = 0.0
    s.critic.trace[b][:] = 0.0
    s.model.trace[b][:] = 0.0
    s.step[b] = 0


@kernels.row_kernel
def _mlac_update_row(s, b, x, u, r, x_next, events, explore, diag):  # pragma: no cover - jit
    """``docs/design.md``, "One MLAC step", steps 3–9, on row b (see the module docstring)."""
    n = x.shape[0]
    m = u.shape[0]
    u_pol = s.u_pol[b]
    xu = s.xu[b]
    xpol = s.xpol[b]
    dfdu = s.dfdu[b]
    g = s.g[b]
    ag = s.ag[b]
    x_unw = s.x_unw[b]
    merr = s.merr[b]
    for i in range(n):
        xu[i] = x[i]
        xpol[i] = x[i]
    for j in range(m):
        xu[n + j] = u[j]
        xpol[n + j] = u_pol[j]
    # Step 3: f̂(x_k, u_pol) and f̂(x_k, u_k).
    msc = row_scratch(s.model, b)
    query_into(s.model, b, xpol, s.qo, msc)
    query_into(s.model, b, xu, s.qk, msc)
    # Step 4: saturation guard.
    saturated = False
    for j in range(m):
        if u_pol[j] < s.guard_low[j] or u_pol[j] > s.guard_high[j]:
            saturated = True
    for j in range(m):
        for i in range(n):
            dfdu[j, i] = 0.0 if saturated else s.qo.g[b, n + j, i]
    # Step 5: the critic at x_k, p, x_{k+1} (its memory is unchanged until step 9; x_k first:
    # it may reuse the scratch's distances from x_{k+1} of the step before).
    csc = row_scratch(s.critic, b)
    _critic_at_x(s, b, x, csc)
    query_into(s.critic, b, s.qo.y[b], s.qp, csc)
    _critic_at_next(s, b, x_next, csc)
    reward_gradient(s.reward, b, u_pol, ag)  # noqa: F821 - bound by kernels.compose
    for j in range(m):
        dv = s.qp.g[b, 0, 0] * dfdu[j, 0]
        for i in range(1, n):
            dv = dv + s.qp.g[b, i, 0] * dfdu[j, i]
        g[j] = s.gamma * dv + ag[j]
    # Step 6: model update towards the unwrapped next state.
    for i in range(n):
        x_unw[i] = (x[i] + wrap_angle_kernel(x_next[i] - x[i])) if s.angle[i] else x_next[i]
    for i in range(n):
        merr[i] = x_unw[i] - s.qk.y[b, i]
    me = merr[0] * merr[0]
    for i in range(1, n):
        me = me + merr[i] * merr[i]
    model_error = np.sqrt(me)
    update_from(s.model, b, merr, xu, x_unw, s.qk)
    # Step 7: actor update with the applied action (not in the final greedy trial).
    if explore:
        update_from(s.actor, b, g, x, u, s.qa)
    # Step 9: critic.
    delta, v_prev = _critic_step(s, b, x, r)
    diag[0] = delta
    diag[1] = v_prev
    diag[2] = model_error
    for j in range(m):
        diag[3 + j] = g[j]


Mlac._update_kernel = _mlac_update_row
Mlac._reset_kernel = _mlac_reset_row
Mlac._kernel_base = Mlac
