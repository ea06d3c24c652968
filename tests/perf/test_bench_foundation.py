"""pytest-benchmark benchmarks of the harness (run: pytest tests/perf --benchmark-enable)."""

import numpy as np

from bench.plan import registry
from bench.plan.grid import Grid, resolve_all
from bench.run import runner


def test_bench_arm_step_batch_50(benchmark):
    P = registry.load("plant", "arm")
    plant = P(P.Config())
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, 50), rng.normal(0, 5, 50)])
    u = rng.uniform(-10, 10, (50, 1))
    out = benchmark(plant.step, x, u)
    assert out.shape == (50, 2) and np.isfinite(out).all()


def test_bench_runner_fixed_learner(benchmark):
    """One cell of the engel2014 grid with the fixed learner: 50 seeds x 5 trials x 100 steps."""
    grid = Grid.load("engel2014").with_overrides(trials=5)
    cell = resolve_all(grid)[0]
    for sec in ("learner",):
        cell.document[sec] = {"name": "fixed", "version": "1",
                              "config": cell.document[sec]["config"]
                              if cell.document[sec]["name"] == "fixed" else {}}
    traj = benchmark(runner.run, cell, range(50))
    assert traj.states.shape == (50, 5, 101, 2)


def test_bench_engel2014_cell_mlac_few_trials(benchmark):
    """The whole engel2014 quadratic cell (MLAC, 50 seeds in one batch) with 5 trials."""
    grid = Grid.load("engel2014").with_overrides(trials=5)
    cell = resolve_all(grid)[0]
    assert cell.document["learner"]["name"] == "mlac"
    traj = benchmark.pedantic(runner.run, args=(cell, range(50)), rounds=3, iterations=1,
                              warmup_rounds=1)
    assert traj.states.shape == (50, 5, 101, 2) and not traj.diverged.any()
