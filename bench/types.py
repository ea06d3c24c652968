"""Plugin interfaces. The leading axis of every array is the batch of experiments (seeds).

B experiments step together, one row per seed: states ``(B, n)``, actions ``(B, m)``,
rewards ``(B,)``. Nothing in a plant, reward or learner reduces over axis 0, so row i depends
on seed i alone and any grouping of seeds into batches gives bit-identical results.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from bench import kernels
from bench.errors import ContractError


@dataclass(frozen=True)
class ArraySpec:
    """What one row of a batched array holds: ``(B, *shape)`` float64 values.

    ``names`` and ``units`` label each column (``phi``/``rad``); ``wrap`` marks the columns
    that are angles wrapped to (−π, π]; ``low``/``high`` are bounds (±inf where unbounded).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    wrap: tuple[bool, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.names)
        wrap = self.wrap or (False,) * n
        object.__setattr__(self, "wrap", tuple(bool(w) for w in wrap))
        for part in ("units", "low", "high", "wrap"):
            if len(getattr(self, part)) != n:
                raise ContractError(f"ArraySpec {part} has {len(getattr(self, part))} "
                                    f"entries for {n} names", "give one per column")

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.size,)

    @property
    def low_array(self) -> np.ndarray:
        return np.asarray(self.low, dtype=np.float64)

    @property
    def high_array(self) -> np.ndarray:
        return np.asarray(self.high, dtype=np.float64)

    def validate(self, array: Any, batch: int, what: str = "array") -> np.ndarray:
        """Return ``array`` if it is a float64 ``(batch, size)`` array, else raise ContractError."""
        if not isinstance(array, np.ndarray):
            raise ContractError(f"{what} is a {type(array).__name__}, not a numpy array",
                                "return np.ndarray")
        if array.shape != (batch, self.size):
            raise ContractError(f"{what} has shape {array.shape}, expected {(batch, self.size)}",
                                "keep the batch axis first")
        if array.dtype != np.float64:
            raise ContractError(f"{what} has dtype {array.dtype}, expected float64",
                                "compute in float64")
        return array


@dataclass(frozen=True)
class Transition:
    """One batched step ``x_k --u_k--> x_{k+1}`` with reward ``r_{k+1}``, as a learner sees it.

    ``x`` and ``x_next`` are the plant's observations (its state unless the plant defines
    ``observe``).

    ``explore`` is False in the final (greedy) trial: no exploration and no actor update.
    ``active`` is False for rows that diverged earlier; a learner leaves their state alone.
    """

    x: np.ndarray
    u: np.ndarray
    reward: np.ndarray
    x_next: np.ndarray
    step: int
    trial: int
    explore: bool
    active: np.ndarray
    events: dict[str, np.ndarray] = field(default_factory=dict)
    """The plant's events of this step (e.g. ``goal``, ``collision``), each ``(B,)``."""


