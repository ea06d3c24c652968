"""Rewards of the navigation task (plant ``unicycle``): ``sparse``, ``shaped``, ``robotis``.

They read the plant's state columns (x, y, theta, goal_x, goal_y, goal_d0) and its events
``goal`` and ``collision`` (0/1 per row), which every step of the plant reports.

- ``sparse``:  r = +1 on reaching a goal, −1 on a collision, 0 otherwise.
- ``shaped``:  sparse + γ Φ(s') − Φ(s), potential-based shaping (Ng, Harada & Russell 1999)
  with Φ(s) = −k_d · distance(s) − k_ψ · |bearing(s)| / π. γ = 1 (default) is the average-reward
  form (no γ appears: the shaping telescopes); γ < 1 is the form that leaves the optimal policy
  of a γ-discounted learner unchanged.

  **At a goal** the plant respawns the goal within the step, so s' holds the *new* goal and
  Φ(s') is measured to it (likewise after a collision s' is the start pose). Φ is a function of
  the whole state s = (pose, goal), so the shaping terms telescope over any trajectory:
  Σ_k [Φ(s_{k+1}) − Φ(s_k)] = Φ(s_T) − Φ(s_0) exactly, respawns included. The price is a drop of
  Φ at every goal (the new goal is far), which cancels the progress credited on the way: shaping
  changes no policy's average reward, only how soon the learner sees the way to the goal.
- ``robotis``: the reward of the ROBOTIS TurtleBot3 machine-learning example (ROS 1 package
  ``turtlebot3_machine_learning``, ``turtlebot3_dqn/src/turtlebot3_dqn/environment_stage_*.py``,
  ``Env.setReward``), a heading × distance product::

      angle   = −π/4 + heading + (π/8) a + π/2
      yaw     = 1 − 4 |0.5 − frac(0.25 + ((0.5 angle) mod 2π) / π)|    (a triangle wave, [−1, 1])
      r       = round(5 yaw, 2) · 2^(distance / goal_distance)
      r       = +200 on reaching the goal, −200 on a collision (replacing the product)

  with ``heading`` and ``distance`` those of the new state s', ``goal_distance`` the distance at
  which the goal was spawned (state column goal_d0) and ``a`` the action index of its 5 discrete
  actions ω_a = (2 − a) · ω_max / 2. For our continuous ω we use the continuous index
  a = 2 − 2ω/ω_max (equal at the 5 discrete actions); the yaw term is then
  1 − 2|wrap(heading − (π/4) ω/ω_max)|/π: largest when the turn rate matches the bearing.
  ``scale`` multiplies the whole reward: 1/200 by default, so that a goal is worth +1 as in
  ``sparse`` (and the learners' step sizes fit all three rewards); 1 gives the original numbers.
  goal_distance is floored at goal_radius (0.2 m) for states no run produces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from bench import kernels
from bench.errors import ConfigError, ContractError
from bench.types import ArraySpec

STATE_NAMES = ("x", "y", "theta", "goal_x", "goal_y", "goal_d0")
EVENTS = ("goal", "collision")


def _distance_bearing(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and bearing (robot frame, (−π, π]) to the goal, each (B,)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    d = np.empty(x.shape[0])
    b = np.empty(x.shape[0])
    _distance_bearing_rows(x, d, b)
    return d, b


@kernels.row_kernel
def _distance_bearing_row(x):  # pragma: no cover - jit
    """Distance and bearing (robot frame, (−π, π]) to the goal of one state row."""
    dx = x[3] - x[0]
    dy = x[4] - x[1]
    return math.hypot(dx, dy), np.pi - np.mod(np.pi - (math.atan2(dy, dx) - x[2]), 2.0 * np.pi)


@numba.njit(cache=True)
def _distance_bearing_rows(x, d, b):  # pragma: no cover - jit
    for i in range(x.shape[0]):
        d[i], b[i] = _distance_bearing_row(x[i])


SPARSE, SHAPED, ROBOTIS = 0, 1, 2
"""Kernel codes of the rewards (``_nav_parts``)."""


@numba.njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - jit
    """numpy's clip of one float: NaN stays NaN, else max(v, lo) then min(·, hi)."""
    if v != v:
        return v
    w = v if v > lo else lo
    return w if w < hi else hi


