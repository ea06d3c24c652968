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

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError, ContractError
from bench.types import ArraySpec, clip_kernel
from plants.unicycle import distance_bearing_row

STATE_NAMES = ("x", "y", "theta", "goal_x", "goal_y", "goal_d0")
EVENTS = ("goal", "collision")


class NavRewardState(NamedTuple):
    """A navigation reward's numbers (``kernel_params``) as its row kernel reads them."""

    p: np.ndarray


class _NavReward:
    """Common part: the state layout check, the events and the sum of the parts; a subclass
    gives its row kernel (``_row``), its parameters and the names of its parts."""

    TEST_PLANT = "unicycle"
    """The plant the contract checker drives this reward with (it needs a navigation state)."""
    VERSION = "1"
    name = "?"
    PARTS: tuple[str, ...] = ()
    """The names of the additive parts the row kernel writes, in order."""
    _row: object = None

    def __init__(self, config, state_spec: ArraySpec, action_spec: ArraySpec) -> None:
        if tuple(state_spec.names[:6]) != STATE_NAMES:
            raise ConfigError(f"reward {self.name} needs a navigation plant whose state starts "
                              f"with {', '.join(STATE_NAMES)}; got {', '.join(state_spec.names)}",
                              'use plant "unicycle"')
        self.config = config
        self._omega_max = float(action_spec.high[0])
        self._kernel = kernels.RewardKernel(NavRewardState(self.kernel_params()),
                                            type(self)._row, parts=len(self.PARTS),
                                            events=EVENTS)

    def _events(self, events: dict[str, np.ndarray] | None, batch: int) -> np.ndarray:
        if not events or any(name not in events for name in EVENTS):
            raise ContractError(f"reward {self.name} needs the plant's events 'goal' and "
                                "'collision'", "call it with the events of plant.step_events")
        for name in EVENTS:
            e = np.asarray(events[name])
            if e.shape != (batch,):
                raise ContractError(f"reward {self.name}: event {name} has shape {e.shape}",
                                    f"give ({batch},) arrays")
        return kernels.events_array(events, EVENTS, batch)

    def _rows(self, x, u, x_next, events) -> tuple[np.ndarray, np.ndarray]:
        return kernels.reward_rows(self._kernel, x, u, x_next, self._events(events, len(x)))

    def terms(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
              events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The additive parts of the reward (e.g. goal, collision, shaping), each (B,); they
        sum to the reward."""
        parts = self._rows(x, u, x_next, events)[1]
        return {name: parts[:, i].copy() for i, name in enumerate(self.PARTS)}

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
        """The sum of the parts, from 0 in their order."""
        return self._rows(x, u, x_next, events)[0]

    def action_gradient(self, u: np.ndarray) -> np.ndarray:
        """Not defined for event rewards: zero (no model-based learner uses them)."""
        return np.zeros_like(u)

    def kernel_params(self) -> np.ndarray:
        raise NotImplementedError

    def kernel(self) -> kernels.RewardKernel | None:
        """The row kernel of this reward (``bench.kernels``), or None for a subclass that
        computes by other code. No components are stored (``components`` is empty)."""
        if not kernels.unchanged(self, _NavReward, "terms", "components", "__call__",
                                 "_events", "_rows", "kernel"):
            return None
        return self._kernel


@kernels.inline
def _parts_sum(parts, n):  # pragma: no cover - jit
    """The parts' sum from 0, in their order."""
    total = 0.0
    for i in range(n):
        total = total + parts[i]
    return total


@kernels.inline
def _event_parts(p, events, parts):  # pragma: no cover - jit
    """The sparse reward's parts: goal_reward · goal, collision_reward · collision."""
    parts[0] = p[0] * events[0]
    parts[1] = p[1] * events[1]


@kernels.row_kernel
def _sparse_row(s, b, x, u, x_next, events, parts):  # pragma: no cover - jit
    """r = goal_reward · goal + collision_reward · collision."""
    _event_parts(s.p, events, parts)
    return _parts_sum(parts, 2)


@kernels.inline
def _potential(p, x):  # pragma: no cover - jit
    """Φ(s) = −k_d · distance − k_ψ · |bearing| / π of one state row."""
    d, bearing = distance_bearing_row(x)
    return -p[2] * d - p[3] * np.abs(bearing) / np.pi


@kernels.row_kernel
def _shaped_row(s, b, x, u, x_next, events, parts):  # pragma: no cover - jit
    """sparse + γ Φ(s') − Φ(s)."""
    _event_parts(s.p, events, parts)
    phi1 = _potential(s.p, x_next)
    phi0 = _potential(s.p, x)
    parts[2] = s.p[4] * phi1 - phi0
    return _parts_sum(parts, 3)


@kernels.jit
def _potential_rows(p, x, out):  # pragma: no cover - jit
    for b in range(x.shape[0]):
        out[b] = _potential(p, x[b])


@kernels.row_kernel
def _robotis_row(s, b, x, u, x_next, events, parts):  # pragma: no cover - jit
    """The ROBOTIS parts (heading_distance, goal, collision) of one row (module docstring);
    p = (scale, goal_reward, collision_reward, yaw_gain, round_yaw, min_goal_distance,
    omega_max). 2^x is libm's exp2 (numpy's SIMD exp2 is another function, see
    ``Robotis.VERSION``)."""
    p = s.p
    d, heading = distance_bearing_row(x_next)
    goal, collision = events[0], events[1]
    scale, goal_reward, collision_reward, yaw_gain = p[0], p[1], p[2], p[3]
    round_yaw, min_d, om = p[4] != 0.0, p[5], p[6]
    a = 2.0 - 2.0 * clip_kernel(u[0], -om, om) / om
    angle = -np.pi / 4 + heading + (np.pi / 8) * a + np.pi / 2
    f = 0.25 + np.mod(0.5 * angle, 2 * np.pi) / np.pi
    frac = f - np.trunc(f) if np.isfinite(f) else (f if f != f else 0.0)  # np.modf(f)[0], f ≥ 0
    yaw = yaw_gain * (1.0 - 4.0 * np.abs(0.5 - frac))
    if round_yaw:
        yaw = np.round(yaw, 2)
    d0 = np.maximum(x_next[5], min_d)
    product = yaw * np.exp2(d / d0)
    event = (goal > 0) or (collision > 0)
    parts[0] = scale * (0.0 if event else product)
    parts[1] = scale * goal_reward * (0.0 if collision > 0 else goal)
    parts[2] = scale * collision_reward * collision
    return _parts_sum(parts, 3)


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
    PARTS = ("goal", "collision")
    _row = _sparse_row

    def kernel_params(self) -> np.ndarray:
        return np.array([self.config.goal_reward, self.config.collision_reward])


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
    PARTS = ("goal", "collision", "shaping")
    _row = _shaped_row

    def kernel_params(self) -> np.ndarray:
        c = self.config
        return np.array([c.goal_reward, c.collision_reward, c.k_d, c.k_psi, c.gamma])

    def potential(self, x: np.ndarray) -> np.ndarray:
        """Φ(s) = −k_d · distance − k_ψ · |bearing| / π, (B,)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        out = np.empty(x.shape[0])
        _potential_rows(self._kernel.state.p, x, out)
        return out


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

    numpy's ``exp2`` is a SIMD function of its own on AVX-512 machines (it differs from libm's
    in the last bit for some arguments, and from one CPU to another), which compiled
    code cannot reproduce; version 2 uses libm's ``exp2`` everywhere (version 1 used numpy's).
    """

    Config = RobotisConfig
    VERSION = "2"
    name = "robotis"
    PARTS = ("heading_distance", "goal", "collision")
    _row = _robotis_row

    def kernel_params(self) -> np.ndarray:
        c = self.config
        return np.array([c.scale, c.goal_reward, c.collision_reward, c.yaw_gain,
                         1.0 if c.round_yaw else 0.0, c.min_goal_distance, self._omega_max])
