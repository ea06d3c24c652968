"""The runner: batch invariance, divergence, error records, trial records."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.plan import registry
from bench.plan.grid import Grid, resolve_all
from bench.plan.validate import PLAN_MAX_CHUNKS
from bench.run import runner
from bench.run.executor import MIN_TAIL_JOB, plan, run_grid
from bench.run.jobs import Job
from bench.store import results as store
from learners.uniform import UniformRandom
from plants.arm import Arm
from rewards.arm import Absolute

GRID = """
name = "rt"
seed = 11
experiments = 5
trials = 3
steps = 20
discount = 0.9
[plant]
name = "arm"
[learner]
name = "random"
[reward]
name = "absolute"
"""


def cell(text=GRID):
    return resolve_all(Grid.parse(text))[0]


def test_batch_grouping_never_changes_a_row():
    c = cell()
    whole = runner.run(c, [0, 1, 2, 3, 4])
    for i in range(5):
        one = runner.run(c, [i])
        assert np.array_equal(one.states[0], whole.states[i])
        assert np.array_equal(one.actions[0], whole.actions[i])
        assert np.array_equal(one.rewards[0], whole.rewards[i])
    pair = runner.run(c, [3, 1])
    assert np.array_equal(pair.states[0], whole.states[3])


def test_trial_records_are_the_sums_of_the_step_rewards():
    t = runner.run(cell(), [0, 1])
    assert np.array_equal(t.returns, t.rewards.sum(axis=2))
    disc = (t.rewards * 0.9 ** np.arange(20)).sum(axis=2)
    assert np.allclose(t.discounted, disc)
    assert np.allclose(sum(t.components.values()), t.rewards)
    # x_{k+1} = plant.step(x_k, u_k) along the stored trajectory
    P = registry.load("plant", "arm")
    p = P(P.Config())
    assert np.array_equal(p.step(t.states[:, 1, 4], t.actions[:, 1, 4]), t.states[:, 1, 5])


class NanLearner(UniformRandom):
    """Returns NaN for odd seeds from trial 1, step 7 on."""

    def __init__(self, config, ss, aspec, rngs, init_rngs, reward=None):
        super().__init__(config, ss, aspec, rngs, init_rngs, reward)
        self.odd = np.array([g.integers(0, 2) for g in init_rngs]) == 1
        self.trial = 0

    def reset_trial(self, trial, explore):
        self.trial, self.k = trial, 0

    def act(self, x, explore):
        u = super().act(x, explore)
        if self.trial >= 1 and self.k >= 7:
            u[self.odd] = np.nan
        self.k += 1
        return u


class RaisingLearner(UniformRandom):
    def act(self, x, explore):
        raise RuntimeError("boom")


class ColumnPlant(Arm):
    """Returns x_{k+1} as (B, 1): numpy would broadcast it into the stored (B, 2) states."""

    def step(self, x, u):
        return super().step(x, u)[:, :1].copy()


class Float32Reward(Absolute):
    def __call__(self, x, u, x_next, events=None):
        return super().__call__(x, u, x_next, events).astype(np.float32)


class RowsLearner(UniformRandom):
    def update(self, transition):
        return {"bad": np.zeros((transition.x.shape[0], 1))}


@pytest.fixture
def fake_plugins(monkeypatch):
    monkeypatch.setitem(registry._cache, ("learner", "nan_test"), NanLearner)
    monkeypatch.setitem(registry._cache, ("learner", "raise_test"), RaisingLearner)
    monkeypatch.setitem(registry._cache, ("plant", "column_test"), ColumnPlant)
    monkeypatch.setitem(registry._cache, ("reward", "f32_test"), Float32Reward)
    monkeypatch.setitem(registry._cache, ("learner", "rows_test"), RowsLearner)


@pytest.mark.parametrize("axis, bad, message", [
    ("plant.name", "column_test", "plant.step has shape (5, 1), expected (5, 2)"),
    ("reward.name", "f32_test", "reward has dtype float32, expected float64"),
    ("learner.name", "rows_test", "learner.update diagnostics['bad'] has shape (5, 1)"),
])
def test_a_plugin_output_of_the_wrong_shape_is_that_cells_error_record(fake_plugins, tmp_path,
                                                                        axis, bad, message):
    good = {"plant.name": "arm", "reward.name": "absolute", "learner.name": "random"}[axis]
    text = GRID + f'[grid]\n{axis} = ["{bad}", "{good}"]\n'
    summary = run_grid(Grid.parse(text), tmp_path, workers=1, progress="none")
    broken, healthy = summary.cells
    assert message in summary.errors[broken.key][0]["error"]
    assert not list((tmp_path / "rt" / broken.key).glob("seeds/*.parquet"))
    assert healthy.key not in summary.errors
    assert store.completed_seeds(tmp_path / "rt" / healthy.key) == set(range(5))


def test_diverged_seed_is_marked_and_stops_others_go_on(fake_plugins):
    c = cell(GRID.replace('"random"', '"nan_test"'))
    t = runner.run(c, [0, 1, 2, 3, 4])
    ref = runner.run(cell(), [0, 1, 2, 3, 4])
    odd = t.diverged
    assert odd.any() and not odd.all()
    assert (t.diverged_trial[odd] == 1).all()
    assert np.isnan(t.returns[odd, 1:]).all() and np.isfinite(t.returns[odd, 0]).all()
    assert np.array_equal(t.states[~odd], ref.states[~odd])  # the others are untouched


def test_a_job_that_raises_is_an_error_record_and_the_grid_goes_on(fake_plugins, tmp_path):
    text = GRID + '[grid]\nlearner.name = ["raise_test", "random"]\n'
    summary = run_grid(Grid.parse(text), tmp_path, workers=1, progress="none")
    assert summary.failed
    bad, good = summary.cells
    assert "boom" in summary.errors[bad.key][0]["error"]
    assert (tmp_path / "rt" / bad.key / "errors.json").is_file()
    assert store.completed_seeds(tmp_path / "rt" / good.key) == set(range(5))


def test_stored_trajectories_round_trip(tmp_path):
    g = Grid.parse(GRID)
    run_grid(g, tmp_path, workers=1, progress="none")
    c = resolve_all(g)[0]
    back = store.load_trajectories(tmp_path / "rt" / c.key)
    ref = runner.run(c, range(5))
    for name in ("states", "actions", "rewards", "returns", "discounted", "diverged_trial"):
        assert np.array_equal(getattr(back, name), getattr(ref, name)), name
    assert back.info["dt"] == 0.02 and back.info["state_names"] == ["phi", "omega"]


def test_planner_keeps_workers_busy():
    jobs = plan({0: list(range(50)), 1: list(range(50)), 2: list(range(50))}, workers=2)
    sizes = sorted(len(j.seeds) for j in jobs)
    assert sum(sizes) == 150 and len(jobs) % 2 == 0
    assert plan({0: [1, 2, 3]}, workers=1) == [Job(0, (1, 2, 3))]
    seeds = sorted(s for j in plan({0: list(range(7))}, workers=3) for s in j.seeds)
    assert seeds == list(range(7))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 60), min_size=1, max_size=6), st.integers(1, 6))
def test_plan_covers_every_seed_once_and_its_tail_shrinks(sizes, workers):
    missing = {c: list(range(100 * c, 100 * c + n)) for c, n in enumerate(sizes)}
    jobs = plan(missing, workers)
    for c, seeds in missing.items():   # each seed exactly once, in its own cell's jobs
        assert sorted(s for j in jobs if j.cell == c for s in j.seeds) == seeds
    assert all(j.seeds and list(j.seeds) == sorted(j.seeds) for j in jobs)
    assert all(j.seeds == tuple(range(j.seeds[0], j.seeds[-1] + 1)) for j in jobs)
    if not jobs:
        return
    # the largest job is the equal split's chunk (what the memory checks assume): at least
    # a cell's seeds over validate.PLAN_MAX_CHUNKS
    assert max(len(j.seeds) for j in jobs) >= -(-max(sizes) // PLAN_MAX_CHUNKS)
    if workers > 1 and len(jobs) > workers:   # the last round: halves of the largest, or small
        largest = max(len(j.seeds) for j in jobs)
        assert all(len(j.seeds) < 2 * MIN_TAIL_JOB or 2 * len(j.seeds) <= largest + 1
                   for j in jobs[-workers:])


def test_the_tail_of_the_engel2014_plan_ends_in_small_jobs():
    jobs = plan({0: list(range(50)), 1: list(range(50)), 2: list(range(50))}, workers=2)
    sizes = [len(j.seeds) for j in jobs]
    assert sizes[:4] == [25, 25, 25, 25] and max(sizes[-2:]) < 2 * MIN_TAIL_JOB
    assert sizes == sorted(sizes, reverse=True)


def test_continuing_schedule_does_not_reset_between_trials():
    t = runner.run(cell(GRID.replace("discount = 0.9", "discount = 0.9\ncontinuing = true")),
                   [0, 1])
    assert np.array_equal(t.states[:, 1, 0], t.states[:, 0, -1])
    assert np.array_equal(t.states[:, 2, 0], t.states[:, 1, -1])
    episodic = runner.run(cell(), [0, 1])
    assert np.array_equal(episodic.states[:, 1, 0], episodic.states[:, 0, 0])


class ExploreRecorder(UniformRandom):
    seen: list = []

    def act(self, x, explore):
        ExploreRecorder.seen.append(explore)
        return super().act(x, explore)


def test_final_trial_is_greedy_unless_switched_off(monkeypatch):
    monkeypatch.setitem(registry._cache, ("learner", "rec_test"), ExploreRecorder)
    text = GRID.replace('"random"', '"rec_test"')
    ExploreRecorder.seen = []
    runner.run(cell(text), [0])
    assert ExploreRecorder.seen == [True] * 40 + [False] * 20
    ExploreRecorder.seen = []
    runner.run(cell(text.replace("discount = 0.9", "discount = 0.9\ngreedy_final = false")), [0])
    assert all(ExploreRecorder.seen)
