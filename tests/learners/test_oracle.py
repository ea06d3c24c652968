"""The optimal-control oracle (learners/oracle*.py): known answers, the contract, the cache;
and the arm paper's oracle study (bench/papers/engel2014/oracle_study.py).

Known answers:

- the linearised arm around the target x^d = [π/2, 0] with the quadratic reward of Eq. (3)
  (Q = diag(5, 0.1), P = 0, on x_{k+1}) against the discounted LQR from
  ``scipy.linalg.solve_discrete_are``, with error bounds derived below from the grid, the action
  spacing and the VI tolerance (written before the oracle was run on this case);
- 1-D lattice problems (one linear, one periodic) whose optimal value is a finite sum by hand
  and lies exactly on the grid, so the oracle must reproduce it to the VI tolerance.

The tests use coarse grids (seconds each); the plugin's default resolution is justified by
``python -m bench.papers.engel2014.oracle_study --convergence``, not here.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest
import scipy.linalg

from bench import checks
from bench import config as bconfig
from bench.errors import ConfigError, RewardlabError
from bench.papers.engel2014 import oracle_study
from bench.plan.grid import Grid, resolve_all
from bench.types import ArraySpec, wrap_angle
from learners import oracle_cache
from learners.oracle import Oracle, OracleConfig
from plants.arm import Arm, ArmConfig
from rewards.arm import Absolute, Quadratic, SetPointConfig

GAMMA = 0.97


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    """Every test gets an empty on-disk cache of its own and an empty in-process cache."""
    monkeypatch.delenv(oracle_cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    oracle_cache.clear_memory_cache()
    yield
    oracle_cache.clear_memory_cache()


def build(plant, reward, **overrides):
    cfg = dataclasses.replace(OracleConfig(), **overrides)
    return Oracle(cfg, plant.state_spec, plant.action_spec, [], [], reward, plant=plant)


# --- test plants -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class LinearConfig:
    a: tuple[float, ...] = (1.0, 0.0, 0.0, 1.0)
    b: tuple[float, ...] = (0.0, 1.0)
    state_bound: tuple[float, ...] = (1.0, 1.0)
    u_max: float = 1.0
    dt: float = 0.02


class LinearPlant:
    """x' = A x + B sat(u) with 2 states and 1 action, elementwise (no BLAS: batch-invariant)."""

    Config = LinearConfig
    VERSION = "1"

    def __init__(self, config: LinearConfig) -> None:
        self.config = config
        self.dt = config.dt
        self._a = np.asarray(config.a).reshape(2, 2)
        self._b = np.asarray(config.b)
        lo = tuple(-v for v in config.state_bound)
        self.state_spec = ArraySpec(names=("dphi", "domega"), units=("rad", "rad/s"), low=lo,
                                    high=config.state_bound)
        self.action_spec = ArraySpec(names=("du",), units=("V",), low=(-config.u_max,),
                                     high=(config.u_max,))

    def initial_state(self, rngs):
        return np.zeros((len(rngs), 2))

    def step(self, x, u):
        v = np.clip(u[:, 0], -self.config.u_max, self.config.u_max)
        out = np.empty_like(x)
        for i in range(2):
            out[:, i] = self._a[i, 0] * x[:, 0] + self._a[i, 1] * x[:, 1] + self._b[i] * v
        return out


@dataclasses.dataclass(frozen=True)
class LatticeConfig:
    periodic: bool = False


class Lattice:
    """x' = x + u: a 1-D integrator; periodic (an angle, wrapped to (−π, π]) or on [−10, 10]."""

    Config = LatticeConfig
    VERSION = "1"

    def __init__(self, config: LatticeConfig) -> None:
        self.config = config
        self.dt = 1.0
        if config.periodic:
            h = 2 * np.pi / 16
            self.state_spec = ArraySpec(names=("a",), units=("rad",), low=(-np.pi,),
                                        high=(np.pi,), wrap=(True,))
            self.action_spec = ArraySpec(names=("u",), units=("rad",), low=(-h,), high=(h,))
        else:
            self.state_spec = ArraySpec(names=("x",), units=("m",), low=(-10.0,), high=(10.0,))
            self.action_spec = ArraySpec(names=("u",), units=("m",), low=(-1.0,), high=(1.0,))

    def initial_state(self, rngs):
        return np.zeros((len(rngs), 1))

    def step(self, x, u):
        lo, hi = self.action_spec.low[0], self.action_spec.high[0]
        out = x + np.clip(u, lo, hi)
        return wrap_angle(out) if self.config.periodic else out


