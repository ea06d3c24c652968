"""Model-learning actor-critic (MLAC) with LLR actor, critic and process model.

Grondman et al. 2012, as run by Engel et al. (``001_04568ab9104054c1``); spec ``mlac.md``,
"One MLAC step", parameters from libacrl (``examples/mlac_llr.cpp``,
``src/algorithms/acrl_actorcritic.cpp``).

The spec's step k maps onto the runner's ``act`` → plant → reward → ``update`` as follows:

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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec, Reward, Transition, wrap_angle
from learners.llr import LLR, LLRQueries, LLRSpec
from learners.sac import ActorCritic, SacConfig, row_norm


@dataclass(frozen=True)
class MlacConfig(SacConfig):
    """MLAC parameters: the SAC ones (actor, critic, exploration) and the process model row of
    the spec's parameter table."""

    model_size: int = 100
    """Process model memory size N (spec table; ``mlac_llr.cpp``: ``process_size = 100``)."""
    model_neighbours: int = 10
    """Process model neighbourhood K (spec table; ``mlac_llr.cpp``: ``process_neigh = 10``)."""
    model_alpha: float = 0.0
    """Process model learning rate α (spec table; ``mlac_llr.cpp``: ``process_alpha = 0``, the
    samples are true values)."""
    model_lambda: float = 0.0
    """Process model trace λ (spec table; ``mlac_llr.cpp``: ``processcfg_llr->lambda = 0``)."""
    model_robust: bool = False
    """Process model robust fallback (spec table; ``mlac_llr.cpp``: ``robust = 0``)."""
    model_score: Literal["distance", "misfit"] = "misfit"
    """Process model redundancy score (spec table; ``mlac_llr.cpp``: ``measure = 1``, misfit)."""
    model_weights: tuple[float, ...] = (1.0, 0.1, 1.0)
    """Distance weights W on (φ, ω, u) (spec table; ``mlac_llr.cpp``: ``proweighting`` =
    diag(1, .1, 1))."""
    saturation_guard: float = 0.92
    """∂f̂/∂u = 0 when u_pol is beyond this fraction of its bounds (spec step 4;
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


class Mlac(ActorCritic):
    """Model-learning actor-critic (spec "One MLAC step"); see the module docstring."""

    Config = MlacConfig
    VERSION = "2"  # 2: LLR fits by the centred normal equations (llr._fit_beta)

    def __init__(self, config: MlacConfig, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Reward) -> None:
        super().__init__(config, state_spec, action_spec, rngs, init_rngs, reward)
        c = config
        n, m, B = self.n, self.m, self.batch
        if len(c.model_weights) != n + m:
            raise ConfigError(f"Mlac: model_weights has {len(c.model_weights)} entries for "
                              f"{n} states + {m} actions", f"give {n + m} weights")
        self.model = LLR(LLRSpec(
            in_dim=n + m, out_dim=n, capacity=c.model_size, neighbours=c.model_neighbours,
            weights=tuple(c.model_weights), robust=c.model_robust, score=c.model_score,
            alpha=c.model_alpha, trace_decay=c.gamma * c.model_lambda,
            score_decay=c.score_decay), B)
        self._angle = np.flatnonzero(np.asarray(state_spec.wrap, dtype=bool))
        self._guard_low = c.saturation_guard * self._low
        self._guard_high = c.saturation_guard * self._high
        self._model_q = LLRQueries(2, B, n + m, n, c.model_neighbours)

    _critic_points = 3
    """The critic is queried at p, x_k and x_{k+1} per step, in one pass."""

    def _approximators(self) -> list[LLR]:
        return [self.actor, self.critic, self.model]

    def diagnostic_names(self) -> tuple[str, ...]:
        names = ("td_error", "value", "model_error")
        if self.m == 1:
            return names + ("actor_gradient",)
        return names + tuple(f"actor_gradient_{name}" for name in self.action_spec.names)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        """Spec "One MLAC step", steps 3–9 (see the module docstring)."""
        x, u, r, xn, active = self._begin(transition)
        n, m, u_pol = self.n, self.m, self._u_pol
        # Step 3: model predictions at the greedy action and at the applied one.
        xu = np.concatenate((x, u), axis=1)
        qpol, qk = self.model.query_many([np.concatenate((x, u_pol), axis=1), xu],
                                         self._model_q)
        dfdu = qpol.gradient[:, n:, :].copy()                       # (B, m, n): ∂f̂_s/∂u_j
        # Step 4: saturation guard.
        saturated = np.any((u_pol < self._guard_low) | (u_pol > self._guard_high), axis=1)
        dfdu[saturated] = 0.0
        # Step 5: g = γ (∂V̂/∂x at p) · ∂f̂/∂u + ∂ρ/∂u.
        # The critic's memory does not change before step 9: query it at p, x_k, x_{k+1} now.
        qp, qx, qn = self.critic.query_many([qpol.output, x, xn], self._critic_q)
        dvdx = qp.gradient[:, :, 0]
        dvdu = dvdx[:, None, 0] * dfdu[:, :, 0]
        for s in range(1, n):
            dvdu = dvdu + dvdx[:, None, s] * dfdu[:, :, s]
        g = self.config.gamma * dvdu + self.reward.action_gradient(u_pol)
        # Step 6: model update towards the unwrapped next state.
        x_unw = xn.copy()
        if self._angle.size:
            x_unw[:, self._angle] = x[:, self._angle] + wrap_angle(xn[:, self._angle]
                                                                   - x[:, self._angle])
        model_err = x_unw - qk.output
        model_error = row_norm(model_err)
        self.model.update(model_err, xu, x_unw, active, query=qk)
        # Step 7: actor update with the applied action (not in the final greedy trial).
        if transition.explore:
            self.actor.update(g, x, u, active, query=self._actor_q)
        # Step 9: critic.
        delta, v_prev = self._critic_step(qx, qn, x, r, active)
        out = {"td_error": delta, "value": v_prev, "model_error": model_error}
        if m == 1:
            out["actor_gradient"] = g[:, 0].copy()
        else:
            for j, name in enumerate(self.action_spec.names):
                out[f"actor_gradient_{name}"] = g[:, j].copy()
        return out


Mlac._fused_base = Mlac
