"""The compiled trial loops (``bench.kernels``) give the Python loop's arrays bit for bit.

Each case runs one cell twice through ``runner.run``: ``fused=False`` (the runner's per-step
Python loop over the plugins) and ``fused=True`` (the compiled loop, one row at a time), and
compares every stored array by its bits (NaN equal to NaN, but −0.0 not equal to +0.0):
states, actions, rewards, reward components, returns, discounted returns, diagnostics, events,
diverged trials, and the names (and order) of components and diagnostics.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from bench import kernels
from bench.errors import ContractError
from bench.plan import registry
from bench.plan.grid import Grid, resolve_all
from bench.run import runner
from learners.mlac import Mlac
from plants.arm import Arm
from rewards.arm import Quadratic

ARM = """
name = "fused"
seed = 5
experiments = {experiments}
trials = {trials}
steps = {steps}
discount = 0.97
{schedule}
[plant]
name = "arm"
[learner]
name = "{learner}"
actor_size = 300
critic_size = 200
{learner_extra}
[reward]
name = "{reward}"
{reward_extra}
"""


def arm_cell(learner="mlac", reward="quadratic", experiments=3, trials=7, steps=50,
             learner_extra="", reward_extra="", schedule=""):
    if learner == "mlac":
        learner_extra = "model_size = 40\n" + learner_extra
    text = ARM.format(experiments=experiments, trials=trials, steps=steps, learner=learner,
                      reward=reward, learner_extra=learner_extra, reward_extra=reward_extra,
                      schedule=schedule)
    return resolve_all(Grid.parse(text))[0]


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind != "f":
        return np.array_equal(a, b)
    na, nb = np.isnan(a), np.isnan(b)
    return bool(np.array_equal(na, nb)
                and np.array_equal(a[~na].view(np.uint64), b[~nb].view(np.uint64)))


def assert_same_trajectories(slow: runner.Trajectories, fast: runner.Trajectories) -> None:
    for name in ("seeds", "states", "actions", "rewards", "returns", "discounted",
                 "diverged_trial"):
        assert same_bits(getattr(slow, name), getattr(fast, name)), name
    for part in ("components", "diagnostics", "events"):
        a, b = getattr(slow, part), getattr(fast, part)
        assert list(a) == list(b), part
        for key in a:
            assert same_bits(a[key], b[key]), f"{part}[{key}]"
    assert slow.info == fast.info


def both(cell, seeds):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # overflow in the diverging cases
        slow = runner.run(cell, seeds, fused=False)
        fast = runner.run(cell, seeds, fused=True)
    return slow, fast


@pytest.mark.parametrize("learner", ["mlac", "sac"])
@pytest.mark.parametrize("reward", ["quadratic", "absolute", "sqrt"])
def test_compiled_loop_equals_python_loop(learner, reward):
    """Memories fill within the first trials, so later ones replace samples by score; the
    last trial is the greedy one."""
    slow, fast = both(arm_cell(learner, reward), [0, 1, 2])
    assert_same_trajectories(slow, fast)
    assert np.isfinite(fast.returns).all()
    assert list(fast.diagnostics) == (["td_error", "value", "model_error", "actor_gradient"]
                                      if learner == "mlac" else ["td_error", "value"])
    assert list(fast.components) == ["phi", "omega", "action"]


@pytest.mark.parametrize("learner", ["mlac", "sac"])
@pytest.mark.parametrize("reward", ["quadratic", "absolute", "sqrt"])
def test_reward_on_the_current_state_and_exploration_every_third_step(learner, reward):
    cell = arm_cell(learner, reward, learner_extra="explore_every = 3\nsigma = 2.0",
                    reward_extra='state = "current"\np = [0.01]')
    assert_same_trajectories(*both(cell, [4, 7]))


@pytest.mark.parametrize("learner", ["mlac", "sac"])
def test_continuing_schedule_and_no_greedy_trial(learner):
    cell = arm_cell(learner, trials=4, schedule="continuing = true\ngreedy_final = false")
    slow, fast = both(cell, [0, 1])
    assert_same_trajectories(slow, fast)
    assert np.array_equal(fast.states[:, 1, 0], fast.states[:, 0, -1])


@pytest.mark.parametrize("learner, alpha", [("sac", 30.0), ("mlac", 100.0)])
def test_diverging_rows(learner, alpha):
    """A critic step size far too large makes some rows' values overflow at different trials
    (found by trying: SAC row 1 diverges in trial 7; MLAC rows in trials 4 and 5)."""
    cell = arm_cell(learner, experiments=8, trials=8, steps=60,
                    learner_extra=f"critic_alpha = {alpha}")
    slow, fast = both(cell, list(range(8)))
    assert_same_trajectories(slow, fast)
    diverged = fast.diverged_trial
    assert (diverged >= 0).any() and (diverged > 0).any()
    if learner == "sac":
        assert (diverged < 0).any()          # and others run to the end
    for b in np.flatnonzero(diverged >= 0):
        assert np.isnan(fast.states[b, diverged[b]:]).all()
        assert np.isfinite(fast.returns[b, :diverged[b]]).all()


def test_rows_are_independent_of_the_batch():
    cell = arm_cell("mlac", trials=4)
    whole = runner.run(cell, [0, 1, 2], fused=True)
    one = runner.run(cell, [2], fused=True)
    assert same_bits(whole.states[2], one.states[0])
    assert same_bits(whole.diagnostics["actor_gradient"][2], one.diagnostics["actor_gradient"][0])


class SlowArm(Arm):
    def step(self, x, u):
        return super().step(x, u)


class LoudQuadratic(Quadratic):
    def __call__(self, x, u, x_next, events=None):
        return 2.0 * super().__call__(x, u, x_next, events)


class OtherMlac(Mlac):
    def update(self, transition):
        return super().update(transition)


@pytest.mark.parametrize("kind, name, cls", [
    ("plant", "slow_arm", SlowArm),
    # MLAC's Python loop with a reward without kernels holds no reward state: another state
    # type, all of MLAC's batch calls compiled again (the costliest compile of the suite).
    pytest.param("reward", "loud_quadratic", LoudQuadratic, marks=pytest.mark.nightly),
    ("learner", "other_mlac", OtherMlac)])
def test_a_subclass_that_changes_a_method_gets_the_python_loop(monkeypatch, kind, name, cls):
    monkeypatch.setitem(registry._cache, (kind, name), cls)
    cell = arm_cell("mlac", trials=2, steps=10)
    cell.document[kind]["name"] = name
    with pytest.raises(ContractError, match="no compiled trial loop"):
        runner.run(cell, [0], fused=True)
    runner.run(cell, [0])                     # the Python loop runs it


def test_environment_switch(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "0")
    assert not kernels.enabled(None)
    assert kernels.enabled(True)
    monkeypatch.setenv(kernels.ENV, "1")
    assert kernels.enabled(None) and not kernels.enabled(False)


def _project_modules():
    import importlib
    import pkgutil
    for pkg in ("learners", "plants", "rewards", "bench"):
        for m in pkgutil.walk_packages(importlib.import_module(pkg).__path__, pkg + "."):
            if not m.name.endswith("__main__"):
                yield m.name


@pytest.mark.parametrize("module", sorted(_project_modules()))
def test_a_cached_kernel_names_the_sources_it_calls_from_other_files(module):
    """numba renews a cached function when its own file changes, not when a kernel it calls
    from another file does (the cached caller keeps that code): a kernel module that can
    reach other files' kernels carries their sources' digest in its cached names
    (``kernels.jit``), computed at import; recomputed now, it must be the same (a kernel
    module imported later than the kernel was compiled would be missing from it)."""
    import importlib

    from numba.core.caching import NullCache
    from numba.core.registry import CPUDispatcher
    mod = importlib.import_module(module)
    for name, f in vars(mod).items():
        if not isinstance(f, CPUDispatcher) or f.py_func.__module__ != module:
            continue
        if isinstance(f._cache, NullCache):
            continue
        digest = kernels._sources_digest(module, vars(mod))
        qualname = f.py_func.__qualname__
        if digest:
            assert qualname.endswith(f"__{digest}"), (
                f"{module}.{name} is cached and can call other files' kernels, but its name "
                f"{qualname} does not carry their digest {digest}: decorate it with "
                f"bench.kernels.jit (or row_kernel, inline) after the imports")
        else:
            assert "__" not in qualname.rsplit(".", 1)[-1].strip("_"), qualname


def test_a_composed_loop_names_its_kernels_and_their_sources():
    """The compiled trial loop of a cell is composed from the cell's kernels: other kernels
    (another reward's row) give another function, and its cached name carries the digest of
    the kernels' modules."""
    from bench.run import compiled
    from rewards import arm as rewards_arm
    from rewards import navigation
    a = kernels.compose(compiled._copy_observation)
    assert a is kernels.compose(compiled._copy_observation)
    f1 = kernels.compose(kernels._reward_loop, reward=rewards_arm._setpoint_row)
    f2 = kernels.compose(kernels._reward_loop, reward=navigation._sparse_row)
    assert f1 is not f2
    assert f1.py_func.__qualname__ != f2.py_func.__qualname__
    digest = kernels._files_digest(["rewards.arm", "bench.types"])
    assert f1.py_func.__qualname__.startswith("_reward_loop__")
    assert digest != kernels._files_digest(["rewards.navigation", "bench.types",
                                            "plants.unicycle"])


def test_a_formula_that_raises_in_a_compiled_call_is_an_error():
    """A formula reached through its address (a set-point reward's shape) cannot pass an
    exception on; the call reports it instead of leaving numbers behind."""
    from plants.arm import Arm, ArmConfig
    from rewards.arm import SetPointConfig

    class Raising(Quadratic):
        name = "quadratic"

        @staticmethod
        def shape(e):
            if e > 0.0:
                raise ValueError("shape of a positive error")
            return e

    plant = Arm(ArmConfig())
    r = Raising(SetPointConfig(), plant.state_spec, plant.action_spec)
    x = np.array([[0.0, 0.0]])
    with pytest.raises(kernels.KernelRaised, match="shape of a positive error"):
        r(x, np.zeros((1, 1)), x)


NAV = """
name = "fused-nav"
seed = 8
experiments = 3
trials = {trials}
steps = {steps}
discount = 0.99
continuing = {continuing}
greedy_final = {greedy}
[plant]
name = "unicycle"
{plant_extra}
[learner]
name = "{learner}"
{learner_extra}
[reward]
name = "{reward}"
"""


def nav_cell(learner="differential_ac", reward="shaped", trials=3, steps=400, plant_extra="",
             learner_extra="", continuing="true", greedy="false"):
    text = NAV.format(learner=learner, reward=reward, trials=trials, steps=steps,
                      plant_extra=plant_extra, learner_extra=learner_extra,
                      continuing=continuing, greedy=greedy)
    return resolve_all(Grid.parse(text))[0]


@pytest.mark.parametrize("learner", ["differential_ac", "discounted_ac"])
@pytest.mark.parametrize("reward", ["sparse", "shaped", "robotis"])
def test_navigation_compiled_loop_equals_python_loop(learner, reward):
    """Large step sizes so that goals (respawned from the row's generator through the
    plant's Python draw) and collisions happen within a few hundred steps."""
    cell = nav_cell(learner, reward, learner_extra="alpha_theta = 0.5\nalpha_w = 0.5")
    slow, fast = both(cell, [0, 1, 2])
    assert_same_trajectories(slow, fast)
    assert np.nansum(fast.events["collision"]) > 0
    if reward != "sparse":                    # sparse finds no goal this early
        assert np.nansum(fast.events["goal"]) > 0
    assert list(fast.events) == ["goal", "collision"] and not fast.components


def test_navigation_with_obstacles_two_actions_learned_sigma_and_traces():
    cell = nav_cell("discounted_ac", "robotis", trials=4, steps=250,
                    plant_extra='obstacles = true\ncontrol = "omega_v"',
                    learner_extra="learn_sigma = true\nlambda_w = 0.8\nlambda_theta = 0.5\n"
                                  "reset_traces = true\nalpha_theta = 0.3\ndims = [0, 1, 2]\n"
                                  "tiles = 4",
                    continuing="false", greedy="true")
    slow, fast = both(cell, [0, 1, 2])
    assert_same_trajectories(slow, fast)
    assert fast.actions.shape[-1] == 2


def test_a_loop_is_compiled_by_one_process_at_a_time():
    """While one process compiles (or loads) a loop, another that needs the same loop waits
    for it and then loads numba's cache instead of compiling it too (``kernels._compiling``:
    a lock per entry point, shared by every process through a lock file)."""
    import threading

    name = f"test-loop-{os.getpid()}"
    entered = threading.Event()

    def second():
        with kernels._compiling(name):
            entered.set()

    with kernels._compiling(name):
        other = threading.Thread(target=second)
        other.start()
        assert not entered.wait(0.5)       # held: the second one waits
    assert entered.wait(30)                # released: it goes on
    other.join()


def test_a_kernel_a_loop_calls_is_compiled_by_one_process_at_a_time():
    """The kernels a loop calls hold the same kind of lock, one per kernel, while numba
    compiles them (two processes compiling different loops over the same kernels compile
    those once); a nested compile in the thread that holds a lock does not wait for itself."""
    import threading

    def double(x):
        return 2.0 * x

    double.__qualname__ = f"double_{os.getpid()}"
    kernel = kernels.jit(double, cache=False)
    done = threading.Event()

    def call():
        assert kernel(3.0) == 6.0
        done.set()

    with kernels._compiling(f"{__name__}.double_{os.getpid()}"):
        other = threading.Thread(target=call)
        other.start()
        assert not done.wait(0.5)          # its lock is held: the compile waits
        with kernels._compiling(f"{__name__}.double_{os.getpid()}"):
            pass                           # held by this thread: no wait
    assert done.wait(60)
    other.join()