@runtime_checkable
class Plant(Protocol):
    """A batched, deterministic plant. ``step`` saturates u, is pure and draws no random numbers."""

    Config: ClassVar[type]
    VERSION: ClassVar[str]
    dt: float
    state_spec: ArraySpec
    action_spec: ArraySpec

    def __init__(self, config: Any) -> None: ...

    def initial_state(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """``(len(rngs), n)`` start states; row i may draw only from ``rngs[i]``."""
        ...

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``x_{k+1}`` of shape (B, n) from x (B, n) and u (B, m); new array, inputs untouched."""
        ...


@dataclass(frozen=True)
class LinkScene:
    """What a viewer draws of a plant that is one link swinging in a vertical plane about a
    fixed joint: the link from the joint to ``(l sin φ, l cos φ)`` (φ = 0 up, π down), and,
    when the reward's config holds a target state, the target angle as a line."""

    name: str
    """The picture's name: its entities (``/exp/NNN/<name>``), frame and topics."""
    angle: str
    """The state column of φ [rad]."""
    length: float
    """The drawn link length l [m]."""
    target_key: str | None = "target"
    """The reward config entry holding the target state (its ``angle`` entry is drawn)."""


@dataclass(frozen=True)
class ArenaScene:
    """What a viewer draws of a planar robot in an arena: its pose and heading, its goal and
    path, the walls and the obstacles; and which actions make the ROS 2 ``cmd_vel``."""

    x: str
    """The state column of the robot's x [m]."""
    y: str
    """The state column of the robot's y [m]."""
    heading: str
    """The state column of the heading θ [rad] (counter-clockwise from +x)."""
    goal_x: str
    """The state column of the goal's x [m]."""
    goal_y: str
    """The state column of the goal's y [m]."""
    half: float | None = None
    """Walls at ±half [m]; None: no walls are drawn."""
    obstacles: tuple[tuple[float, float, float], ...] = ()
    """Cylinders (x, y, radius) [m]."""
    goal_radius: float | None = None
    """The drawn goal radius [m]; None: a small dot."""
    robot_radius: float = 0.1
    """The drawn robot footprint radius [m]."""
    turn: str | None = None
    """The action column of the angular velocity ω [rad/s] (``cmd_vel.angular.z``)."""
    speed: str | None = None
    """The action column of the linear speed v [m/s] (``cmd_vel.linear.x``); None: the
    plant drives at ``fixed_speed``."""
    fixed_speed: float = 0.0
    """The linear speed [m/s] when no action sets it."""


Scene = LinkScene | ArenaScene
"""A plant's optional ``scene() -> Scene``: plain data that the viewer logs (``bench.logs``)
turn into Rerun entities, Foxglove scenes and ROS 2 messages. A plant without ``scene`` gets
the time series of states, actions and rewards only."""


class EventPlant(Plant, Protocol):
    """Optional extensions of a plant (the runner uses whichever a plant has):

    - ``observation_spec`` and ``observe(x) -> (B, o)``: what the learner sees (default: x);
    - ``event_names`` and ``step_events(x, u) -> (x_next, {name: (B,) float64})``: a step that
      also reports events (goal reached, collision), which rewards and metrics can use;
    - ``bind_rngs(rngs)``: per-seed generators (role PLANT_EVENTS) for plants that draw during
      a run (e.g. a new goal on arrival); row i draws from ``rngs[i]`` only.
    """

    observation_spec: ArraySpec
    event_names: tuple[str, ...]

    def observe(self, x: np.ndarray) -> np.ndarray: ...

    def step_events(self, x: np.ndarray,
                    u: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...

    def bind_rngs(self, rngs: Sequence[np.random.Generator]) -> None: ...


@runtime_checkable
class Reward(Protocol):
    """``r_{k+1} = ρ(x_k, u_k, x_{k+1})``, batched: returns ``(B,)``."""

    Config: ClassVar[type]
    VERSION: ClassVar[str]

    def __init__(self, config: Any, state_spec: ArraySpec, action_spec: ArraySpec) -> None: ...

    def __call__(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                 events: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """``events`` are the plant's events of the step (empty for plants without)."""
        ...

    def components(self, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                   events: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The additive parts of the reward (they sum to ``__call__``), each ``(B,)``."""
        ...

    def action_gradient(self, u: np.ndarray) -> np.ndarray:
        """∂ρ/∂u at actions ``u`` (B, m): the action term's gradient (zero when P = 0)."""
        ...


@runtime_checkable
class Learner(Protocol):
    """A batched learner, built from the plant's specs and its own per-seed RNG streams.

    ``rngs[i]`` (exploration) and ``init_rngs[i]`` (initialisation) belong to seed i; row i of
    every array a learner returns may depend on those and on row i of its inputs only.
    Bounds come from the specs, never restated. ``reward`` is given so that a model-based
    learner can use ``reward.action_gradient`` (∂ρ/∂u); a learner never calls it for rewards.
    The exception is a planner whose class sets ``needs_plant = True`` (the ``oracle``): it is
    also given ``plant=`` (keyword) and may call the plant's public interface (specs, ``dt``,
    ``step``, ``initial_state``) and the reward on states of its own; it changes neither.
    """

    Config: ClassVar[type]
    VERSION: ClassVar[str]

    def __init__(self, config: Any, state_spec: ArraySpec, action_spec: ArraySpec,
                 rngs: Sequence[np.random.Generator],
                 init_rngs: Sequence[np.random.Generator], reward: Reward) -> None: ...

    def reset_trial(self, trial: int, explore: bool) -> None:
        """Start trial ``trial`` (0-based); ``explore`` is False for the final greedy trial."""
        ...

    def act(self, x: np.ndarray, explore: bool) -> np.ndarray:
        """Actions ``(B, m)`` within the action bounds."""
        ...

    def update(self, transition: Transition) -> dict[str, np.ndarray]:
        """Learn from one step; returns per-seed diagnostics, each ``(B,)`` (may be empty)."""
        ...


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


wrap_angle_kernel = kernels.inline(wrap_angle)
"""``wrap_angle`` compiled for row kernels (numba's np.mod is numpy's remainder: the same
bits)."""


@kernels.inline
def clip_kernel(v, lo, hi):  # pragma: no cover - jit
    """numpy's clip of one float (``np.clip``): NaN stays NaN, else max(v, lo) then
    min(·, hi)."""
    if v != v:
        return v
    w = v if v > lo else lo
    return w if w < hi else hi
