"""``random``: actions drawn uniformly within the plant's action bounds. Learns nothing."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec, Transition


@dataclass(frozen=True)
class UniformConfig:
    """No parameters: the bounds come from the plant's action spec."""


class UniformRandom:
    Config = UniformConfig
    VERSION = "1"

    def __init__(self, config: UniformConfig, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: object = None) -> None:
        self._low = action_spec.low_array
        self._high = action_spec.high_array
        if not (np.isfinite(self._low).all() and np.isfinite(self._high).all()):
            raise ConfigError("learner random needs finite action bounds",
                              "use a plant with bounded actions")
        self._rngs = list(rngs)
        self._m = action_spec.size

    def reset_trial(self, trial: int, explore: bool) -> None:
        pass

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        # One draw per row from that row's own stream: batch grouping cannot change a row.
        unit = np.stack([g.random(self._m) for g in self._rngs])
        return self._low + unit * (self._high - self._low)

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        return {}
