"""MLAC and SAC learners: protocol, configs, batch invariance, the greedy final trial, learning.

The tests drive plant + reward + learner with their own small loop (act → step → reward →
update), the order the runner uses.
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

from bench import config as bconfig
from bench.plan.seeding import Role, generators
from bench.types import Learner, Transition
from learners.mlac import Mlac, MlacConfig
from learners.sac import GaussianStream, Sac, SacConfig
from plants.arm import Arm, ArmConfig
from rewards.arm import Quadratic, SetPointConfig

LEARNERS = {"mlac": Mlac, "sac": Sac}
# Small memories: full within the first trials (replacement by score happens), yet large
# enough relative to K for the neighbour search's blocked prefilter to be used.
SMALL = dict(actor_size=450, critic_size=250)
SMALL_MODEL = dict(model_size=40)


def make(name: str, seeds, base_seed: int = 0, **overrides):
    cls = LEARNERS[name]
    plant = Arm(ArmConfig())
    reward = Quadratic(SetPointConfig(), plant.state_spec, plant.action_spec)
    cfg = dataclasses.replace(cls.Config(), **overrides)
    learner = cls(cfg, plant.state_spec, plant.action_spec,
                  generators(base_seed, seeds, Role.LEARNER_EXPLORE),
                  generators(base_seed, seeds, Role.LEARNER_INIT), reward)
    return plant, reward, learner


def small(name: str) -> dict:
    return {**SMALL, **(SMALL_MODEL if name == "mlac" else {})}


def run(plant, reward, learner, trials: int, steps: int = 100, greedy_last: bool = True,
        start: int = 0):
    """Trials of the runner's loop; returns states, actions, rewards (B, trials, ...) and the
    stacked diagnostics."""
    B = learner.batch
    xs, us, rs, diags = [], [], [], []
    for j in range(start, start + trials):
        explore = not (greedy_last and j == start + trials - 1)
        learner.reset_trial(j, explore)
        x = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
        active = np.ones(B, dtype=bool)
        tx, tu, tr, td = [x], [], [], []
        for k in range(steps):
            u = learner.act(x, explore)
            assert u.shape == (B, 1) and u.dtype == np.float64
            xn = plant.step(x, u)
            r = reward(x, u, xn)
            d = learner.update(Transition(x, u, r, xn, k, j, explore, active))
            tx.append(xn)
            tu.append(u)
            tr.append(r)
            td.append(d)
            x = xn
        xs.append(np.stack(tx, 1))
        us.append(np.stack(tu, 1))
        rs.append(np.stack(tr, 1))
        diags.append({key: np.stack([d[key] for d in td], 1) for key in td[0]})
    return (np.stack(xs, 1), np.stack(us, 1), np.stack(rs, 1),
            {key: np.stack([d[key] for d in diags], 1) for key in diags[0]})


def memories(learner):
    llrs = [learner.actor, learner.critic] + ([learner.model] if hasattr(learner, "model")
                                              else [])
    return [(llr.X.copy(), llr.Y.copy(), llr.score.copy(), llr.trace.copy(), llr.fill.copy(),
             llr.last.copy()) for llr in llrs]


# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_protocol_and_version(name):
    _, _, learner = make(name, [0, 1])
    assert isinstance(learner, Learner)
    assert LEARNERS[name].VERSION == "2"
    assert LEARNERS[name].Config is (MlacConfig if name == "mlac" else SacConfig)


@pytest.mark.parametrize("cls", [MlacConfig, SacConfig])
def test_config_fields_are_typed_documented_and_buildable(cls):
    allowed = (float, int, bool, str)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        assert (t in allowed or typing.get_origin(t) is typing.Literal
                or t == tuple[float, ...]), f.name
    # every default survives the config machinery (TOML ints for floats too)
    params = {f.name: (int(v) if isinstance(v, float) and v == int(v) else v)
              for f in dataclasses.fields(cls)
              for v in [getattr(cls(), f.name)]}
    params = {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}
    assert bconfig.build(cls, params, "learner") == cls()
    assert [n for n, _, _ in bconfig.describe_fields(cls)] == bconfig.field_names(cls)
    # each field has a docstring citing its source
    import inspect
    src = inspect.getsource(cls)
    for f in dataclasses.fields(cls) if cls is SacConfig else [
            f for f in dataclasses.fields(cls) if f.name not in bconfig.field_names(SacConfig)]:
        after = src.split(f"    {f.name}:", 1)[1]
        doc = after.split('"""')[1]
        assert "spec" in doc or "libacrl" in doc or ".cpp" in doc, f.name


