"""Policies for the tests of the ``policy`` learner (importable as ``example_policies``)."""

import numpy as np

from learners.policy import arm_pd


class Sb3Like:
    """The shape of a Stable-Baselines3 model: predict(obs, deterministic) -> (actions, state),
    float32 actions; it records how it was called."""

    def __init__(self):
        self.calls = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.calls.append((observation.shape, deterministic))
        return arm_pd(observation).astype(np.float32), None


model = Sb3Like()


def batch_mean(obs):
    """Depends on the whole batch: a squashed mean of the first observation column over the
    rows (a batch-unsafe policy; within the unicycle's and the arm's action bounds)."""
    return np.full((obs.shape[0], 1), 0.5 * np.tanh(obs[:, 0].mean()))


def wrong_shape(obs):
    return np.zeros((obs.shape[0], 3))


not_callable = 42


def returns_none(obs):
    """Forgets to return (or ``builtins:print``)."""


def returns_text(obs):
    return "left"


def nan_from_step_3(obs):
    """Finite actions for three calls, then NaN (a bug that shows late)."""
    nan_from_step_3.calls = getattr(nan_from_step_3, "calls", 0) + 1
    return np.full((obs.shape[0], 1), np.nan if nan_from_step_3.calls > 3 else 0.0)


def huge(obs):
    """Infinite actions: numbers, clipped to the bounds."""
    return np.full((obs.shape[0], 1), np.inf)
