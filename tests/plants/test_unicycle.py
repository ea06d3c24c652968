"""The unicycle navigation plant: exact kinematics, goals, collisions, events, batching."""

import math

import numpy as np
import pytest

from bench import checks
from bench.errors import ConfigError, ContractError
from bench.plan import registry
from bench.plan.seeding import Role, generators
from plants.unicycle import STAGE2_OBSTACLES, Unicycle, UnicycleConfig


def plant(**kw):
    return Unicycle(UnicycleConfig(**kw))


def state(x, y, th, gx=1.0, gy=1.0, d0=1.0):
    return np.array([[x, y, th, gx, gy, d0]], dtype=np.float64)


def test_registered_and_passes_the_contract_checker_with_and_without_obstacles():
    assert registry.load("plant", "unicycle") is Unicycle
    checks.check_plant(Unicycle)
    checks.check_plant(Unicycle, UnicycleConfig(obstacles=True))
    checks.check_plant(Unicycle, UnicycleConfig(control="omega_v", obstacles=True))


@pytest.mark.parametrize("omega", [1.3, -0.7, 1e-7, 0.0, 1.5])
def test_kinematics_match_the_closed_form_for_constant_v_and_omega(omega):
    p = plant(control="omega_v")
    rng = np.random.default_rng(0)
    v = 0.2
    worst = 0.0
    for _ in range(50):
        x0, y0 = rng.uniform(-1.0, 1.0, size=2)
        th = rng.uniform(-np.pi, np.pi)
        x1 = p.step(state(x0, y0, th, 1.9, 1.9), np.array([[omega, v]]))
        dt = p.dt
        if abs(omega) > 1e-6:
            ex = x0 + v / omega * (math.sin(th + omega * dt) - math.sin(th))
            ey = y0 - v / omega * (math.cos(th + omega * dt) - math.cos(th))
        else:  # the straight line (the ω → 0 limit), error O(ω) ≤ 1e-8
            ex, ey = x0 + v * dt * math.cos(th), y0 + v * dt * math.sin(th)
        eth = (th + omega * dt + np.pi) % (2 * np.pi) - np.pi
        worst = max(worst, abs(x1[0, 0] - ex), abs(x1[0, 1] - ey),
                    abs(math.remainder(x1[0, 2] - eth, 2 * np.pi)))
    assert worst < 1e-9


def test_closed_form_over_a_long_arc_of_many_steps():
    """50 steps of constant (v, ω) trace the circle of radius v/ω exactly."""
    p = plant()
    x = state(0.0, 0.0, 0.0, 1.2, 1.2)
    w, v = 1.0, 0.15
    for _ in range(50):
        x = p.step(x, np.array([[w]]))
    t = 50 * p.dt
    assert abs(x[0, 0] - v / w * math.sin(w * t)) < 1e-9
    assert abs(x[0, 1] - v / w * (1 - math.cos(w * t))) < 1e-9


def test_actions_saturate():
    p = plant()
    x = state(0.0, 0.0, 0.3)
    assert np.array_equal(p.step(x, np.array([[9.0]])), p.step(x, np.array([[1.5]])))
    p2 = plant(control="omega_v")
    assert np.array_equal(p2.step(x, np.array([[0.1, -1.0]])), p2.step(x, np.array([[0.1, 0.0]])))
    assert np.array_equal(p2.step(x, np.array([[0.1, 5.0]])), p2.step(x, np.array([[0.1, 0.22]])))


def test_wall_collision_resets_to_the_start_pose_and_reports_it():
    p = plant(start=(0.1, -0.2, 0.5))
    p.bind_rngs(generators(1, [0], Role.PLANT_EVENTS))
    # 0.14 m from the east wall, heading east: the next step is within 0.13 m
    x = state(2.0 - 0.14, 0.3, 0.0, 1.0, 1.0, 1.0)
    x1, ev = p.step_events(x, np.zeros((1, 1)))
    assert ev["collision"][0] == 1.0 and ev["goal"][0] == 0.0
    assert np.array_equal(x1[0, :3], [0.1, -0.2, 0.5])
    assert np.array_equal(x1[0, 3:5], [1.0, 1.0])  # the goal stays
    assert x1[0, 5] == pytest.approx(math.hypot(0.9, 1.2))  # distance from the start pose
    # heading away from the wall: no collision
    x1, ev = p.step_events(state(2.0 - 0.14, 0.3, np.pi), np.zeros((1, 1)))
    assert ev["collision"][0] == 0.0 and x1[0, 0] < 2.0 - 0.14


