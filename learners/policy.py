"""``policy``: a fixed policy from anywhere, named ``"module:callable"``. Learns nothing.

A policy trained elsewhere (Stable-Baselines3, CleanRL, by hand) is evaluated by a grid like any
learner: same seeds, stored steps, logs, metrics, claims and report::

    [learner]
    name = "policy"
    policy = "mypackage.policies:swing_up"   # importable where rewardlab runs

The target is either

- a function of the batched observation, ``f(obs) -> actions``: ``obs`` is ``(B, o)`` float64,
  the plant's observation (its state unless the plant defines ``observe``), exactly the
  observation of the Gymnasium environment of the same plant (``bench.gymenv``); the actions
  are ``(B, m)``; or
- an object with ``predict``: Stable-Baselines3's ``predict(obs, deterministic=True)`` returning
  ``(actions, state)``, or any ``predict(obs)`` returning the actions.

Actions may be of any float dtype (SB3 returns float32): they are converted to float64 and
clipped to the plant's action bounds (the learner contract; the runner clips the same way).
An action that is None, not numeric or NaN is the policy's bug (a policy learns nothing, so it
cannot diverge): the job stops with a :class:`ContractError` naming the trial and step, an error
record of its cell, before the plant sees the action. A *learner's* NaN is a diverged trial
instead (``bench.run.runner``), which the papers' claims count.

Batch invariance (row i of the actions may depend on row i of the observations only, so that
any grouping of seeds into jobs gives bit-identical results): by default the policy is called
once per row, with a ``(1, o)`` observation; a neural network evaluated on a whole batch need
not give bit-identical rows for different batch sizes (BLAS kernels block and vectorise by
size). ``batched = true`` calls it once per step with the whole batch: set it only for a
policy whose rows are independent (elementwise NumPy, as :func:`arm_pd`).

The cell key holds the policy's name and the code of the policy's module (and of the modules
of its package that it imports: :meth:`Policy.code_modules`, :mod:`bench.plan.fingerprint`), so an
edited policy function is recomputed; what is not code (a network's weights loaded from a file)
is not in it: change ``version`` (any string) when that changes, or rerun with ``--force``. The string is checked when the grid
is loaded (importable, callable or with ``predict``): a bad one is a one-line error, exit 2.

Two hand-written example policies ship here: :func:`arm_pd` (the README's example) and
:func:`unicycle_heading`.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.errors import ConfigError, ContractError, did_you_mean
from bench.types import ArraySpec, Transition

_TARGET = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")


def arm_pd(obs: np.ndarray) -> np.ndarray:
    """A hand-written policy for the arm (Engel et al., Eq. (6)): gravity compensation at the
    target φ_d = π/2 plus a PD law on the wrapped angle error, u = u_hold − 20 e_φ − ω with
    u_hold = −M g l R / K (Table 1). From x_0 = [π, 0] it reaches φ_d within the trial."""
    phi, omega = obs[:, 0], obs[:, 1]
    e = np.pi - np.mod(np.pi - (phi - np.pi / 2), 2.0 * np.pi)  # wrapped to (−π, π]
    u_hold = -5.50e-2 * 9.81 * 4.20e-2 * 9.50 / 5.36e-2
    return (u_hold - 20.0 * e - 1.0 * omega)[:, None]


def unicycle_heading(obs: np.ndarray) -> np.ndarray:
    """A hand-written policy for the unicycle: turn towards the goal, ω = 3 · bearing (the
    observation is (distance, bearing[, laser sectors]))."""
    return 3.0 * obs[:, 1:2]


def load_target(target: str, where: str = "learner policy") -> Any:
    """The object ``"module:attr"`` names (attr may be dotted), or ConfigError (one line)."""
    if not isinstance(target, str) or not _TARGET.match(target):
        raise ConfigError(f"{where}: policy = {target!r} is not 'module:callable'",
                          'write e.g. policy = "mypackage.policies:swing_up"')
    module_name, attr = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # any failure of the user's import is reported, not raised
        raise ConfigError(f"{where}: cannot import module '{module_name}' of policy "
                          f"'{target}' ({type(err).__name__}: {err})",
                          "install the package that holds it, or run with PYTHONPATH set to "
                          "its folder") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            names = [n for n in dir(obj) if not n.startswith("_")]
            raise ConfigError(f"{where}: '{module_name}' has no '{attr}'."
                              f"{did_you_mean(part, names)}",
                              "name a function of the observation or an object with predict")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        raise ConfigError(f"{where}: '{target}' is a class",
                          "name an instance (e.g. a loaded model) or a function")
    if not (callable(obj) or callable(getattr(obj, "predict", None))):
        raise ConfigError(f"{where}: '{target}' is a {type(obj).__name__}, neither callable "
                          "nor with a predict method",
                          "name a function of the observation or an object with predict")
    return obj


@dataclass(frozen=True)
class PolicyConfig:
    policy: str = "learners.policy:arm_pd"
    """``"module:callable"``: a function of the batched observation, or an object with
    ``predict`` (Stable-Baselines3's ``predict(obs, deterministic=True)``)."""
    batched: bool = False
    """Call the policy once with the whole batch (only for row-independent policies);
    default: once per row."""
    deterministic: bool = True
    """Passed to ``predict`` (Stable-Baselines3: no exploration noise)."""
    version: str = ""
    """Any string, part of the cell key: change it when the policy behind the name changes."""

    def __post_init__(self) -> None:
        load_target(self.policy)


def _call(obj: Any, deterministic: bool) -> Callable[[np.ndarray], Any]:
    predict = getattr(obj, "predict", None)
    if callable(predict):
        def run(obs: np.ndarray) -> Any:
            out = predict(obs, deterministic=deterministic)
            # SB3: (actions, recurrent state); other predict methods: the actions
            return out[0] if isinstance(out, tuple) else out
        return run
    return obj


class Policy:
    """Runs a fixed policy (see the module docstring)."""

    Config = PolicyConfig
    VERSION = "1"

    @classmethod
    def code_modules(cls, config: PolicyConfig) -> list[str]:
        """The policy's own module, for the cell's code fingerprint."""
        return [config.policy.partition(":")[0]]

    def __init__(self, config: PolicyConfig, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: object = None) -> None:
        self.config = config
        self._run = _call(load_target(config.policy), config.deterministic)
        self._m = action_spec.size
        self._low, self._high = action_spec.low_array, action_spec.high_array
        self._trial, self._step = 0, 0

    def reset_trial(self, trial: int, explore: bool) -> None:
        self._trial, self._step = trial, 0

    def _actions(self, obs: np.ndarray, rows: int) -> np.ndarray:
        name = f"learner policy: '{self.config.policy}'"
        try:
            raw = self._run(obs)
        except Exception as err:  # the job's error record names the policy
            raise ContractError(f"{name} raised {type(err).__name__}: {err}",
                                "fix the policy") from err
        where = f"at trial {self._trial}, step {self._step}"
        if raw is None:
            raise ContractError(f"{name} returned None {where}",
                                "return the actions, an array of shape (rows, action size)")
        try:
            out = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ContractError(f"{name} returned a non-numeric action {where} "
                                f"({type(raw).__name__}: {err})",
                                "return the actions as numbers") from None
        if rows == 1 and out.shape in ((self._m,), ()):
            out = out.reshape(1, self._m)
        if out.shape != (rows, self._m):
            raise ContractError(f"{name} returned shape {out.shape} for {rows} observation "
                                f"row(s) {where}; expected {(rows, self._m)}",
                                "return one action row per observation")
        if np.isnan(out).any():
            # A policy learns nothing, so a NaN is its own bug, not a divergence: stop the
            # job here, before the plant sees it (a learner's NaN is a diverged trial).
            raise ContractError(f"{name} returned a NaN action {where}",
                                "return finite actions (they are clipped to the plant's "
                                "bounds)")
        return out

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        if self.config.batched or x.shape[0] == 0:
            u = self._actions(x.copy(), x.shape[0])
        else:
            u = np.concatenate([self._actions(x[i:i + 1].copy(), 1) for i in range(x.shape[0])])
        self._step += 1
        # within the bounds, as the learner contract asks (the runner's clip is then a no-op)
        return np.clip(u, self._low, self._high)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        return {}
