"""The 1-DOF robot arm of Engel et al. (``001_04568ab9104054c1``), Eq. (6) and Table 1.

    J ω̇ = M g l sin φ − (b + K²/R) ω + (K/R) u,    φ̇ = ω        (Eq. (6))

φ = 0 points up, φ = π hangs down. The input is held over the sample (zero-order hold),
saturated to ±u_max, and integrated by classical RK4 with ``substeps`` sub-steps per sample,
as the original code does; φ is wrapped to (−π, π] after each sample, ω is not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec


@dataclass(frozen=True)
class ArmConfig:
    """Table 1 of the paper; every constant can be overridden from a grid file."""

    J: float = 1.91e-4
    """Arm and payload inertia [kg m²] (Table 1)."""
    M: float = 5.50e-2
    """Payload mass [kg] (Table 1)."""
    g: float = 9.81
    """Acceleration due to gravity [m/s²] (Table 1)."""
    l: float = 4.20e-2  # noqa: E741 - the paper's symbol
    """Robot arm length [m] (Table 1)."""
    b: float = 3e-6
    """Damping [N m s] (Table 1)."""
    K: float = 5.36e-2
    """Torque constant [N m / A] (Table 1)."""
    R: float = 9.50
    """Rotor resistance [Ω] (Table 1)."""
    dt: float = 0.02
    """Sampling period T_s [s] (Table 1)."""
    u_max: float = 10.0
    """Input saturation [V] (Sec. 3: the motor voltage ranges from −10 V to +10 V)."""
    substeps: int = 10
    """RK4 sub-steps per sample (the original code's integrator)."""
    phi0: float = float(np.pi)
    """Start angle [rad]: x_0 = [π, 0] (Sec. 3, pointing down)."""
    omega0: float = 0.0
    """Start angular velocity [rad/s]."""

    def __post_init__(self) -> None:
        for name in ("J", "R", "dt", "u_max"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"plant arm: {name} must be > 0, got {getattr(self, name)}",
                                  f"set a positive {name}")
        if self.substeps < 1:
            raise ConfigError(f"plant arm: substeps must be >= 1, got {self.substeps}",
                              "set substeps to 1 or more")


class Arm:
    """Batched 1-DOF arm: x = [φ, ω] of shape (B, 2), u = [voltage] of shape (B, 1)."""

    Config = ArmConfig
    VERSION = "1"

    def __init__(self, config: ArmConfig) -> None:
        self.config = config
        self.dt = config.dt
        self.state_spec = ArraySpec(names=("phi", "omega"), units=("rad", "rad/s"),
                                    low=(-np.pi, -np.inf), high=(np.pi, np.inf),
                                    wrap=(True, False))
        self.action_spec = ArraySpec(names=("u",), units=("V",), low=(-config.u_max,),
                                     high=(config.u_max,))
        c = config
        self._a_grav = c.M * c.g * c.l / c.J
        self._a_damp = (c.b + c.K * c.K / c.R) / c.J
        self._a_in = (c.K / c.R) / c.J

    def holding_voltage(self, phi: float) -> float:
        """The u that balances gravity at rest at angle φ (Eq. (6) with ω̇ = ω = 0)."""
        c = self.config
        return -c.M * c.g * c.l * c.R * np.sin(phi) / c.K

    def initial_state(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        x0 = np.empty((len(rngs), 2))
        x0[:, 0] = self.config.phi0
        x0[:, 1] = self.config.omega0
        return x0

    def derivative(self, phi: np.ndarray, omega: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ω̇ of Eq. (6), elementwise."""
        return self._a_grav * np.sin(phi) - self._a_damp * omega + self._a_in * u

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One sample: saturate u, hold it, RK4 with ``substeps`` sub-steps, wrap φ."""
        out = np.empty_like(x)
        _rk4_rows(x, u, out, self._a_grav, self._a_damp, self._a_in, self.config.u_max,
                  self.dt / self.config.substeps, self.config.substeps)
        return out

    def compiled_kernel(self) -> kernels.Kernel | None:
        """The compiled step of the fast trial loops (``bench.kernels``): ``_rk4_row`` with the
        arguments ``step`` passes, or None if a subclass changes ``step``."""
        if not kernels.unchanged(self, Arm, "step"):
            return None
        c = self.config
        return kernels.Kernel("arm", np.array([self._a_grav, self._a_damp, self._a_in, c.u_max,
                                               self.dt / c.substeps, float(c.substeps)]))


@numba.njit(cache=True, inline="always")
def _rk4_row(phi, omega, u, a_grav, a_damp, a_in, u_max, h, substeps):  # pragma: no cover - jit
    """One sample of one row: saturate u, RK4 with ``substeps`` sub-steps, wrap φ; returns
    (φ', ω'). The plant's step and the compiled trial loops (learners/fused.py) both call it,
    so they compute the same numbers."""
    v = min(max(u, -u_max), u_max)
    for _ in range(substeps):
        k1p = omega
        k1w = a_grav * np.sin(phi) - a_damp * omega + a_in * v
        k2p = omega + 0.5 * h * k1w
        k2w = a_grav * np.sin(phi + 0.5 * h * k1p) - a_damp * k2p + a_in * v
        k3p = omega + 0.5 * h * k2w
        k3w = a_grav * np.sin(phi + 0.5 * h * k2p) - a_damp * k3p + a_in * v
        k4p = omega + h * k3w
        k4w = a_grav * np.sin(phi + h * k3p) - a_damp * k4p + a_in * v
        phi = phi + (h / 6.0) * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        omega = omega + (h / 6.0) * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
    return np.pi - np.mod(np.pi - phi, 2.0 * np.pi), omega  # wrap to (-pi, pi]


@numba.njit(cache=True)
def _rk4_rows(x, u, out, a_grav, a_damp, a_in, u_max, h, substeps):  # pragma: no cover - jit
    # Scalar code per row: a row's result cannot depend on the batch (no SIMD tails).
    for i in range(x.shape[0]):
        out[i, 0], out[i, 1] = _rk4_row(x[i, 0], x[i, 1], u[i, 0], a_grav, a_damp, a_in, u_max,
                                        h, substeps)
