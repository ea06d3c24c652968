"""differential_ac / discounted_ac: the paper's update, convergence to a known average reward,
the contract; and the tile coder they use."""

import math

import numpy as np
import pytest

from bench import checks
from bench.errors import ConfigError
from bench.plan.seeding import Role, generators
from bench.types import ArraySpec, Transition
from learners.differential_ac import (
    DifferentialAC,
    DifferentialConfig,
    DiscountedAC,
    DiscountedConfig,
)
from learners.tiles import TileCoder

OBS = ArraySpec(names=("s",), units=("-",), low=(0.0,), high=(1.0,))
ACT = ArraySpec(names=("a",), units=("-",), low=(-1.0,), high=(1.0,))


def make(cls, config, batch, obs=OBS, act=ACT, base=7):
    seeds = list(range(batch))
    return cls(config, obs, act, generators(base, seeds, Role.LEARNER_EXPLORE),
               generators(base, seeds, Role.LEARNER_INIT), None)


@pytest.mark.parametrize("name", ["differential_ac", "discounted_ac"])
def test_registered_and_passes_the_contract_checker(name):
    checks.check_registered("learner", name)


@pytest.mark.parametrize("config", [
    DifferentialConfig(learn_sigma=True, lambda_w=0.8, lambda_theta=0.5),
    DiscountedConfig(gamma=0.9, learn_sigma=True, lambda_w=0.9),
])
def test_options_pass_the_contract_checker(config):
    cls = DifferentialAC if isinstance(config, DifferentialConfig) else DiscountedAC
    checks.check_learner(cls, config)


def test_discount_is_checked():
    assert DiscountedConfig().gamma == 0.99
    with pytest.raises(ConfigError, match="gamma"):
        DiscountedConfig(gamma=1.0)


def _two_state_run(learner, steps, p_switch=0.7, c=(1.0, 3.0), target=None, seed=0):
    """A continuing two-state MDP, batched over rows: from s the next state is 1 − s with
    probability p_switch; leaving s gives c[s] (minus (a − target[s])² if a target is given).
    The symmetric switching makes the stationary distribution (1/2, 1/2)."""
    B = learner.w.shape[0]
    rng = np.random.default_rng(seed)
    s = np.zeros(B)
    rbar = np.empty((steps, B))
    cs = np.asarray(c)
    for k in range(steps):
        x = s[:, None].copy()
        u = learner.act(x, True)
        r = cs[s.astype(int)]
        if target is not None:
            r = r - (u[:, 0] - np.asarray(target)[s.astype(int)]) ** 2
        s1 = np.where(rng.random(B) < p_switch, 1.0 - s, s)
        diag = learner.update(Transition(x=x, u=u, reward=r, x_next=s1[:, None].copy(), step=k,
                                         trial=0, explore=True, active=np.ones(B, bool)))
        rbar[k] = diag["avg_reward"]
        s = s1
    return rbar


def test_average_reward_of_a_two_state_mdp_within_2_percent():
    """r(π) = (1 + 3)/2 = 2 whatever the policy: R̄ must converge to it."""
    learner = make(DifferentialAC, DifferentialConfig(tiles=2, tilings=1, alpha_w=0.1,
                                                      alpha_rbar=0.001), batch=8)
    rbar = _two_state_run(learner, 40_000)
    final = rbar[-10_000:].mean(axis=0)  # per row
    assert np.all(np.abs(final - 2.0) < 0.02 * 2.0), final
    assert abs(final.mean() - 2.0) < 0.005 * 2.0


def test_policy_dependent_two_state_mdp_reaches_the_optimal_average_reward():
    """r = c_s − (A − a*_s)² with A ~ N(μ_s, σ²), σ fixed: the best average reward is
    (1 + 3)/2 − σ² = 1.91 (μ_s = a*_s). The actor must find it and R̄ must follow, within 2 %
    (the last μ still jitters by about ±0.15 around a*: a constant step size)."""
    sigma = 0.3
    learner = make(DifferentialAC, DifferentialConfig(tiles=2, tilings=1, alpha_w=0.1,
                                                      alpha_theta=0.01, alpha_rbar=0.001,
                                                      sigma=sigma), batch=8)
    target = (0.5, -0.3)
    rbar = _two_state_run(learner, 120_000, target=target)
    best = 2.0 - sigma ** 2
    final = rbar[-20_000:].mean(axis=0)
    assert np.all(np.abs(final - best) < 0.02 * best), final
    assert rbar[:2000].mean() < 0.95 * best  # it had something to learn
    mu, sig = learner.policy(np.array([[0.0], [1.0]] * 4))
    assert np.allclose(mu[:, 0], np.tile(target, 4), atol=0.25)
    assert np.allclose(sig, sigma)


