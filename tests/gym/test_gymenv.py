"""The Gymnasium environments (bench.gymenv): Gymnasium's own checker, and replays of stored
grids: the stored actions stepped through the environment (and the vector environment) give
the stored states, rewards and reward parts bit for bit."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence

import bench.gymenv as gymenv
from bench.errors import ConfigError, GridError
from bench.plan.grid import Grid
from bench.run.executor import run_grid
from bench.store import results as store

IDS = [f"rewardlab/{name}" for name in gymenv.envs()]
# check_env's advice that these spaces trigger (the plant's own bounds, on purpose: the arm's
# voltage is ±10 V and its angular velocity is unbounded)
ADVICE = ("symmetric and normalized space", "minimum value is -infinity",
          "maximum value is infinity")


@pytest.mark.parametrize("env_id", IDS)
def test_every_environment_passes_gymnasiums_checker(env_id):
    env = gymnasium.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # ResourceWarnings are other tests' garbage collected here (a Popen, a file), not the env's
    other = [str(w.message) for w in caught if not issubclass(w.category, ResourceWarning)
             and not any(a in str(w.message) for a in ADVICE)]
    assert not other, other
    assert env.spec.max_episode_steps == Grid.load(gymenv.envs()[env_id.split("/")[1]][0]).steps


def test_the_module_prefix_form_registers_by_itself():
    env = gymnasium.make("bench.gymenv:rewardlab/Arm-sqrt-v0")
    assert env.unwrapped.task.reward.name == "sqrt"
    assert env.spec.max_episode_steps == 100  # Table 1: 100 samples per trial


def test_start_state_and_spaces_are_the_papers():
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")
    obs, info = env.reset(seed=11)
    assert np.array_equal(obs, [np.pi, 0.0]) and np.array_equal(info["state"], obs)
    assert np.array_equal(env.action_space.low, [-10.0]) and env.action_space.dtype == np.float64
    reward = env.unwrapped.task.reward
    assert tuple(reward.config.q) == (5.0, 0.1) and reward.config.target[0] == np.pi / 2


def test_bad_arguments_are_one_line_errors():
    with pytest.raises(GridError, match="no cell with reward 'quadr'.*quadratic"):
        gymnasium.make("rewardlab/Arm-quadratic-v0", reward="quadr")
    with pytest.raises(ConfigError, match="unknown parameter 'substep'.*substeps"):
        gymnasium.make("rewardlab/Arm-quadratic-v0", plant_config={"substep": 3})


# ---------------------------------------------------------------- replays of stored grids

@pytest.fixture(scope="module")
def engel(tmp_path_factory):
    """The engel2014 grid itself (MLAC), 2 experiments x 3 trials: its stored trajectories."""
    out = tmp_path_factory.mktemp("engel-gym")
    grid = Grid.load("engel2014").with_overrides(experiments=2, trials=3)
    run_grid(grid, out, workers=1, progress="none", log="none")
    return {e["axes"]["reward.name"]: store.load_trajectories(out / "engel2014" / e["key"])
            for e in store.read_index(out, "engel2014")}


@pytest.mark.parametrize("reward", ["quadratic", "absolute", "sqrt"])
def test_env_replays_a_stored_engel2014_experiment_bit_for_bit(engel, reward):
    traj = engel[reward]
    env = gymnasium.make(f"rewardlab/Arm-{reward}-v0")
    T, S = traj.actions.shape[1:3]
    for b, seed in enumerate(traj.seeds):
        for t in range(T):
            # a seeded reset starts experiment `seed`; an unseeded one its next trial
            obs, info = env.reset(seed=int(seed)) if t == 0 else env.reset()
            assert np.array_equal(obs, traj.states[b, t, 0])
            for k in range(S):
                obs, r, terminated, truncated, info = env.step(traj.actions[b, t, k])
                assert np.array_equal(obs, traj.states[b, t, k + 1]), (seed, t, k)
                assert r == traj.rewards[b, t, k]
                for name, part in traj.components.items():
                    assert info["reward_components"][name] == part[b, t, k]
                assert not terminated and truncated == (k == S - 1)


@pytest.mark.parametrize("reward", ["quadratic", "sqrt"])
def test_vector_env_replays_the_grid_in_one_batch(engel, reward):
    traj = engel[reward]
    B, T, S = traj.actions.shape[:3]
    envs = gymnasium.make_vec(f"rewardlab/Arm-{reward}-v0", num_envs=B,
                              vectorization_mode="vector_entry_point")
    assert type(envs).__name__ == "RewardlabVectorEnv"
    obs, _ = envs.reset(seed=0)  # experiments 0 .. B-1, as the grid's seeds
    assert list(traj.seeds) == list(range(B))
    for t in range(T):
        if t:  # next-step autoreset: this step starts the next trial, its action is ignored
            obs, r, _, truncated, info = envs.step(np.full((B, 1), 123.0))
            assert not r.any() and not truncated.any() and "reward_components" not in info
        assert np.array_equal(obs, traj.states[:, t, 0])
        for k in range(S):
            obs, r, terminated, truncated, info = envs.step(traj.actions[:, t, k])
            assert np.array_equal(obs, traj.states[:, t, k + 1])
            assert np.array_equal(info["state"], traj.states[:, t, k + 1])
            assert np.array_equal(r, traj.rewards[:, t, k])
            assert truncated.all() == (k == S - 1) and not terminated.any()


NAV_GRID = """
name = "navgym"
seed = 5
experiments = 3
trials = 3
steps = 200
discount = 0.99
continuing = true
greedy_final = false

