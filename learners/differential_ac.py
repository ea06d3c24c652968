"""``differential_ac`` (the reward-shaping paper's pseudocode) and ``discounted_ac`` (its baseline).

The paper (``000_67690eca70a05920``, Sec. III; Sutton & Barto 2018, §13.6) gives, per step::

    A ~ π(·|S, θ);  take A, observe S', R
    δ  ← R − R̄ + v̂(S', w) − v̂(S, w)
    R̄  ← R̄ + α_R̄ δ
    w  ← w + α_w δ ∇v̂(S, w)
    θ  ← θ + α_θ δ ∇ln π(A|S, θ)

``discounted_ac`` is the same actor-critic with a discount factor instead of R̄:
δ = R + γ v̂(S') − v̂(S) (the continuing-task form, without S&B's I = γ^t factor, which would
switch learning off on a continuing task). With eligibility traces (λ_w, λ_θ > 0, S&B §13.6)
the gradients are accumulated in z_w ← γλ_w z_w + ∇v̂(S), z_θ ← γλ_θ z_θ + ∇ln π (γ = 1 for
the differential learner) and w, θ move by α δ z.

Function approximation, all linear in the same features φ(S) (:mod:`learners.tiles`: by
default 8 tilings of 8 × 8 tiles over every observation column, periodic where the observation
spec says ``wrap``, plus a bias), so ∇v̂ = φ:

- critic v̂(S) = w · φ(S);
- actor: a Gaussian per action dimension with mean μ = c + h tanh(θ_μ · φ(S)) (c, h the centre
  and half-width of the action bounds: the mean cannot leave them) and either a fixed σ or a
  learned, bounded σ = σ_min + (σ_max − σ_min) sigmoid(θ_σ · φ(S)) (initialised at ``sigma``).
  ∇ln π uses the sampled A before the plant saturates it; ``act`` returns clip(A, bounds).

Step sizes are per active feature: α_w = alpha_w / n_active (likewise α_θ), n_active = tilings
+ 1, the usual tile-coding normalisation. All parameters start at zero (R̄ too), σ at
``sigma``. Rows are independent: row i uses its own parameters and draws its exploration noise
from ``rngs[i]`` only (in blocks of 512 steps, consumed in order); every array has the batch
first and is updated by a scalar loop per row (numba), so batching never changes a number.
Diagnostics per step (B,): ``td_error`` (δ), ``sigma`` (mean σ over action dimensions), and for
the differential learner ``avg_reward`` (R̄ after the update). The final greedy trial
(explore = False) acts with μ and updates the critic (and R̄) but not the actor.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec, Transition
from learners.tiles import TileCoder, TileState, tile_features

NOISE_BLOCK = 512


@dataclass(frozen=True)
class _Common:
    tiles: int = 8
    """Tiles per tiled observation dimension."""
    tilings: int = 8
    """Number of tilings."""
    dims: tuple[int, ...] = ()
    """Observation columns to tile (empty: all of them)."""
    alpha_w: float = 0.1
    """Critic step size, divided by the number of active features."""
    alpha_theta: float = 0.05
    """Actor step size (mean and σ), divided by the number of active features."""
    sigma: float = 0.5
    """Exploration σ (in action units): fixed, or the initial value when learned."""
    learn_sigma: bool = False
    """Learn σ = σ_min + (σ_max − σ_min) sigmoid(θ_σ · φ)."""
    sigma_min: float = 0.05
    """Lower bound of a learned σ."""
    sigma_max: float = 1.5
    """Upper bound of a learned σ."""
    lambda_w: float = 0.0
    """Critic trace decay λ_w (0: no traces)."""
    lambda_theta: float = 0.0
    """Actor trace decay λ_θ (0: no traces)."""
    reset_traces: bool = False
    """Clear the traces at every trial start (for episodic schedules)."""

    def _check(self, who: str) -> None:
        def bad(problem: str, fix: str) -> None:
            raise ConfigError(f"learner {who}: {problem}", fix)

        if self.tiles < 1 or self.tilings < 1:
            bad("tiles and tilings must be >= 1", "use e.g. 8 and 8")
        for name in ("alpha_w", "alpha_theta", "sigma"):
            if getattr(self, name) < 0 or (name == "sigma" and self.sigma <= 0):
                bad(f"{name} must be positive, got {getattr(self, name)}", f"set {name} > 0")
        if self.learn_sigma and not (0 < self.sigma_min < self.sigma < self.sigma_max):
            bad("a learned σ needs 0 < sigma_min < sigma < sigma_max", "fix the σ bounds")
        for name in ("lambda_w", "lambda_theta"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                bad(f"{name} must be in [0, 1]", f"set {name} in [0, 1]")


@dataclass(frozen=True)
class DifferentialConfig(_Common):
    alpha_rbar: float = 0.01
    """Step size of the average-reward estimate R̄ (not divided)."""

    def __post_init__(self) -> None:
        self._check("differential_ac")
        if self.alpha_rbar < 0:
            raise ConfigError("learner differential_ac: alpha_rbar must be >= 0", "use >= 0")


@dataclass(frozen=True)
class DiscountedConfig(_Common):
    gamma: float = 0.99
    """Discount factor γ of the critic's TD target."""

    def __post_init__(self) -> None:
        self._check("discounted_ac")
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"learner discounted_ac: gamma must be in [0, 1), got "
                              f"{self.gamma}", "use differential_ac for the average reward")


