"""The 1-DOF robot arm of Engel et al. (``001_04568ab9104054c1``), Eq. (6) and Table 1.

    J ω̇ = M g l sin φ − (b + K²/R) ω + (K/R) u,    φ̇ = ω        (Eq. (6))

φ = 0 points up, φ = π hangs down. The input is held over the sample (zero-order hold),
saturated to ±u_max, and integrated by classical RK4 with ``substeps`` sub-steps per sample,
as the original code does; φ is wrapped to (−π, π] after each sample, ω is not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec, LinkScene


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
        self._kernel = kernels.PlantKernel(
            ArmState(self._a_grav, self._a_damp, self._a_in, float(c.u_max),
                     self.dt / c.substeps, int(c.substeps)), _step_row)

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
        """ω̇ of Eq. (6), elementwise (``_omega_dot``, the formula the step integrates)."""
        return _omega_dot(np.asarray(phi, dtype=np.float64), np.asarray(omega, dtype=np.float64),
                          np.asarray(u, dtype=np.float64), self._a_grav, self._a_damp,
                          self._a_in)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One sample: saturate u, hold it, RK4 with ``substeps`` sub-steps, wrap φ
        (``_step_row`` on every row)."""
        return kernels.step_rows(self._kernel, x, u)[0]

    def kernel(self) -> kernels.PlantKernel | None:
        """The row kernel of ``step`` (``bench.kernels``), or None if a subclass changes
        ``step``."""
        if not kernels.unchanged(self, Arm, "step", "kernel"):
            return None
        return self._kernel

    def scene(self) -> LinkScene:
        """What the viewer logs draw: the link of length l at φ (Eq. (6): 0 up, π down), and
        the reward's target angle."""
        return LinkScene(name="arm", angle="phi", length=float(self.config.l))


class ArmState(NamedTuple):
    """The arm's constants in the form its row kernel uses (Eq. (6) divided by J)."""

    a_grav: float
    """M g l / J."""
    a_damp: float
    """(b + K²/R) / J."""
    a_in: float
    """(K/R) / J."""
    u_max: float
    h: float
    """The RK4 sub-step T_s / substeps."""
    substeps: int


@kernels.inline
def _omega_dot(phi, omega, u, a_grav, a_damp, a_in):  # pragma: no cover - jit
    """ω̇ of Eq. (6): (M g l sin φ − (b + K²/R) ω + (K/R) u) / J."""
    return a_grav * np.sin(phi) - a_damp * omega + a_in * u


@kernels.inline
def _rk4(phi, omega, u, a_grav, a_damp, a_in, u_max, h, substeps):  # pragma: no cover - jit
    """One sample of one row: saturate u, RK4 with ``substeps`` sub-steps of Eq. (6), wrap φ;
    returns (φ', ω')."""
    v = min(max(u, -u_max), u_max)
    for _ in range(substeps):
        k1p = omega
        k1w = _omega_dot(phi, omega, v, a_grav, a_damp, a_in)
        k2p = omega + 0.5 * h * k1w
        k2w = _omega_dot(phi + 0.5 * h * k1p, k2p, v, a_grav, a_damp, a_in)
        k3p = omega + 0.5 * h * k2w
        k3w = _omega_dot(phi + 0.5 * h * k2p, k3p, v, a_grav, a_damp, a_in)
        k4p = omega + h * k3w
        k4w = _omega_dot(phi + h * k3p, k4p, v, a_grav, a_damp, a_in)
        phi = phi + (h / 6.0) * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        omega = omega + (h / 6.0) * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
    return np.pi - np.mod(np.pi - phi, 2.0 * np.pi), omega  # wrap to (-pi, pi]


@kernels.row_kernel
def _step_row(s, b, x, u, x_next, events):  # pragma: no cover - jit
    """The arm's step of one row (``Arm.step``): x_next = RK4 sample of (x, u); no events."""
    x_next[0], x_next[1] = _rk4(x[0], x[1], u[0], s.a_grav, s.a_damp, s.a_in, s.u_max, s.h,
                                s.substeps)
