"""Navigation rewards: sparse, potential-based shaping (telescoping), the ROBOTIS reward."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench import checks
from bench.errors import ConfigError, ContractError
from bench.plan import registry
from bench.plan.seeding import Role, generators
from plants.unicycle import Unicycle, UnicycleConfig
from rewards.navigation import Robotis, RobotisConfig, Shaped, ShapedConfig, Sparse

PLANT = Unicycle(UnicycleConfig())
SS, AS = PLANT.state_spec, PLANT.action_spec


def events(goal, collision):
    return {"goal": np.asarray(goal, dtype=np.float64),
            "collision": np.asarray(collision, dtype=np.float64)}


@pytest.mark.parametrize("name", ["sparse", "shaped", "robotis"])
def test_registered_and_passes_the_contract_checker(name):
    checks.check_registered("reward", name)


def test_sparse_values():
    r = Sparse(Sparse.Config(), SS, AS)
    x = PLANT.initial_state(generators(0, range(3), Role.PLANT_INIT))
    out = r(x, np.zeros((3, 1)), x, events([1, 0, 0], [0, 1, 0]))
    assert np.array_equal(out, [1.0, -1.0, 0.0])
    assert r.components(x, np.zeros((3, 1)), x, events([1, 0, 0], [0, 1, 0])) == {}
    assert set(r.terms(x, np.zeros((3, 1)), x, events([1, 0, 0], [0, 1, 0]))) == \
        {"goal", "collision"}


def test_rewards_need_the_events_and_a_navigation_state():
    r = Sparse(Sparse.Config(), SS, AS)
    x = PLANT.initial_state(generators(0, [0], Role.PLANT_INIT))
    with pytest.raises(ContractError, match="events"):
        r(x, np.zeros((1, 1)), x)
    arm = registry.load("plant", "arm")
    a = arm(arm.Config())
    with pytest.raises(ConfigError, match="navigation plant"):
        Shaped(ShapedConfig(), a.state_spec, a.action_spec)
    with pytest.raises(ConfigError, match="gamma"):
        ShapedConfig(gamma=1.5)


def test_potential_is_minus_kd_distance_minus_kpsi_abs_bearing_over_pi():
    r = Shaped(ShapedConfig(k_d=2.0, k_psi=0.5), SS, AS)
    x = np.array([[0.0, 0.0, np.pi / 2, 1.0, 0.0, 1.0]])  # goal 1 m away, 90° to the right
    assert r.potential(x)[0] == pytest.approx(-2.0 - 0.5 * 0.5)


def _rollout(seed: int, actions: np.ndarray, start_near_goal: bool):
    """A plant trajectory (goal respawns and collisions included) and its events."""
    p = Unicycle(UnicycleConfig())
    p.bind_rngs(generators(seed, [0], Role.PLANT_EVENTS))
    x = p.initial_state(generators(seed, [0], Role.PLANT_INIT))
    if start_near_goal:  # one step short of the goal, heading at it: a respawn at step 0
        x[0, :3] = (x[0, 3] - 0.21, x[0, 4], 0.0)
    xs, evs = [x], []
    for a in actions:
        d, b = p.distance_bearing(x)
        x, ev = p.step_events(x, np.array([[a + 2.0 * b[0]]]))
        xs.append(x)
        evs.append(ev)
    return xs, evs


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000),
       actions=st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=1, max_size=400),
       near=st.booleans(), k_d=st.floats(0.0, 5.0), k_psi=st.floats(0.0, 5.0))
def test_shaping_telescopes_over_plant_trajectories(seed, actions, near, k_d, k_psi):
    """Σ shaped − Σ sparse = Φ(s_T) − Φ(s_0), goal respawns and collision resets included."""
    xs, evs = _rollout(seed, np.asarray(actions), near)
    shaped = Shaped(ShapedConfig(k_d=k_d, k_psi=k_psi), SS, AS)
    sparse = Sparse(Sparse.Config(), SS, AS)
    u = np.zeros((1, 1))
    diff = sum(shaped(xs[k], u, xs[k + 1], evs[k])[0] - sparse(xs[k], u, xs[k + 1], evs[k])[0]
               for k in range(len(evs)))
    expected = shaped.potential(xs[-1])[0] - shaped.potential(xs[0])[0]
    assert diff == pytest.approx(expected, rel=1e-9, abs=1e-9)
    if near:
        assert evs[0]["goal"][0] == 1.0  # the respawn case was exercised


state_rows = st.lists(st.floats(-1.9, 1.9, allow_nan=False), min_size=6, max_size=6)


@settings(max_examples=100, deadline=None)
@given(rows=st.lists(state_rows, min_size=2, max_size=60),
       flags=st.lists(st.tuples(st.booleans(), st.booleans()), min_size=59, max_size=59),
       gamma=st.sampled_from([1.0, 0.99, 0.9, 0.5]))
def test_shaping_telescopes_over_any_state_sequence(rows, flags, gamma):
    """Any sequence of states and events: Σ_k γ^k (shaped − sparse) = γ^T Φ(s_T) − Φ(s_0)."""
    xs = [np.array([r]) for r in rows]
    T = len(xs) - 1
    shaped = Shaped(ShapedConfig(gamma=gamma), SS, AS)
    sparse = Sparse(Sparse.Config(), SS, AS)
    u = np.zeros((1, 1))
    total = 0.0
    for k in range(T):
        ev = events([float(flags[k][0])], [float(flags[k][1])])
        total += gamma ** k * (shaped(xs[k], u, xs[k + 1], ev)[0]
                               - sparse(xs[k], u, xs[k + 1], ev)[0])
    expected = gamma ** T * shaped.potential(xs[-1])[0] - shaped.potential(xs[0])[0]
    assert total == pytest.approx(expected, rel=1e-9, abs=1e-9)


def _robotis_original(heading, current_distance, goal_distance, action):
    """ROBOTIS turtlebot3_dqn environment_stage_1.py, Env.setReward (ROS 1), without events."""
    yaw_reward = []
    for i in range(5):
        angle = -math.pi / 4 + heading + (math.pi / 8 * i) + math.pi / 2
        tr = 1 - 4 * math.fabs(0.5 - math.modf(0.25 + 0.5 * angle % (2 * math.pi) / math.pi)[0])
        yaw_reward.append(tr)
    distance_rate = 2 ** (current_distance / goal_distance)
    return (round(yaw_reward[action] * 5, 2)) * distance_rate


def test_robotis_equals_the_original_at_its_five_discrete_actions():
    r = Robotis(RobotisConfig(scale=1.0), SS, AS)
    rng = np.random.default_rng(1)
    for _ in range(300):
        gx, gy = rng.uniform(-1.2, 1.2, size=2)
        x, y = rng.uniform(-1.8, 1.8, size=2)
        th = rng.uniform(-np.pi, np.pi)
        d0 = rng.uniform(0.4, 3.0)
        x1 = np.array([[x, y, th, gx, gy, d0]])
        d = math.hypot(gx - x, gy - y)
        heading = math.atan2(gy - y, gx - x) - th
        heading = (heading + math.pi) % (2 * math.pi) - math.pi
        for a in range(5):
            omega = (2 - a) * 1.5 * 0.5  # ROBOTIS: ((action_size - 1)/2 - action) * 1.5 * 0.5
            ours = r(x1, np.array([[omega]]), x1, events([0], [0]))[0]
            assert ours == pytest.approx(_robotis_original(heading, d, d0, a), rel=1e-12,
                                         abs=1e-12)


def test_robotis_events_replace_the_product_and_scale():
    r = Robotis(RobotisConfig(), SS, AS)  # scale 1/200
    x = PLANT.initial_state(generators(0, range(3), Role.PLANT_INIT))
    out = r(x, np.zeros((3, 1)), x, events([1, 0, 0], [0, 1, 0]))
    assert out[0] == pytest.approx(1.0) and out[1] == pytest.approx(-1.0)
    raw = Robotis(RobotisConfig(scale=1.0), SS, AS)(x, np.zeros((3, 1)), x, events([1, 0, 0],
                                                                                   [0, 1, 0]))
    assert raw[0] == 200.0 and raw[1] == -200.0
    assert out[2] == pytest.approx(raw[2] / 200.0)
    parts = r.terms(x, np.zeros((3, 1)), x, events([1, 0, 0], [0, 1, 0]))
    assert np.allclose(sum(parts.values()), out, rtol=1e-12, atol=1e-12)


def test_robotis_prefers_turning_towards_the_goal():
    r = Robotis(RobotisConfig(round_yaw=False), SS, AS)
    x = np.array([[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]])  # goal 90° to the left
    left, none, right = (r(x, np.array([[w]]), x, events([0], [0]))[0] for w in (1.5, 0.0, -1.5))
    assert left > none > right
