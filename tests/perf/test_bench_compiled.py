"""Benchmarks of the compiled trial loops (``bench.run.compiled``), the path the runner takes for
engel2014 (MLAC on the arm) and shaping (the tile-coded actor-critics on the unicycle).

Run with ``pytest tests/perf --benchmark-enable``; ``python -m bench.perf`` prints the same
loops' experiment-steps per second.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.perf.throughput import compiled, run_compiled
from bench.plan.grid import Grid, resolve_all
from bench.run import runner

B = 4


@pytest.mark.parametrize("name", ["mlac"])
def test_bench_compiled_trial_b4_full_memories(benchmark, name):
    """One trial of 100 steps of B = 4 MLAC experiments whose memories are full (the
    engel2014 learner; SAC's memories are not filled by a bounded warm-up)."""
    plant, _, learner, found = compiled(name, B)
    full = (learner.actor.spec.capacity, learner.critic.spec.capacity)
    while learner.actor.fill.min() < full[0] or learner.critic.fill.min() < full[1]:
        run_compiled(plant, found, B, 1, 100)

    benchmark.pedantic(run_compiled, args=(plant, found, B, 1, 100), rounds=15,
                       warmup_rounds=1)
    assert np.all(learner.actor.fill == full[0])


def test_bench_shaping_cell_compiled_2_seeds(benchmark):
    """The shaped-reward differential actor-critic cell of shaping, 2 seeds x 5 blocks of
    1000 steps, through runner.run (the compiled loop; no files)."""
    grid = Grid.load("shaping").with_overrides(trials=5, experiments=2)
    cell = next(c for c in resolve_all(grid) if "shaped" in c.label
                and "differential" in c.label)
    traj = benchmark.pedantic(runner.run, args=(cell, [0, 1]), rounds=5, warmup_rounds=1)
    assert traj.states.shape == (2, 5, 1001, 6) and not traj.diverged.any()