# --- the linearised arm against the discounted LQR -------------------------------------------

def arm_linearisation():
    """(A, B) of the sampled arm at x^d = [π/2, 0], u* = holding voltage.

    Exact zero-order-hold discretisation of Eq. (6) linearised at φ = π/2 (where
    ∂ sin φ/∂φ = cos φ = 0), by the matrix exponential; checked against central differences of
    the arm's own RK4 step, so the test plant is the linearisation of the plant the grids run."""
    arm = Arm(ArmConfig())
    c = arm.config
    a_damp = (c.b + c.K ** 2 / c.R) / c.J
    a_in = (c.K / c.R) / c.J
    a_grav = c.M * c.g * c.l / c.J
    Ac = np.array([[0.0, 1.0], [a_grav * np.cos(np.pi / 2), -a_damp]])
    Bc = np.array([[0.0], [a_in]])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = Ac, Bc
    E = scipy.linalg.expm(M * c.dt)
    A, B = E[:2, :2], E[:2, 2:]
    xd, ud, h = np.array([np.pi / 2, 0.0]), arm.holding_voltage(np.pi / 2), 1e-6
    fd = np.zeros((2, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        xp, xm = (xd + e[:2])[None], (xd - e[:2])[None]
        fd[:, j] = (arm.step(xp, np.array([[ud + e[2]]]))[0]
                    - arm.step(xm, np.array([[ud - e[2]]]))[0]) / (2 * h)
    # RK4 with 10 sub-steps of 2 ms against the exact exponential, and the difference quotient's
    # rounding (~1e-10 / 1e-6): both far below 1e-6.
    np.testing.assert_allclose(fd, np.hstack([A, B]), atol=1e-6)
    return A, B


def discounted_lqr(A, B, Q, gamma):
    """X, K of max Σ γ^k −x_{k+1}ᵀ Q x_{k+1} (Eq. (3) on x_{k+1}, P = 0): with x_{k+1} = A x + B u
    the stage cost is xᵀ(AᵀQA)x + 2 xᵀ(AᵀQB)u + uᵀ(BᵀQB)u, so R = BᵀQB > 0 even with P = 0;
    discounting is the undiscounted DARE of (√γ A, √γ B). V(x) = −xᵀ X x, u = −K x."""
    Qs, Rs, S = A.T @ Q @ A, B.T @ Q @ B, A.T @ Q @ B
    X = scipy.linalg.solve_discrete_are(np.sqrt(gamma) * A, np.sqrt(gamma) * B, Qs, Rs, s=S)
    K = np.linalg.solve(Rs + gamma * B.T @ X @ B, gamma * B.T @ X @ A + S.T)
    return X, K


def test_lqr_solution_is_a_fixed_point_of_the_discounted_bellman_equation():
    # The reference itself: −xᵀXx = max_u [−(Ax+Bu)ᵀQ(Ax+Bu) − γ (Ax+Bu)ᵀX(Ax+Bu)], at u = −Kx.
    A, B = arm_linearisation()
    Q = np.diag([5.0, 0.1])
    X, K = discounted_lqr(A, B, Q, GAMMA)
    rng = np.random.default_rng(0)
    for x in rng.normal(size=(5, 2)):
        xn = (A - B @ K) @ x
        lhs = -x @ X @ x
        rhs = -xn @ Q @ xn - GAMMA * xn @ X @ xn
        assert lhs == pytest.approx(rhs, rel=1e-9)
        us = np.linspace(-3, 3, 601) + (-K @ x)[0]
        xns = (A @ x)[None] + us[:, None] * B[:, 0]
        q = -np.einsum("ij,jk,ik->i", xns, Q + GAMMA * X, xns)
        assert q.max() <= rhs + 1e-12


def test_oracle_matches_the_discounted_lqr_of_the_linearised_arm():
    """Grid [−0.6, 0.6] rad × [−6, 6] rad/s with 121 × 121 nodes (h = 0.01, 0.1), 61 actions
    over ±6 V (Δu = 0.2 V; the arm has 10 − 4.02 ≈ 6 V of margin above its holding voltage).

    Error bounds, from the setup alone (before any oracle result):

    - V* = −xᵀXx is concave, and the multilinear interpolant of a concave quadratic lies below
      it by at most (X₀₀h₀² + X₁₁h₁²)/4 (the cross term is bilinear, interpolated exactly);
    - a discrete action set loses at most c (Δu/2)² per step, c = Bᵀ(Q + γX)B the curvature of
      the Q-function in u;
    - both errors are one-sided and the Bellman operator is a monotone γ-contraction, so
      V* − ε_low ≤ V_h ≤ V* with ε_low = [γ (X₀₀h₀² + X₁₁h₁²)/4 + c (Δu/2)²]/(1 − γ), plus the
      VI tolerance's γ·tol/(1 − γ) on both sides;
    - the greedy action then satisfies c (u_h − u*)² ≤ γ (ε_low + ε_up), so
      |u_h − u*| ≤ √(γ (ε_low + ε_up)/c).

    The bounds hold where the edges' clamping is not felt: the test states (|δφ| ≤ 0.15 rad,
    |δω| ≤ 0.5 rad/s) lie in the central quarter, their LQR actions need ≤ 2.5 V (inside the
    ±6 V bounds), and the LQR closed loop from them stays within |δφ| ≤ 0.15, |δω| ≤ 1.5."""
    A, B = arm_linearisation()
    Q = np.diag([5.0, 0.1])
    X, K = discounted_lqr(A, B, Q, GAMMA)
    plant = LinearPlant(LinearConfig(a=tuple(A.ravel()), b=tuple(B[:, 0]),
                                     state_bound=(0.6, 6.0), u_max=6.0))
    reward = Quadratic(SetPointConfig(target=(0.0, 0.0), q=(5.0, 0.1), p=(0.0,)),
                       plant.state_spec, plant.action_spec)
    tol = 1e-9
    # The bounds below are for the one-step greedy policy (lookahead = 1) on the VI's actions,
    # refined continuously.
    oracle = build(plant, reward, points=(121, 121), actions=61, lookahead=1, search_actions=61,
                   refine=30, tolerance=tol)

    h = np.array([1.2 / 120, 12.0 / 120])
    du = 12.0 / 60
    c = float(B[:, 0] @ (Q + GAMMA * X) @ B[:, 0])
    eps_vi = GAMMA * tol / (1 - GAMMA)
    eps_low = (GAMMA * (X[0, 0] * h[0] ** 2 + X[1, 1] * h[1] ** 2) / 4
               + c * (du / 2) ** 2) / (1 - GAMMA) + eps_vi
    eps_up = eps_vi
    du_bound = np.sqrt(GAMMA * (eps_low + eps_up) / c)

    phis, omegas = np.linspace(-0.15, 0.15, 7), np.array([-0.5, 0.0, 0.5])
    xs = np.array([[p, w] for p in phis for w in omegas])
    # The premises of the bounds, for the LQR itself.
    u_lqr = -(xs @ K.T)
    assert np.abs(u_lqr).max() <= 2.5
    x = xs.copy()
    for _ in range(200):
        x = x @ (A - B @ K).T
        assert (np.abs(x[:, 0]) <= 0.15 + 1e-12).all() and (np.abs(x[:, 1]) <= 1.5).all()

    v_star = -np.einsum("ij,jk,ik->i", xs, X, xs)
    v_h = oracle.value(xs)
    err = v_h - v_star
    assert err.max() <= eps_up, f"oracle V above the LQR's by {err.max():.3g}"
    assert err.min() >= -eps_low, f"oracle V below the LQR's by {-err.min():.3g} > {eps_low:.3g}"
    u_h = oracle.act(xs, explore=False)
    gap = np.abs(u_h - u_lqr).max()
    assert gap <= du_bound, f"greedy action {gap:.3g} V from the LQR's (bound {du_bound:.3g})"
    # The two-step search: Q₂ = r + γ max Q₁ errs by γ times Q₁'s error (plus the inner
    # search's loss, c (2 Δu 0.618³⁰)² ≈ 1e-14), so the same action bound holds.
    two = build(plant, reward, points=(121, 121), actions=61, lookahead=2, search_actions=61,
                refine=30, tolerance=tol)
    gap2 = np.abs(two.act(xs, explore=False) - u_lqr).max()
    assert gap2 <= du_bound, f"two-step action {gap2:.3g} V from the LQR's"
    # At the target itself the LQR holds (u = 0) and V*(0) = 0.
    assert oracle.value(np.zeros((1, 2)))[0] == pytest.approx(0.0, abs=eps_low)
    assert abs(oracle.act(np.zeros((1, 2)), explore=False)[0, 0]) <= du_bound


# --- 1-D problems solved by hand -------------------------------------------------------------

def lattice_value(d: int) -> float:
    """−Σ_{k=0}^{d−1} γ^k (d − 1 − k): d unit steps towards 0 at full speed, r = −|x_{k+1}|."""
    return -sum(GAMMA ** k * (d - 1 - k) for k in range(d))


def test_lattice_integrator_value_and_policy_by_hand():
    # Nodes at the integers of [−10, 10] and actions {−1, 0, 1}: every transition lands on a
    # node, so the oracle's V is the exact optimum up to the VI tolerance (γ·tol/(1 − γ)).
    plant = Lattice(LatticeConfig())
    reward = Absolute(SetPointConfig(target=(0.0,), q=(1.0,), p=(0.0,)), plant.state_spec,
                      plant.action_spec)
    tol = 1e-10
    oracle = build(plant, reward, points=(21,), actions=3, search_actions=3, refine=8,
                   tolerance=tol)
    xs = np.arange(-10.0, 11.0)[:, None]
    expected = np.array([lattice_value(abs(int(v))) for v in xs[:, 0]])
    np.testing.assert_allclose(oracle.solution.V, expected, rtol=0, atol=GAMMA * tol / (1 - GAMMA))
    u = oracle.act(xs, explore=False)[:, 0]
    np.testing.assert_array_equal(u, -np.sign(xs[:, 0]))


def test_periodic_lattice_value_by_hand_across_the_seam():
    # 16 nodes on the circle, steps of one node, target π (node 0, the ±π seam): V depends on
    # the circular distance to the seam, so a wrong periodic index would show.
    plant = Lattice(LatticeConfig(periodic=True))
    reward = Absolute(SetPointConfig(target=(float(np.pi),), q=(1.0,), p=(0.0,)),
                      plant.state_spec, plant.action_spec)
    tol = 1e-10
    oracle = build(plant, reward, points=(16,), actions=3, search_actions=3, refine=0,
                   tolerance=tol)
    h = 2 * np.pi / 16
    dist = np.minimum(np.arange(16), 16 - np.arange(16))
    expected = np.array([h * lattice_value(int(d)) for d in dist])
    # Node positions are −π + i h, computed in floating point: transitions land within ~1e-15
    # of a node, so the interpolation adds ~1e-13 to the VI tolerance.
    np.testing.assert_allclose(oracle.solution.V, expected, rtol=0,
                               atol=GAMMA * tol / (1 - GAMMA) + 1e-12)
    # Greedy: from node 3 (x = −π + 3h) the seam is 3 steps down, from node 13 three steps up.
    x = np.array([[-np.pi + 3 * h], [-np.pi + 13 * h], [np.pi]])
    u = oracle.act(x, explore=False)[:, 0]
    np.testing.assert_allclose(u, [-h, h, 0.0])


def test_modified_policy_iteration_reaches_the_value_iteration_fixed_point():
    # Plain VI (evaluation_sweeps = 0) and MPI converge to the same discretised fixed point;
    # each is within γ·tol/(1 − γ) of it, so they differ by at most twice that.
    plant = Arm(ArmConfig())
    reward = Quadratic(SetPointConfig(), plant.state_spec, plant.action_spec)
    tol = 1e-8
    vi = build(plant, reward, points=(24, 25), actions=9, tolerance=tol, evaluation_sweeps=0)
    mpi = build(plant, reward, points=(24, 25), actions=9, tolerance=tol, evaluation_sweeps=20)
    assert vi.solution.info["evaluation_sweeps"] == 0
    assert mpi.solution.info["sweeps"] < vi.solution.info["sweeps"]
    np.testing.assert_allclose(mpi.solution.V, vi.solution.V, rtol=0,
                               atol=2 * GAMMA * tol / (1 - GAMMA))


# --- the contract: determinism, batch invariance, the runner -------------------------------

def test_registered_oracle_passes_the_contract_checker():
    checks.check_registered("learner", "oracle")


COARSE = dict(points=(32, 33), actions=11, search_actions=11, refine=4, tolerance=1e-7)
"""A coarse arm oracle (a second to solve, milliseconds to act) for the contract tests."""


def coarse_arm(reward_cls=Quadratic, **overrides):
    plant = Arm(ArmConfig())
    reward = reward_cls(SetPointConfig(), plant.state_spec, plant.action_spec)
    return plant, reward, build(plant, reward, **{**COARSE, **overrides})


def test_act_is_deterministic_batch_invariant_and_ignores_explore():
    _, _, oracle = coarse_arm()
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, 5), rng.uniform(-40, 40, 5)])
    x[0] = [np.pi, 0.0]
    x[1] = [-np.pi + 1e-12, 35.0]  # the seam, and beyond the ω extent (30): edge value
    x_in = x.copy()
    u = oracle.act(x, explore=False)
    assert np.array_equal(x, x_in) and not np.shares_memory(u, x)
    assert u.shape == (5, 1) and u.dtype == np.float64
    assert np.array_equal(u, oracle.act(x, explore=True))
    assert np.array_equal(u, oracle.act(x, explore=False))
    for i in range(5):
        assert np.array_equal(oracle.act(x[i:i + 1], explore=False)[0], u[i])
    assert (np.abs(u) <= 10.0).all()
    assert oracle.update(None) == {}


