"""Benchmarks: one batched LLR query and one batched MLAC / SAC step, B = 50, full memories.

Run with ``pytest tests/perf --benchmark-enable`` (the project's default disables benchmarks,
so a plain test run executes each once as a smoke test). The throughput target of the issue
is ``python -m bench.perf``'s number, which includes the plant and reward.

Memories are filled with plausible samples: states from the arm driven by random actions,
the actor's outputs random in the bounds, the critic's a smooth function of the state, the
model's the simulated next states.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.perf.throughput import build
from bench.plan.seeding import Role, generators
from bench.types import Transition, wrap_angle
from learners.llr import LLR, LLRSpec

B = 50


def _trajectories(plant, steps: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, u, x_next) of shape (B, steps, ·) from the arm under random actions, restarted at
    x0 every 100 steps."""
    xs, us, xns = [], [], []
    x0 = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
    x = x0
    for k in range(steps):
        if k % 100 == 0:
            x = x0
        u = rng.uniform(-10, 10, (B, 1))
        xn = plant.step(x, u)
        xs.append(x)
        us.append(u)
        xns.append(xn)
        x = xn
    return np.stack(xs, 1), np.stack(us, 1), np.stack(xns, 1)


def _fill(llr: LLR, inputs: np.ndarray, outputs: np.ndarray, rng) -> None:
    n = llr.spec.capacity
    llr.X[:] = inputs[:, :n]
    llr.Y[:] = outputs[:, :n]
    llr.score[:] = rng.uniform(0, 1, llr.score.shape)
    llr.fill[:] = n
    llr.last[:] = n - 1


def _filled(name: str):
    rng = np.random.default_rng(0)
    plant, reward, learner = build(name, B)
    x, u, xn = _trajectories(plant, 2000, rng)
    _fill(learner.actor, x, rng.uniform(-10, 10, u.shape), rng)
    err = wrap_angle(x[..., :1] - np.pi / 2)
    _fill(learner.critic, x, -(5 * err ** 2 + 0.1 * x[..., 1:] ** 2) * 10, rng)
    if name == "mlac":
        xu = np.concatenate([x, u], axis=2)
        unw = xn.copy()
        unw[..., 0] = x[..., 0] + wrap_angle(xn[..., 0] - x[..., 0])
        _fill(learner.model, xu[:, ::20], unw[:, ::20], rng)
    return plant, reward, learner, x


def test_bench_llr_query_b50_n2000_k25(benchmark):
    rng = np.random.default_rng(1)
    spec = LLRSpec(in_dim=2, out_dim=1, capacity=2000, neighbours=25, weights=(1.0, 0.1),
                   wrap=(True, False), robust=True, low=(-10.0,), high=(10.0,), alpha=0.05)
    llr = LLR(spec, B)
    llr.X[..., 0] = rng.uniform(-np.pi, np.pi, (B, 2000))
    llr.X[..., 1] = rng.uniform(-20, 20, (B, 2000))
    llr.Y[:] = rng.uniform(-10, 10, llr.Y.shape)
    llr.fill[:] = 2000
    q = np.column_stack([rng.uniform(-np.pi, np.pi, B), rng.uniform(-20, 20, B)])
    out = llr.query(q)
    res = benchmark(llr.query, q, out)
    assert res.output.shape == (B, 1) and np.all(np.isfinite(res.output))


@pytest.mark.parametrize("name", ["mlac", "sac"])
def test_bench_learner_step_b50_full_memories(benchmark, name):
    """One batched step: act, plant step, reward, update (all memories full)."""
    plant, reward, learner, states = _filled(name)
    learner.reset_trial(0, True)
    active = np.ones(B, dtype=bool)
    counter = iter(range(10**9))

    def step():
        k = next(counter)
        x = np.ascontiguousarray(states[:, (37 * k) % states.shape[1]])
        u = learner.act(x, True)
        xn = plant.step(x, u)
        r = reward(x, u, xn)
        return learner.update(Transition(x, u, r, xn, k % 100, 0, True, active))

    diag = benchmark(step)
    assert np.all(np.isfinite(diag["td_error"]))
    assert np.all(learner.actor.fill == 2000) and np.all(learner.critic.fill == 2000)
