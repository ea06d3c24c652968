"""Deliberately broken plugins for the fault-injection tests, registered through a throw-away
distribution (``faultplugins-0.dist-info`` in a temporary folder on ``PYTHONPATH``, see
``conftest.py``), so that only the subprocesses of these tests see them.

Each is an ordinary plugin (the arm's quadratic reward, the fixed feedback) with one fault."""

from __future__ import annotations

import ctypes
import os
import time
from pathlib import Path

from learners.fixed import FixedFeedback
from learners.uniform import UniformRandom
from rewards.arm import Quadratic

SLOW_ENV = "FAULTS_SLOW_S"         # seconds slept at the start of every trial
MARK_ENV = "FAULTS_MARK_DIR"       # a file <pid> is created there when a trial starts


class SegfaultReward(Quadratic):
    """Crashes the interpreter (a real SIGSEGV: a read of address 0) on its first call."""

    def __call__(self, x, u, x_next, events=None):
        ctypes.string_at(0)
        raise AssertionError("unreachable")


class ExitReward(Quadratic):
    """Ends its process at once, as a C extension calling exit() would (no exception)."""

    def __call__(self, x, u, x_next, events=None):
        os._exit(3)


class OverflowReward(Quadratic):
    """The quadratic reward times 1e308 in NumPy (the Python loop): it overflows to -inf at
    every step, with NumPy's RuntimeWarning each time."""

    def __call__(self, x, u, x_next, events=None):
        import numpy as np
        return super().__call__(x, u, x_next, events) * np.float64(1e308) * np.float64(1e308)


class RaisingInitLearner(FixedFeedback):
    """Raises in ``__init__`` (a plugin bug only building it can find)."""

    def __init__(self, *args, **kwargs):
        raise RuntimeError("broken on purpose in __init__")


class SlowRandom(UniformRandom):
    """The uniform random learner (the same numbers), slowed down, announcing each trial: lets
    a test kill the worker in the middle of a job."""

    def reset_trial(self, trial, explore):
        mark = os.environ.get(MARK_ENV)
        if mark:
            Path(mark, str(os.getpid())).write_text(str(trial))
        time.sleep(float(os.environ.get(SLOW_ENV, "0")))
        return super().reset_trial(trial, explore)


def reporting_sleeper(reports: int, gap: float) -> int:
    """A pool job that reports one step every ``gap`` seconds, ``reports`` times: a slow but
    healthy job, silent for less than its bound at a time although longer in all."""
    from bench.run import worker
    for _ in range(reports):
        time.sleep(gap)
        worker.report(1)
    return reports


def policy_grid(name: str, policies: list[str]) -> str:
    """A small grid of the ``policy`` learner on the arm, one cell per policy (the grids of
    the tests of these policies)."""
    listed = ", ".join(f'"{p}"' for p in policies)
    return (f'name = "{name}"\nseed = 7\nexperiments = 2\ntrials = 2\nsteps = 5\n'
            f'[plant]\nname = "arm"\n[learner]\nname = "policy"\n[reward]\n'
            f'name = "quadratic"\n[grid]\nlearner.policy = [{listed}]\n')


HANG_GRID = policy_grid("hang", ["learners.policy:arm_pd", "faultplugins:sleeping_policy"])
"""A healthy cell and a cell whose job hangs."""


def sleeping_policy(obs):
    """A policy (``policy = "faultplugins:sleeping_policy"``) whose call never returns in a
    test's time: a job that hangs."""
    time.sleep(10000)


def none_policy(obs):
    """A policy that returns nothing (None): a broken contract, not a divergence."""


def nan_policy(obs):
    """A policy whose second row's action, and every action from the third step on, is NaN."""
    nan_policy.calls = getattr(nan_policy, "calls", 0) + 1
    return obs[:, :1] * (float("nan") if nan_policy.calls > 2 else 0.0)


class HungryLearner(FixedFeedback):
    """Says (through the optional ``memory_bytes``) that it needs a terabyte per experiment."""

    def memory_bytes(self, batch):
        return batch * 10**12


ENTRY_POINTS = {
    "rewardlab.rewards": {"segv_test": "faultplugins:SegfaultReward",
                          "exit_test": "faultplugins:ExitReward",
                          "overflow_test": "faultplugins:OverflowReward"},
    "rewardlab.learners": {"raise_init_test": "faultplugins:RaisingInitLearner",
                           "slow_test": "faultplugins:SlowRandom",
                           "hungry_test": "faultplugins:HungryLearner",
                           "broken_import_test": "faultplugins_missing:Nothing"},
}