@kernels.row_kernel
def _robotis_row(p, x_next, omega, goal, collision, out):  # pragma: no cover - jit
    """The ROBOTIS parts of one row (module docstring) into out (heading_distance, goal,
    collision); p = (scale, goal_reward, collision_reward, yaw_gain, round_yaw,
    min_goal_distance, omega_max). The numpy formulas' operations in their order; 2^x is
    libm's exp2 (numpy's SIMD exp2 is another function, see ``Robotis.VERSION``)."""
    d, heading = _distance_bearing_row(x_next)
    _robotis_parts(p, x_next, omega, goal, collision, out, d, heading)


@kernels.row_kernel
def _robotis_parts(p, x_next, omega, goal, collision, out, d, heading):  # pragma: no cover
    """``_robotis_row`` given (d, heading) = ``_distance_bearing_row(x_next)``."""
    scale, goal_reward, collision_reward, yaw_gain = p[0], p[1], p[2], p[3]
    round_yaw, min_d, om = p[4] != 0.0, p[5], p[6]
    a = 2.0 - 2.0 * _clip(omega, -om, om) / om
    angle = -np.pi / 4 + heading + (np.pi / 8) * a + np.pi / 2
    f = 0.25 + np.mod(0.5 * angle, 2 * np.pi) / np.pi
    frac = f - np.trunc(f) if np.isfinite(f) else (f if f != f else 0.0)  # np.modf(f)[0], f ≥ 0
    yaw = yaw_gain * (1.0 - 4.0 * np.abs(0.5 - frac))
    if round_yaw:
        yaw = np.round(yaw, 2)
    d0 = np.maximum(x_next[5], min_d)
    product = yaw * np.exp2(d / d0)
    event = (goal > 0) or (collision > 0)
    out[0] = scale * (0.0 if event else product)
    out[1] = scale * goal_reward * (0.0 if collision > 0 else goal)
    out[2] = scale * collision_reward * collision


@numba.njit(cache=True)
def _robotis_rows(p, x_next, omega, goal, collision, out):  # pragma: no cover - jit
    for i in range(x_next.shape[0]):
        _robotis_row(p, x_next[i], omega[i], goal[i], collision[i], out[:, i])


@kernels.row_kernel
def _nav_parts(kind, p, x_next, u, goal, collision, parts, d0, b0, d1,
               b1):  # pragma: no cover - jit
    """One row of the reward ``kind`` (SPARSE, SHAPED, ROBOTIS): its parts into ``parts``
    in ``terms``' order, returns their sum from 0 in that order (``__call__``), given the
    distance and bearing to the goal of x (d0, b0; SHAPED) and of x_next (d1, b1; SHAPED,
    ROBOTIS) as ``_distance_bearing_row`` gives them: the compiled trial loop passes the
    plant's observations, the same formulas of the same states."""
    if kind == ROBOTIS:
        _robotis_parts(p, x_next, u[0], goal, collision, parts, d1, b1)
        n = 3
    else:
        parts[0] = p[0] * goal
        parts[1] = p[1] * collision
        n = 2
        if kind == SHAPED:
            phi1 = -p[2] * d1 - p[3] * np.abs(b1) / np.pi
            phi0 = -p[2] * d0 - p[3] * np.abs(b0) / np.pi
            parts[2] = p[4] * phi1 - phi0
            n = 3
    total = 0.0
    for i in range(n):
        total = total + parts[i]
    return total