def test_obstacle_collision_only_with_obstacles_on():
    ox, oy = STAGE2_OBSTACLES[0]
    x = state(ox - 0.15 - 0.14, oy, 0.0, -1.0, -1.0)  # heading at the cylinder
    for obstacles, hit in ((True, 1.0), (False, 0.0)):
        p = plant(obstacles=obstacles)
        p.bind_rngs(generators(1, [0], Role.PLANT_EVENTS))
        _, ev = p.step_events(x, np.zeros((1, 1)))
        assert ev["collision"][0] == hit


def test_goal_reached_respawns_a_new_goal_from_the_rows_own_generator():
    p = plant()
    p.bind_rngs(generators(3, [0], Role.PLANT_EVENTS))
    x = state(1.0 - 0.21, 1.0, 0.0, 1.0, 1.0)  # 0.21 m short of the goal, heading at it
    x1, ev = p.step_events(x, np.zeros((1, 1)))
    assert ev["goal"][0] == 1.0 and ev["collision"][0] == 0.0
    assert not np.array_equal(x1[0, 3:5], [1.0, 1.0])
    assert x1[0, 5] == pytest.approx(math.hypot(*(x1[0, 3:5] - x1[0, :2])))
    # step (pure, RNG-free) moves the same way but leaves the goal where it was
    plain = p.step(x, np.zeros((1, 1)))
    assert np.array_equal(plain[0, :3], x1[0, :3]) and np.array_equal(plain[0, 3:5], [1.0, 1.0])
    with pytest.raises(ContractError, match="bind_rngs"):
        plant().step_events(x, np.zeros((1, 1)))


@pytest.mark.parametrize("obstacles", [False, True])
def test_goals_never_spawn_inside_obstacles_or_within_reach_of_the_robot(obstacles):
    c = UnicycleConfig(obstacles=obstacles)
    p = Unicycle(c)
    rng = np.random.default_rng(5)
    draw = generators(9, [0], Role.PLANT_EVENTS)[0]
    grid = np.round(np.arange(-1.2, 1.2001, 0.1), 10)
    for _ in range(3000):
        px, py = rng.uniform(-1.8, 1.8, size=2)
        gx, gy, d = p._draw_goal(draw, px, py)
        assert d == np.hypot(gx - px, gy - py) >= c.goal_min_distance > c.goal_radius
        assert math.hypot(gx - c.start[0], gy - c.start[1]) >= c.goal_min_distance
        assert np.isclose(grid, gx).any() and np.isclose(grid, gy).any()
        for ox, oy in (STAGE2_OBSTACLES if obstacles else ()):
            assert math.hypot(gx - ox, gy - oy) >= c.obstacle_radius + c.collision_distance \
                + c.goal_radius
    # initial goals too
    x0 = p.initial_state(generators(4, range(200), Role.PLANT_INIT))
    assert (np.hypot(x0[:, 3] - x0[:, 0], x0[:, 4] - x0[:, 1]) >= c.goal_min_distance).all()
    assert np.allclose(x0[:, 5], np.hypot(x0[:, 3] - x0[:, 0], x0[:, 4] - x0[:, 1]))


@pytest.mark.parametrize("obstacles", [False, True])
def test_the_compiled_goal_draw_is_numpys_rejection_sampling_draw_for_draw(obstacles):
    """``_draw_goal_row`` (numba's Generator.integers) against the rejection sampler written
    with numpy's generator: the same goals and distances, and the generators end in the same
    state (every draw consumed as numpy would)."""
    c = UnicycleConfig(obstacles=obstacles)
    p = Unicycle(c)
    grid, clear = p._grid, p._clear
    ours, ref = np.random.default_rng(11), np.random.default_rng(11)
    where = np.random.default_rng(3).uniform(-1.8, 1.8, size=(2000, 2))
    for px, py in where:
        while True:
            i, j = ref.integers(0, grid.size, size=2)
            if clear[i, j] and np.hypot(grid[i] - px, grid[j] - py) >= c.goal_min_distance:
                break
        assert p._draw_goal(ours, px, py) == (grid[i], grid[j], np.hypot(grid[i] - px,
                                                                          grid[j] - py))
    assert ours.bit_generator.state == ref.bit_generator.state