def test_defaults_are_the_spec_table():
    c = MlacConfig()
    assert (c.gamma, c.sigma, c.explore_every) == (0.97, 1.0, 1)
    assert (c.actor_size, c.actor_neighbours, c.actor_alpha, c.actor_lambda) == (2000, 25, .05, 0)
    assert (c.critic_size, c.critic_neighbours, c.critic_alpha, c.critic_lambda) == (
        2000, 15, .3, .65)
    assert (c.model_size, c.model_neighbours, c.model_alpha, c.model_lambda) == (100, 10, 0, 0)
    assert c.actor_robust and c.critic_robust and not c.model_robust
    assert (c.actor_score, c.critic_score, c.model_score) == ("distance", "distance", "misfit")
    assert c.state_weights == (1.0, 0.1) and c.model_weights == (1.0, 0.1, 1.0)
    assert c.saturation_guard == 0.92
    _, _, m = make("mlac", [0])
    assert m.actor.spec.wrap == (True, False) and m.model.spec.wrap == ()
    assert m.actor.spec.low == (-10.0,) and m.actor.spec.high == (10.0,)
    assert m.critic.spec.trace_decay == pytest.approx(0.97 * 0.65)
    assert m.actor.spec.trace_decay == 0.0


def test_noise_stream_is_per_row_and_batch_free():
    rngs = generators(5, range(4), Role.LEARNER_EXPLORE)
    s = GaussianStream(rngs, 1, block=7)
    draws = np.stack([s.draw() for _ in range(20)], 1)          # crosses block borders
    for i in range(4):
        g = generators(5, [i], Role.LEARNER_EXPLORE)[0]
        np.testing.assert_array_equal(draws[i, :, 0], [g.standard_normal() for _ in range(20)])


# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_batch_of_50_equals_single_seed_runs_bit_for_bit(name):
    """Row i of a B = 50 run is the B = 1 run of seed i: trajectories, diagnostics, memories
    (small memories, so that replacement by score happens; the last trial is greedy)."""
    trials = 6
    plant, reward, big = make(name, range(50), base_seed=3, **small(name))
    bx, bu, br, bd = run(plant, reward, big, trials)
    assert np.all(big.actor.fill == 450) and np.all(big.critic.fill == 250)
    big_mem = memories(big)
    for i in (0, 17, 49):
        plant, reward, one = make(name, [i], base_seed=3, **small(name))
        x, u, r, d = run(plant, reward, one, trials)
        np.testing.assert_array_equal(x[0], bx[i])
        np.testing.assert_array_equal(u[0], bu[i])
        np.testing.assert_array_equal(r[0], br[i])
        assert d.keys() == bd.keys()
        for key in d:
            np.testing.assert_array_equal(d[key][0], bd[key][i], err_msg=key)
        for one_llr, big_llr in zip(memories(one), big_mem):
            for a, b in zip(one_llr, big_llr):
                np.testing.assert_array_equal(a[0], b[i])
    # rows really differ (the noise is per seed)
    assert not np.array_equal(bu[0], bu[1])


@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_final_trial_is_greedy(name):
    plant, reward, learner = make(name, range(6), **small(name))
    run(plant, reward, learner, 3, greedy_last=False)
    B = learner.batch
    learner.reset_trial(3, False)                          # (clears the traces)
    actor_before = memories(learner)[0]
    critic_before = memories(learner)[1]
    noise_state = [g.bit_generator.state for g in learner._noise._rngs]
    noise_pos = learner._noise._pos
    # greedy trial, checking every action against the actor's own output
    x = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
    for k in range(100):
        u_pol = np.clip(learner.actor.query(x).output, -10, 10)
        u = learner.act(x, False)
        np.testing.assert_array_equal(u, u_pol)
        xn = plant.step(x, u)
        learner.update(Transition(x, u, reward(x, u, xn), xn, k, 3, False, np.ones(B, bool)))
        x = xn
    for a, b in zip(memories(learner)[0], actor_before):
        np.testing.assert_array_equal(a, b)
    assert [g.bit_generator.state for g in learner._noise._rngs] == noise_state
    assert learner._noise._pos == noise_pos
    # the critic (and the model) keep learning
    assert not np.array_equal(memories(learner)[1][1], critic_before[1])


def test_explore_every_third_step():
    plant, reward, learner = make("sac", range(3), explore_every=3)
    B = 3
    learner.reset_trial(0, True)
    x = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
    for k in range(9):
        u_pol = np.clip(learner.actor.query(x).output, -10, 10)
        u = learner.act(x, True)
        assert np.array_equal(u, u_pol) == (k % 3 != 0)
        xn = plant.step(x, u)
        learner.update(Transition(x, u, reward(x, u, xn), xn, k, 0, True, np.ones(B, bool)))
        x = xn


@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_inactive_rows_are_left_unchanged(name):
    plant, reward, learner = make(name, range(4), **small(name))
    run(plant, reward, learner, 1, greedy_last=False)
    B = 4
    active = np.array([True, False, True, False])
    learner.reset_trial(1, True)
    before = memories(learner)
    x = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
    for k in range(20):
        u = learner.act(x, True)
        xn = plant.step(x, u)
        xn[~active] = np.nan                               # diverged rows
        learner.update(Transition(x, u, reward(x, u, xn), xn, k, 1, True, active))
        x = xn
    for llr_after, llr_before in zip(memories(learner), before):
        for a, b in zip(llr_after, llr_before):
            np.testing.assert_array_equal(a[~active], b[~active])
            assert not np.array_equal(a[active], b[active]) or a.dtype == np.int64