class _NavReward:
    """Common part: the state layout check, the events and the sum of the parts."""

    TEST_PLANT = "unicycle"
    """The plant the contract checker drives this reward with (it needs a navigation state)."""
    VERSION = "1"
    name = "?"

    def __init__(self, config, state_spec: ArraySpec, action_spec: ArraySpec) -> None:
        if tuple(state_spec.names[:6]) != STATE_NAMES:
            raise ConfigError(f"reward {self.name} needs a navigation plant whose state starts "
                              f"with {', '.join(STATE_NAMES)}; got {', '.join(state_spec.names)}",
                              'use plant "unicycle"')
        self.config = config
        self._omega_max = float(action_spec.high[0])

    def _events(self, events: dict[str, np.ndarray] | None, batch: int) -> tuple[np.ndarray, ...]:
        if not events or any(name not in events for name in EVENTS):
            raise ContractError(f"reward {self.name} needs the plant's events 'goal' and "
                                "'collision'", "call it with the events of plant.step_events")
        out = []
        for name in EVENTS:
            e = np.asarray(events[name], dtype=np.float64)
            if e.shape != (batch,):
                raise ContractError(f"reward {self.name}: event {name} has shape {e.shape}",
                                    f"give ({batch},) arrays")
            out.append(e)
        return tuple(out)

    def parts(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
              goal: np.ndarray, collision: np.ndarray) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def terms(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
              events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The additive parts of the reward (e.g. goal, collision, shaping), each (B,); they
        sum to the reward."""
        goal, collision = self._events(events, x.shape[0])
        return self.parts(x, u, x_next, goal, collision)

    def components(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                   events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """None stored per step (an empty dict): see :meth:`terms` for the parts.

        The runner allocates a (B, trials, steps) array for every component at every step
        (``dict.setdefault`` with an eager ``np.full``), which costs more than the whole step
        for the long continuing runs of this task; the parts are recoverable from the stored
        reward and events (``goal`` and ``collision`` are events, the rest is the remainder).
        """
        return {}

    def __call__(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                 events: dict[str, np.ndarray] | None = None) -> np.ndarray:
        parts = self.terms(x, u, x_next, events)
        total = np.zeros(x.shape[0])
        for v in parts.values():
            total = total + v
        return total

    def action_gradient(self, u: np.ndarray) -> np.ndarray:
        """Not defined for event rewards: zero (no model-based learner uses them)."""
        return np.zeros_like(u)

    KIND = -1
    """``_nav_parts``'s code of this reward."""

    def kernel_params(self) -> np.ndarray:
        raise NotImplementedError

    def compiled_kernel(self) -> kernels.Kernel | None:
        """``_nav_parts``'s parameters (``bench.kernels``), or None for a subclass that changes
        a formula. No components are stored (``components`` is empty)."""
        base = next((c for c in type(self).__mro__
                     if c.__module__ == __name__ and c.__qualname__ in _KERNEL_CLASSES), None)
        if base is None or not kernels.unchanged(self, base, "parts", "terms", "components",
                                                 "__call__", "_events", "kernel_params",
                                                 *base._kernel_methods):
            return None
        return kernels.Kernel("navigation", self.kernel_params(),
                              np.array([self.KIND], dtype=np.int64))

    _kernel_methods: tuple[str, ...] = ()


@dataclass(frozen=True)
class SparseConfig:
    goal_reward: float = 1.0
    """Reward on reaching a goal."""
    collision_reward: float = -1.0
    """Reward on a collision."""


class Sparse(_NavReward):
    """r = goal_reward · goal + collision_reward · collision."""

    Config = SparseConfig
    name = "sparse"
    KIND = SPARSE

    def kernel_params(self) -> np.ndarray:
        return np.array([self.config.goal_reward, self.config.collision_reward])

    def parts(self, x, u, x_next, goal, collision):
        c = self.config
        return {"goal": c.goal_reward * goal, "collision": c.collision_reward * collision}


@dataclass(frozen=True)
class ShapedConfig:
    goal_reward: float = 1.0
    """Reward on reaching a goal."""
    collision_reward: float = -1.0
    """Reward on a collision."""
    k_d: float = 1.0
    """Weight of the distance in Φ [1/m]."""
    k_psi: float = 0.5
    """Weight of |bearing| / π in Φ."""
    gamma: float = 1.0
    """Discount of the shaping term γ Φ(s') − Φ(s); 1 = the average-reward form."""

    def __post_init__(self) -> None:
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"reward shaped: gamma must be in (0, 1], got {self.gamma}",
                              "use 1 for average-reward learners, the learner's γ otherwise")
        if self.k_d < 0 or self.k_psi < 0:
            raise ConfigError("reward shaped: k_d and k_psi must be >= 0", "use >= 0")