def test_one_update_is_the_papers_pseudocode():
    """δ = R − R̄ + v̂(S') − v̂(S); R̄ += α_R̄ δ; w += α_w δ ∇v̂(S); θ += α_θ δ ∇ln π(A|S)."""
    c = DifferentialConfig(tiles=2, tilings=1, alpha_w=0.3, alpha_theta=0.2, alpha_rbar=0.1,
                           sigma=0.5)
    lr = make(DifferentialAC, c, batch=1)
    n = lr.coder.n_active  # 1 tiling + bias
    lr.w[0] = np.arange(lr.w.shape[1]) * 0.1
    lr.theta_mu[0, 0] = np.linspace(-0.2, 0.3, lr.w.shape[1])
    lr.rbar[0] = 0.4
    x, x1 = np.array([[0.1]]), np.array([[0.9]])
    phi, phi1 = lr.coder.dense(x)[0], lr.coder.dense(x1)[0]
    w0, th0 = lr.w[0].copy(), lr.theta_mu[0, 0].copy()
    u = lr.act(x, True)
    a = lr._a[0, 0]  # the sample before clipping
    z = th0 @ phi
    mu = math.tanh(z)  # centre 0, half-width 1
    diag = lr.update(Transition(x=x, u=u, reward=np.array([1.5]), x_next=x1, step=0, trial=0,
                                explore=True, active=np.ones(1, bool)))
    delta = 1.5 - 0.4 + w0 @ phi1 - w0 @ phi
    assert diag["td_error"][0] == pytest.approx(delta)
    assert diag["avg_reward"][0] == pytest.approx(0.4 + 0.1 * delta)
    assert np.allclose(lr.w[0], w0 + 0.3 / n * delta * phi)
    grad = (a - mu) / 0.5 ** 2 * (1 - mu ** 2) * phi  # ∇_θ ln N(a; tanh(θ·φ), σ²)
    assert np.allclose(lr.theta_mu[0, 0], th0 + 0.2 / n * delta * grad)


def test_discounted_update_uses_gamma_and_no_average_reward():
    c = DiscountedConfig(tiles=2, tilings=1, alpha_w=0.3, gamma=0.9)
    lr = make(DiscountedAC, c, batch=1)
    lr.w[0] = np.arange(lr.w.shape[1]) * 0.1
    x, x1 = np.array([[0.1]]), np.array([[0.9]])
    phi, phi1 = lr.coder.dense(x)[0], lr.coder.dense(x1)[0]
    w0 = lr.w[0].copy()
    u = lr.act(x, True)
    diag = lr.update(Transition(x=x, u=u, reward=np.array([1.0]), x_next=x1, step=0, trial=0,
                                explore=True, active=np.ones(1, bool)))
    assert "avg_reward" not in diag
    assert diag["td_error"][0] == pytest.approx(1.0 + 0.9 * (w0 @ phi1) - w0 @ phi)


def test_inactive_rows_and_greedy_steps_leave_parameters_alone():
    lr = make(DifferentialAC, DifferentialConfig(tiles=2, tilings=1), batch=2)
    x = np.array([[0.1], [0.1]])
    u = lr.act(x, True)
    lr.update(Transition(x=x, u=u, reward=np.ones(2), x_next=x, step=0, trial=0, explore=True,
                         active=np.array([True, False])))
    assert lr.w[0].any() and not lr.w[1].any() and lr.rbar[1] == 0.0
    th = lr.theta_mu.copy()
    u = lr.act(x, False)
    assert np.array_equal(u, lr.policy(x)[0])  # greedy: the mean
    lr.update(Transition(x=x, u=u, reward=np.ones(2), x_next=x, step=1, trial=1, explore=False,
                         active=np.ones(2, bool)))
    assert np.array_equal(lr.theta_mu, th)


