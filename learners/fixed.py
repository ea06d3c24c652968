"""``fixed``: a linear state feedback u = −K (x − x^d) + u_ff, saturated. Learns nothing.

It lets the pipeline run end to end without a learning algorithm, and gives a known
closed loop for tests (e.g. u_ff = −M g l R / K holds the arm at φ = π/2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec, Transition, wrap_angle


@dataclass(frozen=True)
class FixedConfig:
    gain: tuple[float, ...] = (20.0, 1.0)
    """K, one row per action, flattened row-major: (m · n) values."""
    target: tuple[float, ...] = (float(np.pi / 2), 0.0)
    """x^d, the state the feedback regulates to (angle columns wrapped)."""
    feedforward: tuple[float, ...] = (-4.016426305970149,)
    """u_ff: by default the arm's holding voltage at φ = π/2 (Eq. (6) at rest)."""


class FixedFeedback:
    Config = FixedConfig
    VERSION = "1"

    def __init__(self, config: FixedConfig, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: object = None) -> None:
        n, m = state_spec.size, action_spec.size
        if len(config.gain) != n * m:
            raise ConfigError(f"learner fixed: gain has {len(config.gain)} entries, needs "
                              f"{n * m} ({m} actions x {n} states)", f"give {n * m} gains")
        if len(config.target) != n or len(config.feedforward) != m:
            raise ConfigError("learner fixed: target needs one value per state and "
                              "feedforward one per action", f"give {n} and {m} values")
        self._gain = np.asarray(config.gain, dtype=np.float64).reshape(m, n)
        self._target = np.asarray(config.target, dtype=np.float64)
        self._ff = np.asarray(config.feedforward, dtype=np.float64)
        self._wrap = np.asarray(state_spec.wrap, dtype=bool)
        self._low = action_spec.low_array
        self._high = action_spec.high_array

    def reset_trial(self, trial: int, explore: bool) -> None:
        pass

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        e = x - self._target
        e[:, self._wrap] = wrap_angle(e[:, self._wrap])
        # Elementwise products summed per row: no BLAS, so a row never depends on the batch.
        u = self._ff - (e[:, None, :] * self._gain[None, :, :]).sum(axis=2)
        return np.clip(u, self._low, self._high)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        return {}