def test_refinement_never_scores_below_the_discrete_greedy_action():
    # The refined oracle's pick is the best discrete action or better under its own Q_ℓ, so it
    # scores at least as high as the discrete oracle's pick (one of the discrete actions).
    plant, reward, fine = coarse_arm(refine=8)
    _, _, discrete = coarse_arm(refine=0)
    rng = np.random.default_rng(4)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(-10, 10, 50)])
    q_fine = fine.q_values(x, fine.act(x, False))
    q_disc = fine.q_values(x, discrete.act(x, False))
    assert (q_fine >= q_disc).all()


def test_the_oracle_grid_runs_greedily_through_the_runner(monkeypatch):
    """The built-in grid: 3 rewards, 1 greedy trial; the runner passes plant= and calls act
    with explore=False. The test overrides the resolution to a coarse one (seconds)."""
    from bench.run import runner
    grid = Grid.load("engel2014-oracle")
    assert (grid.trials, grid.steps, grid.greedy_final) == (1, 100, True)
    cells = resolve_all(grid)
    assert [c.document["reward"]["name"] for c in cells] == ["quadratic", "absolute", "sqrt"]
    assert {c.document["learner"]["name"] for c in cells} == {"oracle"}

    flags = []
    original = Oracle.act

    def spy(self, x, explore):
        flags.append(explore)
        return original(self, x, explore)

    monkeypatch.setattr(Oracle, "act", spy)
    sections = {s: dict(t) for s, t in grid.sections.items()}
    sections["learner"].update(points=[32, 33], actions=11, search_actions=9, refine=3,
                               tolerance=1e-6)
    small = dataclasses.replace(grid, sections=sections, axes=())
    cell = resolve_all(small)[0]
    traj = runner.run(cell, [0, 1])
    assert flags and not any(flags)
    assert traj.states.shape == (2, 1, 101, 2)
    # Deterministic from x0 = [π, 0]: both experiments are the same trajectory.
    assert np.array_equal(traj.states[0], traj.states[1])
    assert not traj.diverged.any()


