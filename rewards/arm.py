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
from typing import Literal, NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec, wrap_angle_kernel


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


class SetPointState(NamedTuple):
    """What ``_setpoint_row`` reads: the shape of the reward (a scalar function, through its
    address) and its numbers."""

    shape: kernels.Fn
    target: np.ndarray
    q: np.ndarray
    p: np.ndarray
    wrap: np.ndarray
    use_next: bool
    any_p: bool


class _SetPoint:
    """A set-point reward ρ = −Σ_i q_i shape(e_i) − u^T P u with e = x^d − x; a subclass gives
    ``shape``, the scalar function of one error component (plain Python that numba compiles:
    it is the formula both the batched calls and the compiled trial loop run)."""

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
        p = np.asarray(config.p, dtype=np.float64)
        self._kernel = kernels.RewardKernel(
            SetPointState(kernels.Fn(type(self).shape, kernels.SCALAR),
                          np.asarray(config.target, dtype=np.float64),
                          np.asarray(config.q, dtype=np.float64), p,
                          np.asarray(state_spec.wrap, dtype=np.bool_), config.state == "next",
                          bool(p.any())),
            _setpoint_row, parts=n + 1, components=(*self.state_names, "action"),
            gradient=_setpoint_gradient)

    name = "?"

    @staticmethod
    def shape(e: float) -> float:
        raise NotImplementedError

    def _rows(self, x, u, x_next, events) -> tuple[np.ndarray, np.ndarray]:
        return kernels.reward_rows(self._kernel, x, u, x_next, np.zeros((len(x), 0)))

    def components(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                   events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Per-state-component terms (Eq. (8): the position and velocity parts) and the action
        term; they sum to the reward."""
        parts = self._rows(x, u, x_next, events)[1]
        return {name: parts[:, i] for i, name in enumerate(self._kernel.components)}

    def __call__(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                 events: dict[str, np.ndarray] | None = None) -> np.ndarray:
        return self._rows(x, u, x_next, events)[0]

    def action_gradient(self, u: np.ndarray) -> np.ndarray:
        """∂ρ/∂u = −2 P u (zero when P = 0)."""
        return kernels.gradient_rows(self._kernel, u)

    def kernel(self) -> kernels.RewardKernel | None:
        """The row kernels of this reward (``bench.kernels``), or None for a subclass that
        computes by other code than ``shape``."""
        if not kernels.unchanged(self, _SetPoint, "components", "__call__", "action_gradient",
                                 "_rows", "kernel"):
            return None
        return self._kernel


class Quadratic(_SetPoint):
    """ρ = −(x^d − x)^T Q (x^d − x) − u^T P u, Eq. (3)."""

    name = "quadratic"

    @staticmethod
    def shape(e: float) -> float:
        """e², the quadratic form of Eq. (3) for a diagonal Q."""
        return e * e


class Absolute(_SetPoint):
    """ρ = −(q_φ |φ^d − φ| + q_ω |ω^d − ω|), Eq. (10)."""

    name = "absolute"

    @staticmethod
    def shape(e: float) -> float:
        """|e|, Eq. (10)."""
        return abs(e)


class SquareRoot(_SetPoint):
    """ρ = −(q_φ √|φ^d − φ| + q_ω √|ω^d − ω|), Eq. (11)."""

    name = "sqrt"

    @staticmethod
    def shape(e: float) -> float:
        """√|e|, Eq. (11)."""
        return np.sqrt(abs(e))


@kernels.row_kernel
def _setpoint_row(s, b, x, u, x_next, events, parts):  # pragma: no cover - jit
    """One row of a set-point reward: the components −q_i·shape(e_i) per state, then
    −Σ_j p_j u_j², into ``parts``; returns r = −(q_0 s_0 + q_1 s_1 + …) [− Σ p u²], the terms
    summed left to right. e = x^d − x of the state the reward sees, angles wrapped."""
    n = x.shape[0]
    m = u.shape[0]
    total = 0.0
    for i in range(n):
        e = s.target[i] - (x_next[i] if s.use_next else x[i])
        if s.wrap[i]:
            e = wrap_angle_kernel(e)
        v = s.shape(e)
        q = s.q[i]
        parts[i] = (-q) * v
        total = q * v if i == 0 else total + q * v
    r = -total
    act = 0.0
    for j in range(m):
        t = s.p[j] * u[j] * u[j]
        act = t if j == 0 else act + t
    parts[n] = -act
    if s.any_p:
        r = r - act
    return r


@kernels.row_kernel
def _setpoint_gradient(s, b, u, out):  # pragma: no cover - jit
    """∂ρ/∂u_j = (−2 p_j) u_j of one row."""
    for j in range(u.shape[0]):
        out[j] = (-2.0 * s.p[j]) * u[j]