[plant]
name = "unicycle"

[learner]
name = "differential_ac"

[reward]
name = "shaped"
"""


@pytest.fixture(scope="module")
def nav(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav-gym")
    path = root / "navgym.toml"
    path.write_text(NAV_GRID)
    run_grid(Grid.load(path), root / "out", workers=1, progress="none", log="none")
    (entry,) = store.read_index(root / "out", "navgym")
    return path, store.load_trajectories(root / "out" / "navgym" / entry["key"])


def test_env_replays_a_continuing_navigation_run_with_its_goals(nav):
    path, traj = nav
    T, S = traj.actions.shape[1:3]
    env = gymnasium.make("rewardlab/Unicycle-shaped-v0", grid=str(path), max_episode_steps=S)
    assert env.unwrapped.task.base_seed == 5 and env.unwrapped.task.continuing
    goals = 0
    for b, seed in enumerate(traj.seeds):
        for t in range(T):
            # continuing: an unseeded reset goes on from where the block ended
            _, info = env.reset(seed=int(seed)) if t == 0 else env.reset()
            assert np.array_equal(info["state"], traj.states[b, t, 0])
            for k in range(S):
                obs, r, _, truncated, info = env.step(traj.actions[b, t, k])
                assert np.array_equal(info["state"], traj.states[b, t, k + 1]), (seed, t, k)
                assert r == traj.rewards[b, t, k]
                assert info["events"]["goal"] == traj.events["goal"][b, t, k]
                assert truncated == (k == S - 1)
            goals += int(traj.events["goal"][b, t].sum())
    assert goals > 0  # new goals were drawn from the events stream, as in the grid


def test_vector_env_replays_the_navigation_run(nav):
    path, traj = nav
    B, T, S = traj.actions.shape[:3]
    envs = gymnasium.make_vec("rewardlab/Unicycle-shaped-v0", num_envs=B, grid=str(path),
                              max_episode_steps=S, vectorization_mode="vector_entry_point")
    _, info = envs.reset(seed=0)
    for t in range(T):
        if t:
            _, _, _, _, info = envs.step(np.zeros((B, 1)))
        assert np.array_equal(info["state"], traj.states[:, t, 0])
        for k in range(S):
            _, r, _, _, info = envs.step(traj.actions[:, t, k])
            assert np.array_equal(info["state"], traj.states[:, t, k + 1])
            assert np.array_equal(info["events"]["goal"], traj.events["goal"][:, t, k])


@pytest.mark.parametrize("env_id", ["rewardlab/Unicycle-robotis-v0", "rewardlab/Arm-absolute-v0"])
def test_vector_env_returns_what_sync_vector_env_returns(env_id):
    n, steps = 3, 25
    kwargs = {"max_episode_steps": 10}
    ours = gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                              **kwargs)
    sync = gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kwargs)
    rng = np.random.default_rng(0)
    for a, b in zip(ours.reset(seed=4), sync.reset(seed=4)):
        assert data_equivalence(a, b, exact=True)
    for _ in range(steps):  # two autoresets on the way
        action = rng.uniform(ours.action_space.low, ours.action_space.high)
        for a, b in zip(ours.step(action), sync.step(action)):
            assert data_equivalence(a, b, exact=True), (a, b)


@pytest.mark.parametrize("action", [None, [np.nan], "left", [1.0, 2.0]])
def test_a_none_nan_text_or_wrong_size_action_is_refused(action):
    """Gymnasium's InvalidAction, not a NaN observation and reward (issue 25)."""
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")
    env.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match="the action"):
        env.step(action)
    envs = gymnasium.make_vec("rewardlab/Arm-quadratic-v0", num_envs=2,
                              vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    with pytest.raises(gymnasium.error.InvalidAction, match="the action"):
        envs.step(None if action is None else np.array([[0.0], [np.nan]]))


def test_finite_and_infinite_actions_are_clipped_to_the_plants_bounds():
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")
    clipped = gymnasium.make("rewardlab/Arm-quadratic-v0")
    for e in (env, clipped):
        e.reset(seed=3)
    for big, bound in ((1e6, 10.0), (np.inf, 10.0), (-np.inf, -10.0)):
        got, want = env.step([big]), clipped.step([bound])
        assert data_equivalence(got, want, exact=True)


def test_a_step_after_truncation_without_reset_warns_once():
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")   # truncated after the grid's 100 steps
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        truncated = [env.step([0.0])[3] for _ in range(100)]
        assert truncated == [False] * 99 + [True] and not caught
        env.step([0.0])
        env.step([0.0])
    assert len(caught) == 1, [str(w.message) for w in caught]
    assert ("after the episode was truncated (after the grid's 100 steps) without reset()"
            in str(caught[0].message))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset()
        for _ in range(100):
            env.step([0.0])
    assert not caught   # a new episode after reset