def test_mlac_diagnostics():
    plant, reward, learner = make("mlac", range(3), **small("mlac"))
    x, u, r, d = run(plant, reward, learner, 2, greedy_last=False)
    assert set(d) == {"td_error", "value", "model_error", "actor_gradient"}
    for v in d.values():
        assert v.shape == (3, 2, 100) and np.all(np.isfinite(v))
    # the model's one-step error falls once it has samples (trial 2 vs trial 1)
    err = d["model_error"]
    assert np.median(err[:, 1]) < np.median(err[:, 0, 10:])


def test_model_learns_the_unwrapped_next_state_across_the_seam():
    plant, reward, learner = make("mlac", [0, 1], **small("mlac"))
    run(plant, reward, learner, 1, greedy_last=False)
    learner.reset_trial(1, True)
    x = np.array([[np.pi - 0.01, 6.0], [-np.pi + 0.02, -6.0]])
    u = learner.act(x, True)
    xn = np.array([[-np.pi + 0.09, 6.1], [np.pi - 0.1, -6.1]])     # wrapped by the plant
    d = learner.update(Transition(x, u, reward(x, u, xn), xn, 0, 1, True, np.ones(2, bool)))
    m = learner.model
    for b in range(2):
        slot = m.last[b]
        np.testing.assert_array_equal(m.X[b, slot], np.concatenate([x[b], u[b]]))
        expected = [x[b, 0] + (0.1 if b == 0 else -0.12), xn[b, 1]]
        np.testing.assert_allclose(m.Y[b, slot], expected, atol=1e-12)
    assert np.all(np.isfinite(d["model_error"]))


def test_saturation_guard_zeroes_the_model_gradient():
    plant, reward, learner = make("mlac", [0, 1])
    x = np.array([[1.0, 0.5], [1.0, 0.5]])
    rng = np.random.default_rng(0)
    # a model that is exactly linear: x' = x + 0.1 u (per output), around x
    m = learner.model
    for i in range(20):
        xi = x[0] + rng.uniform(-0.2, 0.2, 2)
        ui = rng.uniform(-10, 10)
        m.X[:, i] = [xi[0], xi[1], ui]
        m.Y[:, i] = xi + 0.1 * ui
    m.fill[:] = 20
    c = learner.critic
    for i in range(20):                                    # V = 2 φ − ω: ∇V = (2, −1)
        xi = x[0] + rng.uniform(-3, 3, 2)
        c.X[:, i] = xi
        c.Y[:, i, 0] = 2 * xi[0] - xi[1]
    c.fill[:] = 20
    learner.reset_trial(0, True)
    learner._x_act = x.copy()
    state = learner._state
    state.u_pol[...] = [[2.0], [9.5]]                      # 9.5 > 0.92 · 10: guarded
    state.du[...] = 0.0
    u = state.u_pol.copy()
    d = learner.update(Transition(x, u, np.zeros(2), plant.step(x, u), 0, 0, True,
                                  np.ones(2, bool)))
    g = d["actor_gradient"]
    np.testing.assert_allclose(g[0], 0.97 * (2 * 0.1 - 1 * 0.1), rtol=1e-9)
    assert g[1] == 0.0


@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_learning_improves_the_return(name):
    """10 seeds, 30 trials (the 30th greedy), quadratic reward. Trial 1 is the exploring
    start; the do-nothing return (u ≡ 0: the arm hangs at π the whole trial) is the yardstick.
    Criterion: the mean return of trials 26–30 beats trial 1's and is better than half the
    do-nothing return; at least 8 of 10 seeds improve on their own trial 1; the greedy trial's
    median is better than half the do-nothing return, too."""
    plant, reward, learner = make(name, range(10))
    _, _, r, _ = run(plant, reward, learner, 30)
    returns = r.sum(axis=2)                                   # (10, 30)
    x = plant.initial_state(generators(0, range(1), Role.PLANT_INIT))
    nothing = 0.0
    for _ in range(100):
        xn = plant.step(x, np.zeros((1, 1)))
        nothing += reward(x, np.zeros((1, 1)), xn)[0]
        x = xn
    assert nothing == pytest.approx(-100 * 5 * (np.pi / 2) ** 2, rel=1e-3)
    late = returns[:, 25:].mean(axis=1)
    assert late.mean() > returns[:, 0].mean()
    assert late.mean() > 0.5 * nothing
    assert np.sum(late > returns[:, 0]) >= 8
    assert np.median(returns[:, -1]) > 0.5 * nothing