def test_a_long_run_of_batched_rows_equals_single_rows_bit_for_bit():
    """Goal respawns (per-row generators) and collisions included: B = 1 vs B = 20."""
    p_batch = plant()
    seeds = list(range(20))
    p_batch.bind_rngs(generators(11, seeds, Role.PLANT_EVENTS))
    x = p_batch.initial_state(generators(11, seeds, Role.PLANT_INIT))
    # A steering law that heads for the goal (goals are reached) and, every other 250 steps,
    # goes straight (collisions), with some noise.
    gain = [3.0 if (k // 250) % 2 == 0 else 0.0 for k in range(2000)]
    noise = np.random.default_rng(0).normal(0, 0.3, size=(2000, 20, 1))
    xs, evs = [x], []
    for k in range(2000):
        d, b = p_batch.distance_bearing(x)
        u = np.clip(gain[k] * b[:, None] + noise[k], -1.5, 1.5)
        x, ev = p_batch.step_events(x, u)
        xs.append(x)
        evs.append(ev)
    goals = sum(e["goal"] for e in evs)
    collisions = sum(e["collision"] for e in evs)
    assert goals.sum() > 100 and collisions.sum() > 0
    for i in (0, 7, 19):
        p1 = plant()
        p1.bind_rngs(generators(11, [i], Role.PLANT_EVENTS))
        x1 = p1.initial_state(generators(11, [i], Role.PLANT_INIT))
        assert np.array_equal(x1[0], xs[0][i])
        for k in range(2000):
            d, b = p1.distance_bearing(x1)
            u = np.clip(gain[k] * b[:, None] + noise[k, i:i + 1], -1.5, 1.5)
            x1, ev = p1.step_events(x1, u)
            assert np.array_equal(x1[0], xs[k + 1][i])
            assert ev["goal"][0] == evs[k]["goal"][i]


def test_observations_distance_bearing_and_laser():
    p = plant()
    o = p.observe(state(0.0, 0.0, np.pi / 2, 1.0, 0.0))
    assert o.shape == (1, 2)
    assert o[0, 0] == pytest.approx(1.0) and o[0, 1] == pytest.approx(-np.pi / 2)
    po = plant(obstacles=True)
    assert po.observation_spec.names == ("distance", "bearing", "laser_0", "laser_1", "laser_2",
                                         "laser_3")
    o = po.observe(state(0.0, 0.0, 0.0))
    # From the centre, each sector's nearest obstacle surface: the diagonal cylinders are
    # 0.6√2 − 0.15 away; sector 0 (ahead, ±45°) contains the rays at ±45° that hit them.
    assert np.allclose(o[0, 2:], 0.6 * math.sqrt(2) - 0.15, atol=1e-9)
    # Near the east wall, facing it: sector 0 sees the wall at 0.3 m.
    o = po.observe(state(1.7, 0.0, 0.0))
    assert o[0, 2] == pytest.approx(0.3)
    assert (o[0, 2:] <= po.config.laser_max_range).all()


def test_config_errors():
    with pytest.raises(ConfigError, match="goal_min_distance"):
        UnicycleConfig(goal_min_distance=0.1)
    with pytest.raises(ConfigError, match="start"):
        UnicycleConfig(start=(1.95, 0.0, 0.0))
    with pytest.raises(ConfigError, match="obstacle"):
        UnicycleConfig(obstacles=True, start=(0.6, 0.6, 0.0))


def test_checker_catches_a_goal_draw_that_depends_on_the_batch():
    class SharedRng(Unicycle):
        def bind_rngs(self, rngs):
            super().bind_rngs([rngs[0]] * len(rngs))  # every row draws from row 0's stream

    with pytest.raises(ContractError, match="batch invariance"):
        checks.check_event_plant(SharedRng, steps=600)