class Shaped(_NavReward):
    """sparse + γ Φ(s') − Φ(s), Φ = −k_d · distance − k_ψ · |bearing| / π."""

    Config = ShapedConfig
    name = "shaped"
    KIND = SHAPED
    _kernel_methods = ("potential",)

    def kernel_params(self) -> np.ndarray:
        c = self.config
        return np.array([c.goal_reward, c.collision_reward, c.k_d, c.k_psi, c.gamma])

    def potential(self, x: np.ndarray) -> np.ndarray:
        """Φ(s) = −k_d · distance − k_ψ · |bearing| / π, (B,)."""
        d, b = _distance_bearing(x)
        return -self.config.k_d * d - self.config.k_psi * np.abs(b) / np.pi

    def parts(self, x, u, x_next, goal, collision):
        c = self.config
        return {"goal": c.goal_reward * goal, "collision": c.collision_reward * collision,
                "shaping": c.gamma * self.potential(x_next) - self.potential(x)}


@dataclass(frozen=True)
class RobotisConfig:
    scale: float = 0.005
    """Multiplies the whole reward: 1/200 (default) makes a goal worth +1 as in ``sparse``;
    1 gives the ROBOTIS numbers."""
    goal_reward: float = 200.0
    """The ROBOTIS goal reward (before ``scale``)."""
    collision_reward: float = -200.0
    """The ROBOTIS collision reward (before ``scale``)."""
    yaw_gain: float = 5.0
    """The 5 of round(5 · yaw, 2)."""
    round_yaw: bool = True
    """Round 5 · yaw to 2 decimals as the original does."""
    min_goal_distance: float = 0.2
    """Floor of goal_distance (the goal radius; never reached by states a run produces)."""

    def __post_init__(self) -> None:
        if self.scale <= 0 or self.min_goal_distance <= 0:
            raise ConfigError("reward robotis: scale and min_goal_distance must be > 0",
                              "use positive values")


class Robotis(_NavReward):
    """The heading × distance reward of the ROBOTIS TurtleBot3 DQN example (module docstring).

    The parts are computed by the compiled ``_robotis_row`` (its ``_robotis_parts`` also in the
    compiled trial loop):
    numpy's ``exp2`` is a SIMD function of its own on AVX-512 machines (it differs from libm's
    in the last bit for about 6 % of arguments, and from one CPU to another), which compiled
    code cannot reproduce; version 2 uses libm's ``exp2`` everywhere (version 1 used numpy's).
    """

    Config = RobotisConfig
    VERSION = "2"
    name = "robotis"
    KIND = ROBOTIS
    _kernel_methods = ("yaw_reward",)

    def kernel_params(self) -> np.ndarray:
        c = self.config
        return np.array([c.scale, c.goal_reward, c.collision_reward, c.yaw_gain,
                         1.0 if c.round_yaw else 0.0, c.min_goal_distance, self._omega_max])

    def yaw_reward(self, heading: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """The original's yaw term for a (continuous) action index a = 2 − 2ω/ω_max."""
        a = 2.0 - 2.0 * np.clip(omega, -self._omega_max, self._omega_max) / self._omega_max
        angle = -np.pi / 4 + heading + (np.pi / 8) * a + np.pi / 2
        return 1.0 - 4.0 * np.abs(0.5 - np.modf(0.25 + np.mod(0.5 * angle, 2 * np.pi) / np.pi)[0])

    def parts(self, x, u, x_next, goal, collision):
        x_next = np.ascontiguousarray(x_next, dtype=np.float64)
        out = np.empty((3, x_next.shape[0]))
        _robotis_rows(self.kernel_params(), x_next,
                      np.ascontiguousarray(u[:, 0], dtype=np.float64),
                      np.ascontiguousarray(goal, dtype=np.float64),
                      np.ascontiguousarray(collision, dtype=np.float64), out)
        return {"heading_distance": out[0], "goal": out[1], "collision": out[2]}


_KERNEL_CLASSES = ("Sparse", "Shaped", "Robotis")
"""The classes ``_nav_parts`` computes, by name (not the class objects: each reward's code
fingerprint, ``bench.fingerprint``, then covers its own class only)."""
