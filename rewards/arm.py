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

import numba
import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec, wrap_angle

SHAPES = {"quadratic": 0, "absolute": 1, "sqrt": 2}
"""Kernel codes of the shapes (``_setpoint_row``)."""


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

    def compiled_kernel(self) -> kernels.Kernel | None:
        """``_setpoint_row``'s parameters (``bench.kernels``), or None where it would not give
        the same numbers: a subclass that changes a formula, or more than two state or one
        action columns (numpy's row sums of three or more terms start from 0 and may add in
        another order than a plain loop)."""
        if type(self).name not in SHAPES or not kernels.unchanged(
                self, _SetPoint, "error", "components", "__call__", "action_gradient") \
                or type(self).shape is not _built_in_shape(type(self)):
            return None
        n, m = self._q.size, self._p.size
        if n > 2 or m > 1:
            return None
        params = np.concatenate((self._target, self._q, self._p))
        flags = np.array([SHAPES[type(self).name], int(self._use_next), int(self._p.any()),
                          *self._wrap.astype(np.int64)], dtype=np.int64)
        return kernels.Kernel("setpoint", params, flags,
                              components=(*self.state_names, "action"))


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


_SHAPE_CLASSES = {"quadratic": "Quadratic", "absolute": "Absolute", "sqrt": "SquareRoot"}
"""The classes whose ``shape`` ``_setpoint_row`` computes, by name: naming the classes here
(not the class objects) keeps each reward's code fingerprint (``bench.fingerprint``) to its own
class, so an edit of one formula recomputes only the cells that use it."""


def _built_in_shape(cls: type):
    """The ``shape`` of the built-in class behind ``cls`` (its own or a base's), or None."""
    want = _SHAPE_CLASSES.get(getattr(cls, "name", None))
    for c in cls.__mro__:
        if c.__module__ == __name__ and c.__qualname__ == want:
            return vars(c)["shape"]
    return None


@numba.njit(cache=True, inline="always")
def _wrap(a):  # pragma: no cover - jit
    """``bench.types.wrap_angle`` of one value (numba's np.mod is numpy's remainder)."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


@kernels.row_kernel
def _setpoint_row(params, flags, x, u, x_next, parts):  # pragma: no cover - jit
    """One row of ``_SetPoint.__call__`` and ``components`` with the kernel's parameters
    (target, q, p; flags: shape, state, P ≠ 0, wrap per state): writes the components
    (−q_i·shape(e_i) per state, then −Σ p u²) into ``parts`` and returns the reward, by the
    numpy code's operations in its order: r = −(q_0 s_0 + q_1 s_1) [− p u u]."""
    n = x.shape[0]
    m = u.shape[0]
    shape = flags[0]
    use_next = flags[1] != 0
    any_p = flags[2] != 0
    total = 0.0
    for i in range(n):
        e = params[i] - (x_next[i] if use_next else x[i])
        if flags[3 + i] != 0:
            e = _wrap(e)
        if shape == 0:
            s = e * e
        elif shape == 1:
            s = np.abs(e)
        else:
            s = np.sqrt(np.abs(e))
        q = params[n + i]
        parts[i] = (-q) * s
        total = q * s if i == 0 else total + q * s
    r = -total
    act = 0.0
    for j in range(m):
        p = params[2 * n + j]
        t = p * u[j] * u[j]
        act = t if j == 0 else act + t
    parts[n] = -act
    if any_p:
        r = r - act
    return r


@kernels.row_kernel
def _setpoint_action_gradient(params, n, u, out):  # pragma: no cover - jit
    """``_SetPoint.action_gradient`` of one row: ∂ρ/∂u_j = (−2 p_j) u_j."""
    for j in range(u.shape[0]):
        out[j] = (-2.0 * params[2 * n + j]) * u[j]
