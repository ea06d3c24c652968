"""Gymnasium environments of rewardlab's plants and rewards: one per plant x reward.

::

    import gymnasium
    env = gymnasium.make("rewardlab/Arm-quadratic-v0")  # after `pip install .`; or, anywhere:
    env = gymnasium.make("bench.gymenv:rewardlab/Arm-quadratic-v0")
    obs, info = env.reset(seed=7)                       # = experiment 7 of the id's grid

Ids (``rewardlab/<Plant>-<reward>-v0``): each paper declares its own (``GYM_ENVS`` of its
package: id -> (grid, reward name), :mod:`bench.plan.catalog`); :func:`envs` gathers them.

Registration: importing this module registers the ids. Gymnasium 1.x has no plugin loader (0.26-0.29 called the ``gymnasium.envs`` entry points, which
``pyproject.toml`` still declares, :func:`register_envs`; 1.0 removed the loader), so an install
puts ``rewardlab-gymnasium.pth`` into site-packages, which imports this module right after the
first ``import gymnasium`` (:mod:`_rewardlab_gymnasium`). The ``"bench.gymenv:<id>"`` form of
``make`` imports it too.

What an environment is, following ``bench/run/runner.py`` (the only training loop) exactly:

- the plant and the reward are built from a grid's cell (``grid``: a built-in name or a grid
  file; ``reward``: the cell's ``reward.name``; ``plant_config`` / ``reward_config`` override
  parameters), through the plugin registry, so they are the grid's plugins with the grid's
  parameters;
- ``reset(seed=s)`` is experiment ``s`` of that grid: the start state is
  ``plant.initial_state`` on the generator ``bench.plan.seeding.generator(base_seed, s,
  Role.PLANT_INIT)`` and the plant's events (new goals) draw from ``Role.PLANT_EVENTS``,
  ``base_seed`` being the grid's ``seed`` unless the ``base_seed`` kwarg says otherwise. A
  ``reset()`` without a seed starts the *next trial* of the same experiment, as the runner's
  next trial does: episodic grids draw the next start state from the same stream, continuing
  grids (``continuing = true``, the navigation task) go on from the current state (a trial is
  a block of steps; the plant is never reset). Before any seeded reset, experiment 0;
- ``step(a)``: u = ``np.clip(a, low, high)`` (the plant's action bounds, in float64), then
  ``plant.step_events`` (event plants) or ``plant.step``, the reward
  ``ρ(x_k, u_k, x_{k+1}, events)`` and the observation ``plant.observe(x_{k+1})`` (the state
  itself for plants without ``observe``), as the learner sees them in a grid; an action that
  is None, not numeric, of another size or NaN raises ``gymnasium.error.InvalidAction``
  (infinite values are clipped like any other);
- episodes end by truncation only (``max_episode_steps`` = the grid's ``steps``, a trial; neither
  task has a terminal state), so ``terminated`` is always False; a ``step`` after the grid's
  ``steps`` without ``reset`` warns once (``gymnasium.logger.warn``), as Gymnasium's own
  environments do after termination (the vector environment resets such a row instead);
- ``info``: ``state`` (the plant state x, also where the observation differs), after a step
  also ``reward_components`` (the reward's additive parts: ``components``, or ``terms`` for
  rewards that store none per step) and ``events`` (event plants);
- spaces: ``Box`` (float64) from the plant's ``observation_spec`` (or ``state_spec``) and
  ``action_spec`` bounds.

So stepping the environment with the actions stored by a grid (Parquet ``action.*``) gives that
grid's stored states bit for bit (``tests/gym``). :class:`RewardlabVectorEnv` (``make_vec(...,
vectorization_mode="vector_entry_point")``) steps ``num_envs`` experiments (seed, seed + 1, ...)
through the batched plant in one call per step, with next-step autoreset, and returns what
``SyncVectorEnv`` of the single environments returns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from bench import config as cfg
from bench.errors import GridError
from bench.plan import catalog, registry
from bench.plan.seeding import Role, generator

NAMESPACE = "rewardlab"


def envs() -> dict[str, tuple[str, str]]:
    """Environment name -> (grid, reward.name of its cell), as the registered papers declare
    them (in the papers' order)."""
    out: dict[str, tuple[str, str]] = {}
    for pkg in catalog.papers().values():
        for name, (grid, reward) in dict(pkg.declared("GYM_ENVS", {})).items():
            if name in out:
                raise GridError(f"Gymnasium id {name} is declared by two papers",
                                f"rename it in paper {pkg.name}'s GYM_ENVS")
            out[name] = (str(grid), str(reward))
    return out


def default_grid() -> str:
    """The grid of the first declared id: what an environment built without ``grid`` runs."""
    declared = envs()
    if not declared:
        raise GridError("no paper declares a Gymnasium environment", "pass grid=NAME")
    return next(iter(declared.values()))[0]


@dataclass
class Task:
    """The plant, the reward and the schedule of one grid cell, built through the registry."""

    plant: Any
    reward: Any
    base_seed: int
    steps: int
    continuing: bool
    grid: str

    @property
    def observe(self) -> Any:
        return getattr(self.plant, "observe", None)

    @property
    def observation_spec(self) -> Any:
        return getattr(self.plant, "observation_spec", self.plant.state_spec)

    @property
    def event_names(self) -> tuple[str, ...]:
        return tuple(getattr(self.plant, "event_names", ()))


def build_task(grid: str | None = None, reward: str | None = None,
               plant_config: dict[str, Any] | None = None,
               reward_config: dict[str, Any] | None = None,
               base_seed: int | None = None) -> Task:
    """The plant and reward of the first cell of ``grid`` (:func:`default_grid` if None) whose
    ``reward.name`` is ``reward`` (the first cell if None), with ``plant_config`` /
    ``reward_config`` applied on top."""
    from bench.plan.grid import Grid
    g = Grid.load(default_grid() if grid is None else grid)
    cells = g.cells()
    if reward is not None:
        cells = [c for c in cells if c.sections["reward"]["name"] == reward]
        if not cells:
            names = sorted({c.sections["reward"]["name"] for c in g.cells()})
            raise GridError(f"grid {g.name} has no cell with reward '{reward}'",
                            f"use one of {', '.join(names)}")
    sections = cells[0].sections
    built = {}
    for sec, extra in (("plant", plant_config), ("reward", reward_config)):
        params = {**sections[sec], **(extra or {})}
        name = params.pop("name")
        klass = registry.load(sec, name)
        built[sec] = (klass, cfg.build(klass.Config, params, f"{sec} {name}"))
    plant = built["plant"][0](built["plant"][1])
    reward_obj = built["reward"][0](built["reward"][1], plant.state_spec, plant.action_spec)
    seed = g.base_seed if base_seed is None else int(base_seed)
    if seed < 0:
        raise GridError(f"base_seed must be a non-negative integer, got {seed}",
                        "pass base_seed=0 or another whole number")
    return Task(plant=plant, reward=reward_obj, base_seed=seed, steps=g.steps,
                continuing=g.continuing, grid=g.name)


def _box(spec: Any) -> spaces.Box:
    return spaces.Box(low=spec.low_array, high=spec.high_array, dtype=np.float64)


def _parts(task: Task, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
           ev: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The reward's additive parts, each (B,): ``components``, or ``terms`` when a reward
    stores none per step (the navigation rewards, see rewards/navigation.py)."""
    parts = task.reward.components(x, u, x_next, ev)
    if not parts and hasattr(task.reward, "terms"):
        parts = task.reward.terms(x, u, x_next, ev)
    return parts


def _actions(task: Task, a: Any, rows: int) -> np.ndarray:
    """The action ``a`` as ``(rows, m)`` float64, or ``InvalidAction`` (None, not numeric, of
    another size); not yet clipped, NaN not yet checked."""
    size = task.plant.action_spec.size
    if a is None:
        raise gymnasium.error.InvalidAction(
            f"the action is None; give {size} number(s) per environment (action_space.shape)")
    try:
        u = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise gymnasium.error.InvalidAction(
            f"the action {a!r} is not numeric ({err}); give numbers") from None
    if u.size != rows * size:
        raise gymnasium.error.InvalidAction(
            f"the action has shape {u.shape}; expected {rows * size} number(s) "
            f"(action_space.shape)")
    return u.reshape(rows, size)


def _finite(u: np.ndarray) -> None:
    """NaN has no place in the plant's bounds (a finite or infinite action is clipped)."""
    if np.isnan(u).any():
        raise gymnasium.error.InvalidAction(
            "the action contains NaN; give numbers (they are clipped to the action space)")


def _step(task: Task, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """One batched step as bench/run/runner.py takes it: clip, plant, reward, observe
    (``u``: from :func:`_actions`)."""
    aspec = task.plant.action_spec
    u = np.clip(u, aspec.low_array, aspec.high_array)
    if task.event_names:
        x_next, ev = task.plant.step_events(x, u)
    else:
        x_next, ev = task.plant.step(x, u), {}
    r = task.reward(x, u, x_next, ev)
    parts = _parts(task, x, u, x_next, ev)
    obs = task.observe(x_next) if task.observe else x_next.copy()
    return x_next, obs, r, parts, ev


class RewardlabEnv(gymnasium.Env):
    """One experiment of a grid cell as a Gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, grid: str | None = None, reward: str | None = None,
                 plant_config: dict[str, Any] | None = None,
                 reward_config: dict[str, Any] | None = None,
                 base_seed: int | None = None, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise gymnasium.error.Error(f"render_mode {render_mode!r} is not supported: the "
                                        "recordings of a grid (rerun, mcap) are the pictures")
        self.task = build_task(grid, reward, plant_config, reward_config, base_seed)
        self.observation_space = _box(self.task.observation_spec)
        self.action_space = _box(self.task.plant.action_spec)
        self.experiment: int | None = None
        self._plant_rng: np.random.Generator | None = None
        self._x: np.ndarray | None = None
        self._t = 0                   # steps since the last reset
        self._warned = False          # about steps past the episode's end, once per episode

    @property
    def state(self) -> np.ndarray:
        """The plant state x (a copy), shape (n,)."""
        if self._x is None:
            raise gymnasium.error.ResetNeeded("call reset() first")
        return self._x[0].copy()

    def _start(self, experiment: int) -> None:
        self.experiment = experiment
        base = self.task.base_seed
        self._plant_rng = generator(base, experiment, Role.PLANT_INIT)
        if hasattr(self.task.plant, "bind_rngs"):
            self.task.plant.bind_rngs([generator(base, experiment, Role.PLANT_EVENTS)])
        self._x = None

    def _observation(self, x: np.ndarray) -> np.ndarray:
        return (self.task.observe(x) if self.task.observe else x)[0].copy()

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            if int(seed) < 0:
                raise gymnasium.error.Error(f"seed must be >= 0 (an experiment), got {seed}")
            self._start(int(seed))
        elif self.experiment is None:
            self._start(0)
        if self._x is None or not self.task.continuing:
            self._x = self.task.plant.initial_state([self._plant_rng])
        self._t, self._warned = 0, False
        return self._observation(self._x), {"state": self._x[0].copy()}


    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._x is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        u = _actions(self.task, action, 1)
        _finite(u)
        # The registered time limit is the grid's steps (``make`` keeps a shorter
        # ``max_episode_steps`` in its wrapper, out of our sight): past them, warn as
        # Gymnasium's own environments do after the end of an episode.
        if self._t >= self.task.steps and not self._warned:
            self._warned = True
            gymnasium.logger.warn(
                f"step() called after the episode was truncated (after the grid's "
                f"{self.task.steps} steps) without reset(); call reset() when truncated = True: "
                f"what follows is no trial of the grid")
        x_next, obs, r, parts, ev = _step(self.task, self._x, u)
        self._t += 1
        self._x = x_next
        info: dict[str, Any] = {"state": x_next[0].copy(),
                                "reward_components": {k: float(v[0]) for k, v in parts.items()}}
        if self.task.event_names:
            info["events"] = {k: float(v[0]) for k, v in ev.items()}
        return obs[0].copy(), float(r[0]), False, False, info


def _masked(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros_like(values)
    out[mask] = values[mask]
    return out


class RewardlabVectorEnv(VectorEnv):
    """``num_envs`` experiments of a grid cell stepped together through the batched plant.

    Experiment of row i: ``seed + i`` after ``reset(seed=seed)`` (a list gives each row's), as
    ``SyncVectorEnv`` seeds its environments. Next-step autoreset: the step after a truncation
    starts the row's next trial (its action is ignored, reward 0), as ``SyncVectorEnv`` does.
    Episodes are truncated after ``max_episode_steps`` (default: the grid's steps).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, grid: str | None = None, reward: str | None = None,
                 plant_config: dict[str, Any] | None = None,
                 reward_config: dict[str, Any] | None = None, base_seed: int | None = None,
                 max_episode_steps: int | None = None, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise gymnasium.error.Error(f"render_mode {render_mode!r} is not supported")
        if num_envs < 1:
            raise gymnasium.error.Error(f"num_envs must be >= 1, got {num_envs}")
        self.task = build_task(grid, reward, plant_config, reward_config, base_seed)
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps or self.task.steps)
        self.single_observation_space = _box(self.task.observation_spec)
        self.single_action_space = _box(self.task.plant.action_spec)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.experiments: list[int] | None = None
        self._plant_rngs: list[np.random.Generator] = []
        self._event_rngs: list[np.random.Generator] = []
        self._x: np.ndarray | None = None
        self._t = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=bool)

    def _start(self, experiments: Sequence[int]) -> None:
        base = self.task.base_seed
        self.experiments = [int(s) for s in experiments]
        self._plant_rngs = [generator(base, s, Role.PLANT_INIT) for s in self.experiments]
        self._event_rngs = [generator(base, s, Role.PLANT_EVENTS) for s in self.experiments]
        if hasattr(self.task.plant, "bind_rngs"):
            self.task.plant.bind_rngs(self._event_rngs)
        self._x = None

    def _initial(self, rows: np.ndarray) -> np.ndarray:
        return self.task.plant.initial_state([self._plant_rngs[i] for i in rows])

    def _observe(self, x: np.ndarray) -> np.ndarray:
        return self.task.observe(x) if self.task.observe else x.copy()

    def reset(self, *, seed: int | Sequence[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) or seed is None
                      else None)
        if seed is not None:
            seeds = ([int(seed) + i for i in range(self.num_envs)]
                     if isinstance(seed, (int, np.integer)) else [int(s) for s in seed])
            if len(seeds) != self.num_envs or min(seeds) < 0:
                raise gymnasium.error.Error(f"give one non-negative seed per environment "
                                            f"({self.num_envs}), got {seed}")
            self._start(seeds)
        elif self.experiments is None:
            self._start(range(self.num_envs))
        rows = np.arange(self.num_envs)
        if self._x is None or not self.task.continuing:
            self._x = self._initial(rows)
        self._t[:] = 0
        self._done[:] = False
        ones = np.ones(self.num_envs, dtype=bool)
        return self._observe(self._x), {"state": self._x.copy(), "_state": ones}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if self._x is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        x, N = self._x, self.num_envs
        u = _actions(self.task, actions, N)
        reset = self._done.copy()
        stepped = ~reset
        rows = np.flatnonzero(stepped)
        _finite(u[rows])   # a row being reset ignores its action
        x_next = x.copy()
        r = np.zeros(N)
        parts: dict[str, np.ndarray] = {}
        ev: dict[str, np.ndarray] = {}
        if rows.size == N:
            x_next, _, r, parts, ev = _step(self.task, x, u)
        elif rows.size:
            # A row being reset is not stepped (SyncVectorEnv only resets it), so it draws
            # nothing from its event stream: step the other rows with their own generators.
            bind = hasattr(self.task.plant, "bind_rngs")
            if bind:
                self.task.plant.bind_rngs([self._event_rngs[i] for i in rows])
            try:
                xs, _, rs, ps, es = _step(self.task, x[rows], u[rows])
            finally:
                if bind:
                    self.task.plant.bind_rngs(self._event_rngs)
            x_next[rows], r[rows] = xs, rs
            parts = {k: _scatter(v, rows, N) for k, v in ps.items()}
            ev = {k: _scatter(v, rows, N) for k, v in es.items()}
        if reset.any():
            back = np.flatnonzero(reset)
            if not self.task.continuing:
                x_next[back] = self._initial(back)
        obs = self._observe(x_next)
        self._x = x_next
        self._t = np.where(reset, 0, self._t + 1)
        truncated = stepped & (self._t >= self.max_episode_steps)
        terminated = np.zeros(N, dtype=bool)
        self._done = truncated.copy()
        info: dict[str, Any] = {"state": x_next.copy(), "_state": np.ones(N, dtype=bool)}
        if rows.size:
            # SyncVectorEnv's layout: a reset row carries its reset info (the state only)
            info["reward_components"] = {**{k: _masked(v, stepped) for k, v in parts.items()},
                                         **{f"_{k}": stepped.copy() for k in parts}}
            info["_reward_components"] = stepped.copy()
            if self.task.event_names:
                info["events"] = {**{k: _masked(v, stepped) for k, v in ev.items()},
                                  **{f"_{k}": stepped.copy() for k in ev}}
                info["_events"] = stepped.copy()
        return obs, r, terminated, truncated, info


def _scatter(values: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n, dtype=values.dtype)
    out[rows] = values
    return out


def register_envs() -> None:
    """Register every id of :func:`envs` in the ``rewardlab`` namespace (idempotent)."""
    from bench.plan.grid import Grid
    steps = {}
    for name, (grid, reward) in envs().items():
        env_id = f"{NAMESPACE}/{name}"
        if env_id in gymnasium.registry:
            continue
        if grid not in steps:
            steps[grid] = Grid.load(grid).steps
        gymnasium.register(id=env_id, entry_point="bench.gymenv:RewardlabEnv",
                           vector_entry_point="bench.gymenv:RewardlabVectorEnv",
                           max_episode_steps=steps[grid], kwargs={"grid": grid,
                                                                  "reward": reward})


register_envs()