def test_learned_sigma_stays_within_its_bounds():
    c = DifferentialConfig(tiles=2, tilings=1, learn_sigma=True, sigma=0.5, sigma_min=0.1,
                           sigma_max=0.8, alpha_theta=0.5)
    lr = make(DifferentialAC, c, batch=4)
    assert np.allclose(lr.policy(np.zeros((4, 1)))[1], 0.5)
    _two_state_run(lr, 3000, target=(0.5, -0.3))
    sig = lr.policy(np.array([[0.0], [1.0], [0.0], [1.0]]))[1]
    assert ((sig >= 0.1) & (sig <= 0.8)).all()


def test_the_navigation_learner_learns_to_reach_goals_with_shaping():
    """A short end-to-end run on the unicycle through the runner."""
    from bench.plan.grid import Grid, resolve_all
    from bench.run.runner import run
    grid = Grid.parse('''
name = "t"
seed = 1
experiments = 4
trials = 30
steps = 1000
continuing = true
greedy_final = false
[plant]
name = "unicycle"
[learner]
name = "differential_ac"
[reward]
name = "shaped"
''')
    traj = run(resolve_all(grid)[0], [0, 1, 2, 3])
    goals = traj.events["goal"].sum(axis=2)  # (B, T) goals per 1000 steps
    assert goals[:, :3].mean() < 3.0 < 6.0 < goals[:, -5:].mean()
    assert traj.diagnostics["avg_reward"].shape == (4, 30)


# ---------------------------------------------------------------- tile coding

def test_tile_coder_shapes_offsets_and_periodicity():
    spec = ArraySpec(names=("d", "b"), units=("m", "rad"), low=(0.0, -np.pi),
                     high=(4.0, np.pi), wrap=(False, True))
    coder = TileCoder.from_spec(spec, tiles=8, n_tilings=8)
    assert coder.n_features == 8 * (9 * 8) + 1 and coder.n_active == 9
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(0, 4, 500), rng.uniform(-np.pi, np.pi, 500)])
    idx = coder.indices(x)
    assert idx.shape == (500, 9) and idx.dtype == np.int64
    assert (idx[:, -1] == coder.n_features - 1).all()
    # one feature per tiling, inside that tiling's block
    for t in range(8):
        block = idx[:, t] // coder.per_tiling
        assert (block == t).all()
    # the bearing is periodic: −π and π (and angles just either side of ±π) share tiles
    a = coder.indices(np.array([[1.0, -np.pi], [1.0, np.pi]]))
    assert np.array_equal(a[0], a[1])
    near = coder.indices(np.array([[1.0, np.pi - 1e-6], [1.0, -np.pi + 1e-6]]))
    assert (near[0] == near[1]).sum() >= 8  # all tilings but possibly the one cut at ±π
    # nearby inputs share most tiles, far ones none (but the bias)
    close = coder.indices(np.array([[1.0, 0.0], [1.05, 0.02]]))
    far = coder.indices(np.array([[0.5, 0.0], [3.5, 3.0]]))
    assert (close[0] == close[1]).sum() >= 6 and (far[0] == far[1]).sum() == 1
    # values outside the box are clipped to it; a row depends only on itself
    assert np.array_equal(coder.indices(np.array([[99.0, 0.0]])),
                          coder.indices(np.array([[4.0, 0.0]])))
    assert np.array_equal(coder.indices(x[3:4]), idx[3:4])


def test_tile_coder_rejects_unbounded_or_huge_codings():
    spec = ArraySpec(names=("a",), units=("-",), low=(-np.inf,), high=(np.inf,))
    with pytest.raises(ConfigError, match="finite bounds"):
        TileCoder.from_spec(spec)
    big = ArraySpec(names=tuple("abcdefgh"), units=("-",) * 8, low=(0.0,) * 8, high=(1.0,) * 8)
    with pytest.raises(ConfigError, match="features"):
        TileCoder.from_spec(big)