def test_rewardlab_run_of_an_oracle_grid_and_its_summary(tmp_path):
    """``rewardlab run`` end to end (in-process worker) on the built-in grid's three rewards at
    a coarse resolution, then the summary command on the stored results."""
    import io

    from bench import cli
    text = Grid.load("engel2014-oracle").source.replace(
        '[learner]\nname = "oracle"',
        '[learner]\nname = "oracle"\npoints = [32, 33]\nactions = 11\nsearch_actions = 9\n'
        'refine = 3\ntolerance = 1e-6')
    assert "points = [32, 33]" in text
    path = tmp_path / "oracle.toml"
    path.write_text(text)
    out = tmp_path / "results"
    assert cli.main(["run", str(path), "--out", str(out), "--workers", "1", "--log", "none",
                     "--progress", "none"]) == 0
    buf = io.StringIO()
    oracle_study.summary(out, "engel2014-oracle", out=buf)
    rows = [line for line in buf.getvalue().splitlines() if line.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["quadratic", "absolute", "sqrt"]
    assert all("32x33 x 11" in r for r in rows)
    assert [r.split("|")[-2].strip() for r in rows] == ["0.1416", "0.0452", "0.2492"]


def test_value_of_a_non_finite_state_is_nan_not_a_wild_read():
    _, _, oracle = coarse_arm()
    v = oracle.value(np.array([[np.nan, 0.0], [0.0, np.inf], [1.0, 2.0]]))
    assert np.isnan(v[:2]).all() and np.isfinite(v[2])


def test_convergence_command_prints_a_table_and_a_verdict(tmp_path):
    # Two tiny levels (the real table's levels take minutes): the format and the verdict line;
    # the command solves afresh (no disk cache) and leaves the environment as it was.
    import io
    out = io.StringIO()
    ok = oracle_study.convergence(rewards=["quadratic"], levels=["16x17x5", "24x25x7"],
                                searches=["1x5x2", "2x5x2"], level_search="1x5x2", out=out)
    text = out.getvalue()
    assert "| 16x17 x 5 |" in text and "| 24x25 x 7 |" in text
    assert "| 1 x 5 x 2 |" in text and "| 2 x 5 x 2 |" in text
    assert text.count("converged.") == 2
    assert ("NOT converged" in text) != ok
    assert oracle_cache.CACHE_ENV not in os.environ
    assert cache_files(tmp_path) == []


# --- the cache -------------------------------------------------------------------------------

def cache_files(tmp_path):
    return sorted((tmp_path / "xdg" / "rewardlab" / "oracle").glob("*.npz"))


def test_cache_in_memory_then_on_disk_then_invalidated(tmp_path):
    plant, reward, first = coarse_arm()
    assert first.solution.info["source"] == "computed"
    files = cache_files(tmp_path)
    assert len(files) == 1 and files[0].stem == first.solution.key
    _, _, again = coarse_arm()
    assert again.solution is first.solution  # in-process
    oracle_cache.clear_memory_cache()
    _, _, loaded = coarse_arm()
    assert loaded.solution.info["source"] == "disk"
    assert np.array_equal(loaded.solution.V, first.solution.V)
    x = np.array([[np.pi, 0.0], [1.0, -2.0]])
    assert np.array_equal(loaded.act(x, False), first.act(x, False))
    # A change of the oracle's, the reward's or the plant's config is another key.
    _, _, other = coarse_arm(actions=13)
    _, _, absolute = coarse_arm(reward_cls=Absolute)
    heavy = Arm(ArmConfig(M=0.06))
    heavier = build(heavy, Quadratic(SetPointConfig(), heavy.state_spec, heavy.action_spec),
                    **COARSE)
    keys = {first.solution.key, other.solution.key, absolute.solution.key,
            heavier.solution.key}
    assert len(keys) == 4 and len(cache_files(tmp_path)) == 4


def test_the_act_time_search_reuses_the_value_function():
    _, _, first = coarse_arm()
    _, _, other = coarse_arm(lookahead=1, search_actions=21, refine=0)
    assert other.solution is first.solution


def test_a_changed_plant_without_a_version_bump_misses_the_cache():
    plant, reward, first = coarse_arm()

    class Patched(Arm):  # same class name, VERSION and config; different numbers
        def step(self, x, u):
            return super().step(x, 0.99 * u)

    patched = Patched(ArmConfig())
    other = build(patched, reward, **COARSE)
    assert other.solution.key != first.solution.key


def test_a_corrupt_cache_file_is_recomputed(tmp_path):
    _, _, first = coarse_arm()
    path = cache_files(tmp_path)[0]
    path.write_bytes(b"not a zip file")
    oracle_cache.clear_memory_cache()
    _, _, again = coarse_arm()
    assert again.solution.info["source"] == "computed"
    assert np.array_equal(again.solution.V, first.solution.V)
    with np.load(path) as data:  # rewritten, whole
        assert json.loads(str(data["meta"]))["key"] == first.solution.key


def test_cache_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(oracle_cache.CACHE_ENV, "off")
    coarse_arm()
    assert cache_files(tmp_path) == []


# --- bad input -------------------------------------------------------------------------------

@pytest.mark.parametrize(("params", "match"), [
    ({"actions": 0}, "actions must be >= 2"),
    ({"actions": 1}, "actions must be >= 2"),
    ({"extent": [float("inf")]}, "finite"),
    ({"extent": [0.0]}, "extent must be finite and > 0"),
    ({"points": [1, 10]}, "points must be >= 2"),
    ({"gamma": 1.0}, "gamma must be in"),
    ({"tolerance": 0.0}, "tolerance must be finite and > 0"),
    ({"refine": -1}, "refine must be >= 0"),
    ({"lookahead": 0}, "lookahead must be 1, 2 or 3"),
    ({"search_actions": 1}, "search_actions must be >= 2"),
])
def test_bad_config_is_a_one_line_config_error(params, match):
    with pytest.raises(ConfigError, match=match) as err:
        bconfig.build(OracleConfig, params, "learner oracle")
    assert "\n" not in str(err.value)


def test_bad_setups_are_one_line_errors():
    plant = Arm(ArmConfig())
    reward = Quadratic(SetPointConfig(), plant.state_spec, plant.action_spec)
    cfg = OracleConfig(points=(8, 9), actions=3)
    with pytest.raises(ConfigError, match="needs the plant"):
        Oracle(cfg, plant.state_spec, plant.action_spec, [], [], reward)
    with pytest.raises(ConfigError, match="points has 3 entries"):
        build(plant, reward, points=(8, 9, 10))
    with pytest.raises(ConfigError, match="extent has 2 entries"):
        build(plant, reward, points=(8, 9), extent=(30.0, 40.0))
    with pytest.raises(ConfigError, match="more than"):
        build(plant, reward, points=(3000, 3001), actions=41)
    from plants.unicycle import Unicycle
    uni = Unicycle(Unicycle.Config())
    with pytest.raises(ConfigError, match="events or observations") as err:
        Oracle(cfg, uni.state_spec, uni.action_spec, [], [], reward, plant=uni)
    assert "\n" not in str(err.value)


def test_non_convergence_is_reported():
    plant = Arm(ArmConfig())
    reward = Quadratic(SetPointConfig(), plant.state_spec, plant.action_spec)
    with pytest.raises(RewardlabError, match="did not converge in 2 sweeps"):
        build(plant, reward, points=(8, 9), actions=3, max_sweeps=2, evaluation_sweeps=0)
