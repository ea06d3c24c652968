"""The three state rewards of Engel et al. (``001_04568ab9104054c1``) for a set-point task.

With e = x^d − x (the angle part wrapped to (−π, π]):

- ``quadratic``  ρ = −(e^T Q e) − u^T P u                       (Eq. (3))
- ``absolute``   ρ = −(q_φ |e_φ| + q_ω |e_ω|) − u^T P u          (Eq. (10))
- ``sqrt``       ρ = −(q_φ √|e_φ| + q_ω √|e_ω|) − u^T P u        (Eq. (11))

Eqs. (10) and (11) carry no action term; P (default 0, as in the paper) is offered on all three
for symmetry. By Eq. (3) the reward sees x_{k+1} (``state = "next"``, the default); the author's
code used x_k (``state = "current"``), kept as an option for the ablation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec, wrap_angle


@dataclass(frozen=True)
class SetPointConfig:
    target: tuple[float, ...] = (float(np.pi / 2), 0.0)
    """Desired state x^d = [π/2, 0] (Sec. 3)."""
    q: tuple[float, ...] = (5.0, 0.1)
    """Diagonal of Q: q_φ = 5, q_ω = 0.1 (Sec. 3)."""
    p: tuple[float, ...] = (0.0,)
    """Diagonal of P, the action weight; P = 0 in the paper (Sec. 3)."""
    state: Literal["next", "current"] = "next"
    """Which state the reward sees: x_{k+1} (Eq. (3)) or x_k (the original code)."""

    def __post_init__(self) -> None:
        if any(v < 0 for v in self.q + self.p):
            raise ConfigError("reward: weights q and p must be >= 0", "use non-negative weights")


class _SetPoint:
    Config = SetPointConfig
    VERSION = "1"

    def __init__(self, config: SetPointConfig, state_spec: ArraySpec,
                 action_spec: ArraySpec) -> None:
        n, m = state_spec.size, action_spec.size
        for name, values, size in (("target", config.target, n), ("q", config.q, n),
                                   ("p", config.p, m)):
            if len(values) != size:
                raise ConfigError(f"reward {self.name}: {name} has {len(values)} entries, the "
                                  f"plant has {size}", f"give {size} values for {name}")
        self.config = config
        self.state_names = state_spec.names
        self._target = np.asarray(config.target, dtype=np.float64)
        self._q = np.asarray(config.q, dtype=np.float64)
        self._p = np.asarray(config.p, dtype=np.float64)
        self._wrap = np.asarray(state_spec.wrap, dtype=bool)
        self._use_next = config.state == "next"

    name = "?"

    def error(self, x: np.ndarray, x_next: np.ndarray) -> np.ndarray:
        """e = x^d − x of the state the reward sees, angle columns wrapped."""
        e = self._target - (x_next if self._use_next else x)
        if self._wrap.any():
            e[:, self._wrap] = wrap_angle(e[:, self._wrap])
        return e

    def shape(self, e: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def components(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                   events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Per-state-component terms (Eq. (8): the position and velocity parts) and the action
        term; they sum to the reward."""
        terms = -self._q * self.shape(self.error(x, x_next))
        parts = {name: terms[:, i] for i, name in enumerate(self.state_names)}
        parts["action"] = -np.sum(self._p * u * u, axis=1)
        return parts

    def __call__(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                 events: dict[str, np.ndarray] | None = None) -> np.ndarray:
        r = -np.sum(self._q * self.shape(self.error(x, x_next)), axis=1)
        if self._p.any():
            r = r - np.sum(self._p * u * u, axis=1)
        return r

    def action_gradient(self, u: np.ndarray) -> np.ndarray:
        """∂ρ/∂u = −2 P u (zero when P = 0)."""
        return -2.0 * self._p * u


class Quadratic(_SetPoint):
    """ρ = −(x^d − x)^T Q (x^d − x) − u^T P u, Eq. (3)."""

    name = "quadratic"

    def shape(self, e: np.ndarray) -> np.ndarray:
        return e * e


class Absolute(_SetPoint):
    """ρ = −(q_φ |φ^d − φ| + q_ω |ω^d − ω|), Eq. (10)."""

    name = "absolute"

    def shape(self, e: np.ndarray) -> np.ndarray:
        return np.abs(e)


class SquareRoot(_SetPoint):
    """ρ = −(q_φ √|φ^d − φ| + q_ω √|ω^d − ω|), Eq. (11)."""

    name = "sqrt"

    def shape(self, e: np.ndarray) -> np.ndarray:
        return np.sqrt(np.abs(e))