class DacState(NamedTuple):
    """What the row kernels of ``differential_ac``/``discounted_ac`` read and write, batch
    first: the weights, R̄, the traces, the last action's sample, mean, σ and their
    intermediate values (``a``, ``mu``, ``sig``, ``tanh``, ``sgm``, for the actor's gradient),
    the features of the last observation (``idx``) and of the last next observation
    (``idx_next``/``obs_next``: the next ``act`` at that observation takes them), the rows'
    standard normals from ``cursor`` on, ``params`` (``_ActorCritic._params`` and
    reset_traces) and the tile coder."""

    w: np.ndarray
    theta_mu: np.ndarray
    theta_sigma: np.ndarray
    rbar: np.ndarray
    z_w: np.ndarray
    z_mu: np.ndarray
    z_sigma: np.ndarray
    a: np.ndarray
    mu: np.ndarray
    sig: np.ndarray
    tanh: np.ndarray
    sgm: np.ndarray
    idx: np.ndarray
    idx_next: np.ndarray
    obs_next: np.ndarray
    have_next: np.ndarray
    noise: np.ndarray
    cursor: np.ndarray
    eps: np.ndarray
    params: np.ndarray
    center: np.ndarray
    half: np.ndarray
    tiles: TileState


class _ActorCritic:
    TEST_PLANT = "unicycle"
    """The plant the contract checker drives this learner with (its observation space)."""
    TEST_REWARD = "shaped"
    """The reward it is checked with on that plant."""
    VERSION = "1"
    average = True

    def __init__(self, config: Any, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Any = None) -> None:
        c = self.config = config
        self.coder = TileCoder.from_spec(state_spec, dims=c.dims or None, tiles=c.tiles,
                                         n_tilings=c.tilings, bias=True)
        B, m, F = len(rngs), action_spec.size, self.coder.n_features
        self._rngs = list(rngs)
        self._low, self._high = action_spec.low_array, action_spec.high_array
        if not (np.isfinite(self._low).all() and np.isfinite(self._high).all()):
            raise ConfigError("learner: the Gaussian policy needs finite action bounds",
                              "use a plant with bounded actions")
        self._center = 0.5 * (self._low + self._high)
        self._half = 0.5 * (self._high - self._low)
        self.w = np.zeros((B, F))
        self.theta_mu = np.zeros((B, m, F))
        self.theta_sigma = np.zeros((B, m, F))
        if c.learn_sigma:
            p = (c.sigma - c.sigma_min) / (c.sigma_max - c.sigma_min)
            self.theta_sigma[:, :, F - 1] = math.log(p / (1.0 - p))  # the bias feature
        self.rbar = np.zeros(B)
        traces = c.lambda_w > 0 or c.lambda_theta > 0
        shape_w, shape_t = ((B, F), (B, m, F)) if traces else ((B, 0), (B, m, 0))
        self.z_w = np.zeros(shape_w)
        self.z_mu = np.zeros(shape_t)
        self.z_sigma = np.zeros(shape_t if c.learn_sigma else (B, m, 0))
        self._noise = np.empty((B, NOISE_BLOCK * m))
        self._noise_pos = NOISE_BLOCK * m
        n = self.coder.n_active
        self._params = np.array([
            c.alpha_w / n, c.alpha_theta / n, getattr(c, "alpha_rbar", 0.0),
            getattr(c, "gamma", 1.0), c.lambda_w, c.lambda_theta, c.sigma, c.sigma_min,
            c.sigma_max, 1.0 if self.average else 0.0, 1.0 if c.learn_sigma else 0.0,
            1.0 if traces else 0.0, 1.0 if c.reset_traces else 0.0], dtype=np.float64)
        o = state_spec.size
        self._state = DacState(
            self.w, self.theta_mu, self.theta_sigma, self.rbar, self.z_w, self.z_mu,
            self.z_sigma, np.zeros((B, m)), np.zeros((B, m)), np.zeros((B, m)),
            np.zeros((B, m)), np.zeros((B, m)),
            np.zeros((B, n), dtype=np.int64), np.zeros((B, n), dtype=np.int64),
            np.zeros((B, o)), np.zeros(B, dtype=np.bool_), np.zeros((B, 1, m)),
            np.zeros(B, dtype=np.int64), np.zeros((B, m)), self._params, self._center,
            self._half, self.coder.kernel_args())
        self._a, self._mu, self._sig = self._state.a, self._state.mu, self._state.sig
        self._lk = kernels.LearnerKernel(self._state, _reset_row, _dac_act_row,
                                         _dac_update_row, self.diagnostic_names(),
                                         self._prepare)
        self._obs = None        # the observation of the last act()

    # ------------------------------------------------------------------ acting

    def reset_trial(self, trial: int, explore: bool) -> None:
        kernels.reset_rows(self._kernel(), self.w.shape[0], trial, explore)

    def _draw(self) -> np.ndarray:
        m = self._a.shape[1]
        if self._noise_pos + m > self._noise.shape[1]:
            for i, rng in enumerate(self._rngs):
                self._noise[i] = rng.standard_normal(self._noise.shape[1])
            self._noise_pos = 0
        eps = self._noise[:, self._noise_pos:self._noise_pos + m]
        self._noise_pos += m
        return eps

    def take_noise(self, count: int) -> np.ndarray:
        """The next ``count`` draws at once, (B, count, m): ``out[:, k]`` is what the k-th of
        ``count`` calls of ``_draw`` would return (same refills, same buffer position)."""
        m = self._a.shape[1]
        B, width = self._noise.shape
        out = np.empty((B, count, m))
        done = 0
        while done < count:
            if self._noise_pos + m > width:
                for i, rng in enumerate(self._rngs):
                    self._noise[i] = rng.standard_normal(width)
                self._noise_pos = 0
            n = min((width - self._noise_pos) // m, count - done)
            out[:, done:done + n, :] = self._noise[:, self._noise_pos:self._noise_pos + n * m
                                                   ].reshape(B, n, m)
            self._noise_pos += n * m
            done += n
        return out

    def diagnostic_names(self) -> tuple[str, ...]:
        """The keys of ``update``'s diagnostics, in order."""
        return ("td_error", "sigma", "avg_reward") if self.average else ("td_error", "sigma")

    def _kernel(self) -> kernels.LearnerKernel:
        return self._lk

    def _prepare(self, trials: int, steps: int, explore: np.ndarray) -> kernels.LearnerKernel:
        """The kernel for a compiled run: every exploring step's noise drawn now
        (``take_noise``: the same numbers as step by step)."""
        state = self._state._replace(noise=self.take_noise(int(np.sum(explore)) * steps),
                                     cursor=np.zeros(self.w.shape[0], dtype=np.int64))
        return self._kernel().with_state(state)

    def kernel(self) -> kernels.LearnerKernel | None:
        """The row kernels (``bench.kernels``), or None for a subclass that changes what is
        computed."""
        base = DifferentialAC if self.average else DiscountedAC
        if not kernels.unchanged(self, base, "act", "update", "reset_trial", "_draw",
                                 "diagnostic_names", "take_noise", "_kernel", "_prepare",
                                 "kernel"):
            return None
        return self._kernel()

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        """A ~ π(·|S, θ) (``_dac_act_row`` on every row), clipped to the bounds."""
        s = self._state
        if explore:
            s.noise[:, 0, :] = self._draw()
        s.cursor[:] = 0
        self._obs = x
        return kernels.act_rows(self._kernel(), x, explore, self._a.shape[1])

    # ------------------------------------------------------------------ learning

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        """The paper's update (``_dac_update_row``) on every active row. A transition that
        does not start at the observation of the last ``act`` takes the applied action as
        the sample."""
        tr = transition
        if tr.x is not self._obs:
            _resample_rows(self._state, np.ascontiguousarray(tr.x, dtype=np.float64),
                           np.ascontiguousarray(tr.u, dtype=np.float64))
            self._obs = tr.x
        diag = kernels.update_rows(self._kernel(), tr.x, tr.u,
                                   np.asarray(tr.reward, dtype=np.float64), tr.x_next, None,
                                   bool(tr.explore), tr.active)
        return {name: diag[:, i].copy() for i, name in enumerate(self.diagnostic_names())}

    # ------------------------------------------------------------------ inspection

    def value(self, x: np.ndarray) -> np.ndarray:
        """v̂(x) per row (B,)."""
        idx = self.coder.indices(x)
        out = np.empty(idx.shape[0])
        _value_rows(self.w, idx, out)
        return out

    def policy(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(μ, σ) of the current policy at x, each (B, m)."""
        idx = self.coder.indices(x)
        a, mu, sig, t, s, u = (np.empty_like(self._a) for _ in range(6))
        _act_rows(idx, self.theta_mu, self.theta_sigma, self._params, self._center,
                  self._half, np.zeros_like(self._a), False, a, mu, sig, t, s, u)
        return mu, sig


class DifferentialAC(_ActorCritic):
    """The average-reward (differential) actor-critic of the paper's pseudocode."""

    Config = DifferentialConfig
    average = True


class DiscountedAC(_ActorCritic):
    """The same actor-critic with a discount factor γ instead of R̄."""

    Config = DiscountedConfig
    average = False


@kernels.row_kernel
def _act_row(idx, th_mu, th_sig, p, center, half, eps, explore, a_out, mu_out, sig_out,
             tanh_out, sgm_out, u_out):  # pragma: no cover - jit
    """One row of ``_act_rows``: idx (n,), th_* (m, F), the rest (m,)."""
    sigma0, smin, smax, learn = p[6], p[7], p[8], p[10] > 0.5
    n = idx.shape[0]
    m = th_mu.shape[0]
    for a in range(m):
        z = 0.0
        for k in range(n):
            z += th_mu[a, idx[k]]
        t = math.tanh(z)
        mu = center[a] + half[a] * t
        if learn:
            y = 0.0
            for k in range(n):
                y += th_sig[a, idx[k]]
            s = 1.0 / (1.0 + math.exp(-y))
            sig = smin + (smax - smin) * s
        else:
            s = 0.0
            sig = sigma0
        act = mu + sig * eps[a] if explore else mu
        a_out[a] = act
        mu_out[a] = mu
        sig_out[a] = sig
        tanh_out[a] = t
        sgm_out[a] = s
        u_out[a] = min(max(act, center[a] - half[a]), center[a] + half[a])


@kernels.jit
def _act_rows(idx, th_mu, th_sig, p, center, half, eps, explore, a_out, mu_out, sig_out,
              tanh_out, sgm_out, u_out):  # pragma: no cover - jit
    for i in range(idx.shape[0]):
        _act_row(idx[i], th_mu[i], th_sig[i], p, center, half, eps[i], explore, a_out[i],
                 mu_out[i], sig_out[i], tanh_out[i], sgm_out[i], u_out[i])


@kernels.row_kernel
def _update_row(idx, idx1, reward, explore, w, th_mu, th_sig, rbar, z_w, z_mu, z_sig, a_s,
                mu_s, sig_s, tanh_s, sgm_s, half, p):  # pragma: no cover - jit
    """One (active) row of ``_update_rows``; ``rbar`` is the row's (1,) view. Returns δ."""
    alpha_w, alpha_t, alpha_r, gamma = p[0], p[1], p[2], p[3]
    lam_w, lam_t, smin, smax = p[4], p[5], p[7], p[8]
    average, learn, traces = p[9] > 0.5, p[10] > 0.5, p[11] > 0.5
    disc = 1.0 if average else gamma
    n = idx.shape[0]
    m = th_mu.shape[0]
    F = w.shape[0]
    v = _value(w, idx)
    v1 = _value(w, idx1)
    if average:
        delta = reward - rbar[0] + v1 - v
        rbar[0] += alpha_r * delta
    else:
        delta = reward + gamma * v1 - v
    # critic: ∇v̂(S) = φ(S)
    if traces:
        for f in range(F):
            z_w[f] *= disc * lam_w
        for k in range(n):
            z_w[idx[k]] += 1.0
        for f in range(F):
            w[f] += alpha_w * delta * z_w[f]
    else:
        for k in range(n):
            w[idx[k]] += alpha_w * delta
    if not explore:
        return delta
    # actor: ∇ln π(A|S) for the tanh-bounded mean and the sigmoid-bounded σ
    for a in range(m):
        sig = sig_s[a]
        diff = a_s[a] - mu_s[a]
        g_mu = diff / (sig * sig) * half[a] * (1.0 - tanh_s[a] * tanh_s[a])
        g_sig = 0.0
        if learn:
            s = sgm_s[a]
            g_sig = (diff * diff / (sig * sig * sig) - 1.0 / sig) * (smax - smin) \
                * s * (1.0 - s)
        if traces:
            for f in range(F):
                z_mu[a, f] *= disc * lam_t
            for k in range(n):
                z_mu[a, idx[k]] += g_mu
            for f in range(F):
                th_mu[a, f] += alpha_t * delta * z_mu[a, f]
            if learn:
                for f in range(F):
                    z_sig[a, f] *= disc * lam_t
                for k in range(n):
                    z_sig[a, idx[k]] += g_sig
                for f in range(F):
                    th_sig[a, f] += alpha_t * delta * z_sig[a, f]
        else:
            for k in range(n):
                th_mu[a, idx[k]] += alpha_t * delta * g_mu
                if learn:
                    th_sig[a, idx[k]] += alpha_t * delta * g_sig
    return delta


@kernels.inline
def _value(w, idx):  # pragma: no cover - jit
    """v̂(S) = w · φ(S): the weights of the active features, summed in order."""
    v = 0.0
    for k in range(idx.shape[0]):
        v += w[idx[k]]
    return v


@kernels.jit
def _value_rows(w, idx, out):  # pragma: no cover - jit
    for i in range(idx.shape[0]):
        out[i] = _value(w[i], idx[i])


@kernels.inline
def _reset_row(s, b, trial, explore):  # pragma: no cover - jit
    """Start of a trial: the traces of row b cleared if ``reset_traces``."""
    if s.params[12] > 0.5:
        s.z_w[b][:] = 0.0
        s.z_mu[b][:] = 0.0
        s.z_sigma[b][:] = 0.0


@kernels.inline
def _dac_act_row(s, b, obs, explore, u):  # pragma: no cover - jit
    """A ~ π(·|S, θ) on row b: the features of S (those of the last update's next
    observation if S is it), then ``_act_row`` with the row's next normals if exploring."""
    idx = s.idx[b]
    same = s.have_next[b]
    for i in range(obs.shape[0]):
        same &= obs[i] == s.obs_next[b, i]
    if same:
        for k in range(idx.shape[0]):
            idx[k] = s.idx_next[b, k]
    else:
        tile_features(s.tiles, obs, idx)
    eps = s.eps[b]
    if explore:
        e = s.cursor[b]
        for j in range(eps.shape[0]):
            eps[j] = s.noise[b, e, j]
        s.cursor[b] = e + 1
    else:
        for j in range(eps.shape[0]):
            eps[j] = 0.0
    _act_row(idx, s.theta_mu[b], s.theta_sigma[b], s.params, s.center, s.half, eps, explore,
             s.a[b], s.mu[b], s.sig[b], s.tanh[b], s.sgm[b], u)


@kernels.row_kernel
def _resample_row(s, b, obs, u):  # pragma: no cover - jit
    """An update without its act: the features of obs, the policy there (no noise) and the
    applied action u as the sample."""
    tile_features(s.tiles, obs, s.idx[b])
    _act_row(s.idx[b], s.theta_mu[b], s.theta_sigma[b], s.params, s.center, s.half, s.eps[b],
             False, s.a[b], s.mu[b], s.sig[b], s.tanh[b], s.sgm[b], s.eps[b])
    for j in range(u.shape[0]):
        s.a[b, j] = u[j]


@kernels.jit
def _resample_rows(s, obs, u):  # pragma: no cover - jit
    for b in range(obs.shape[0]):
        _resample_row(s, b, obs[b], u[b])


@kernels.inline
def _dac_update_row(s, b, obs, u, r, obs_next, events, explore,
                    diag):  # pragma: no cover - jit
    """The paper's update on row b (``_update_row``, module docstring) with the features of
    S' kept for the next act. Diagnostics: δ, the mean σ, R̄ (differential)."""
    idx1 = s.idx_next[b]
    tile_features(s.tiles, obs_next, idx1)
    for i in range(obs_next.shape[0]):
        s.obs_next[b, i] = obs_next[i]
    s.have_next[b] = True
    delta = _update_row(s.idx[b], idx1, r, explore, s.w[b], s.theta_mu[b], s.theta_sigma[b],
                        s.rbar[b:b + 1], s.z_w[b], s.z_mu[b], s.z_sigma[b], s.a[b], s.mu[b],
                        s.sig[b], s.tanh[b], s.sgm[b], s.half, s.params)
    diag[0] = delta
    m = s.sig.shape[1]
    sm = s.sig[b, 0]
    for j in range(1, m):
        sm = sm + s.sig[b, j]
    diag[1] = sm / m
    if s.params[9] > 0.5:
        diag[2] = s.rbar[b]
