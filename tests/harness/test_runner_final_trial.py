"""``Trajectories.final_trial`` / ``spread_final``: what a worker sends for --log final."""

from __future__ import annotations

import numpy as np
import pytest

from bench.plan.grid import Grid, resolve_all
from bench.run.runner import run


def test_spread_final_reads_as_the_final_trial_and_keeps_the_per_trial_arrays():
    grid = Grid.load("smoke").with_overrides(experiments=2, trials=4, steps=5)
    traj = run(resolve_all(grid)[0], [0, 1])
    small = traj.final_trial()
    assert small.states.shape[1] == 1 and small.actions.shape[1] == 1
    wide = small.spread_final()
    T = traj.returns.shape[1]
    for name in ("states", "actions", "rewards"):
        full, spread = getattr(traj, name), getattr(wide, name)
        assert spread.shape == full.shape
        np.testing.assert_array_equal(spread[:, T - 1], full[:, T - 1])
        with pytest.raises(ValueError):
            spread[0, 0] = 0.0                       # views: nothing can write through them
    for k, v in traj.components.items():
        np.testing.assert_array_equal(wide.components[k][:, T - 1], v[:, T - 1])
    np.testing.assert_array_equal(wide.returns, traj.returns)
    np.testing.assert_array_equal(wide.discounted, traj.discounted)
    for k, v in traj.diagnostics.items():
        np.testing.assert_array_equal(wide.diagnostics[k], v)


def test_pickled_spread_trajectories_travel_as_the_final_trial():
    import pickle
    grid = Grid.load("smoke").with_overrides(experiments=2, trials=30, steps=50)
    traj = run(resolve_all(grid)[0], [0, 1])
    wide = traj.final_trial().spread_final()
    data = pickle.dumps(wide)
    assert len(data) < len(pickle.dumps(traj)) / 10
    back = pickle.loads(data)
    assert back.states.strides[1] == 0
    for name in ("states", "actions", "rewards", "returns", "discounted", "seeds"):
        np.testing.assert_array_equal(getattr(back, name), getattr(wide, name))
    full = pickle.loads(pickle.dumps(traj))
    for name in ("states", "actions", "rewards", "returns"):
        np.testing.assert_array_equal(getattr(full, name), getattr(traj, name))
    assert full.info == traj.info and full.components.keys() == traj.components.keys()
