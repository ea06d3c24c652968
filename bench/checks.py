"""A contract checker for plugins, in the spirit of Gymnasium's env checker.

Each ``check_*`` raises :class:`~bench.errors.ContractError` naming the broken rule:
shapes, dtypes, finiteness, determinism, batch invariance (a batch of B rows equals B
single-row calls, bit for bit), saturation, and no memory shared between inputs and outputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bench.errors import ContractError
from bench.plan import registry
from bench.plan.seeding import Role, generators
from bench.types import ArraySpec, Transition

BASE_SEED = 12345


def _fail(who: str, rule: str, detail: str) -> None:
    raise ContractError(f"{who} breaks the '{rule}' rule: {detail}", "fix the plugin")


def _check_array(who: str, what: str, arr: Any, shape: tuple[int, ...]) -> None:
    if not isinstance(arr, np.ndarray):
        _fail(who, "ndarray", f"{what} is a {type(arr).__name__}")
    if arr.shape != shape:
        _fail(who, "shape", f"{what} has shape {arr.shape}, expected {shape}")
    if arr.dtype != np.float64:
        _fail(who, "dtype", f"{what} has dtype {arr.dtype}, expected float64")
    if not np.isfinite(arr).all():
        _fail(who, "finite", f"{what} has non-finite values")


def _no_shared(who: str, out: np.ndarray, *inputs: np.ndarray) -> None:
    for i, x in enumerate(inputs):
        if np.shares_memory(out, x):
            _fail(who, "no shared memory", f"the output shares memory with input {i}")


def sample_states(spec: ArraySpec, rng: np.random.Generator, batch: int,
                  scale: float = 5.0) -> np.ndarray:
    """Random states within the spec's bounds (±scale where a bound is infinite)."""
    low = np.where(np.isfinite(spec.low_array), spec.low_array, -scale)
    high = np.where(np.isfinite(spec.high_array), spec.high_array, scale)
    return low + rng.random((batch, spec.size)) * (high - low)


def check_specs(who: str, plant: Any) -> None:
    for name in ("state_spec", "action_spec"):
        if not isinstance(getattr(plant, name, None), ArraySpec):
            _fail(who, "specs", f"{name} is not a bench.types.ArraySpec")
    if not (isinstance(plant.dt, float) and plant.dt > 0):
        _fail(who, "dt", f"dt must be a positive float, got {plant.dt!r}")


def check_plant(plant_cls: Any, config: Any = None, batch: int = 6, steps: int = 5) -> None:
    who = f"plant {plant_cls.__name__}"
    plant = plant_cls(config if config is not None else plant_cls.Config())
    check_specs(who, plant)
    ss, aspec = plant.state_spec, plant.action_spec
    seeds = list(range(batch))
    x0 = plant.initial_state(generators(BASE_SEED, seeds, Role.PLANT_INIT))
    _check_array(who, "initial_state", x0, (batch, ss.size))
    again = plant.initial_state(generators(BASE_SEED, seeds, Role.PLANT_INIT))
    if not np.array_equal(x0, again):
        _fail(who, "determinism", "initial_state differs for the same generators")
    for i in range(batch):
        one = plant.initial_state(generators(BASE_SEED, [i], Role.PLANT_INIT))
        if not np.array_equal(one[0], x0[i]):
            _fail(who, "batch invariance", f"initial_state row {i} depends on the batch")
    rng = np.random.default_rng(0)
    x = sample_states(ss, rng, batch)
    for _ in range(steps):
        u = sample_states(aspec, rng, batch) * 1.5  # also beyond the bounds: must saturate
        x_in, u_in = x.copy(), u.copy()
        x1 = plant.step(x, u)
        _check_array(who, "step(x, u)", x1, (batch, ss.size))
        if not (np.array_equal(x, x_in) and np.array_equal(u, u_in)):
            _fail(who, "pure", "step modified its inputs")
        _no_shared(who, x1, x, u)
        if not np.array_equal(x1, plant.step(x, u)):
            _fail(who, "determinism", "step differs for the same inputs")
        clipped = np.clip(u, aspec.low_array, aspec.high_array)
        if not np.array_equal(x1, plant.step(x, clipped)):
            _fail(who, "saturation", "step(x, u) differs from step(x, clip(u, bounds))")
        for i in range(batch):
            if not np.array_equal(plant.step(x[i:i + 1], u[i:i + 1])[0], x1[i]):
                _fail(who, "batch invariance", f"step row {i} depends on the other rows")
        wrap = np.asarray(ss.wrap)
        if wrap.any() and not ((x1[:, wrap] > -np.pi) & (x1[:, wrap] <= np.pi)).all():
            _fail(who, "wrap", "a wrapped state column left (-pi, pi]")
        x = x1
    if hasattr(plant, "observe") or hasattr(plant, "step_events"):
        check_event_plant(plant_cls, config, batch)


def _plant_rngs(seeds: list[int]) -> list[np.random.Generator]:
    return generators(BASE_SEED, seeds, Role.PLANT_EVENTS)


def _step(plant: Any, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``step_events`` where the plant has it (events), else ``step`` (no events)."""
    if hasattr(plant, "step_events"):
        return plant.step_events(x, u)
    return plant.step(x, u), {}


def check_event_plant(plant_cls: Any, config: Any = None, batch: int = 6,
                      steps: int = 300) -> None:
    """The optional extensions of :class:`bench.types.EventPlant`: ``observe`` (shape, purity,
    batch invariance), ``step_events`` (event names and shapes, purity, determinism for the
    same generators, batch invariance over a rollout in which the plant draws from its
    per-row generators, and ``step`` equal to ``step_events`` on rows without events)."""
    who = f"plant {plant_cls.__name__}"
    config = config if config is not None else plant_cls.Config()
    plant = plant_cls(config)
    ss, aspec = plant.state_spec, plant.action_spec
    seeds = list(range(batch))
    rng = np.random.default_rng(2)
    x = sample_states(ss, rng, batch)
    if hasattr(plant, "observe"):
        ospec = getattr(plant, "observation_spec", None)
        if not isinstance(ospec, ArraySpec):
            _fail(who, "specs", "a plant with observe() needs an ArraySpec observation_spec")
        x_in = x.copy()
        o = plant.observe(x)
        _check_array(who, "observe(x)", o, (batch, ospec.size))
        if not np.array_equal(x, x_in):
            _fail(who, "pure", "observe modified its input")
        _no_shared(who, o, x)
        for i in range(batch):
            if not np.array_equal(plant.observe(x[i:i + 1])[0], o[i]):
                _fail(who, "batch invariance", f"observe row {i} depends on the other rows")
        wrap = np.asarray(ospec.wrap)
        if wrap.any() and not ((o[:, wrap] > -np.pi) & (o[:, wrap] <= np.pi)).all():
            _fail(who, "wrap", "a wrapped observation column left (-pi, pi]")
    if not hasattr(plant, "step_events"):
        return
    names = tuple(getattr(plant, "event_names", ()))
    if not names or not all(isinstance(n, str) for n in names):
        _fail(who, "events", "a plant with step_events() needs event_names (a tuple of str)")

    # One action sequence for all rows; the single-row rollouts replay it row by row.
    act = np.random.default_rng(3)
    us = [sample_states(aspec, act, batch) * 1.2 for _ in range(steps)]

    def run(rows: list[int]) -> list[tuple[np.ndarray, dict[str, np.ndarray]]]:
        p = plant_cls(config)
        if hasattr(p, "bind_rngs"):
            p.bind_rngs(_plant_rngs(rows))
        xs = p.initial_state(generators(BASE_SEED, rows, Role.PLANT_INIT))
        out = []
        for u in us:
            u = u[rows]
            x_in, u_in = xs.copy(), u.copy()
            x1, ev = p.step_events(xs, u)
            if not (np.array_equal(xs, x_in) and np.array_equal(u, u_in)):
                _fail(who, "pure", "step_events modified its inputs")
            _check_array(who, "step_events(x, u)", x1, (len(rows), ss.size))
            _no_shared(who, x1, xs, u)
            if set(ev) != set(names):
                _fail(who, "events", f"step_events returned {sorted(ev)}, event_names are "
                                     f"{sorted(names)}")
            for name, e in ev.items():
                _check_array(who, f"event {name}", e, (len(rows),))
                _no_shared(who, e, xs, u)
            quiet = np.ones(len(rows), bool)
            for e in ev.values():
                quiet &= e == 0
            plain = p.step(xs, u)
            if not np.array_equal(plain[quiet], x1[quiet]):
                _fail(who, "consistency", "step(x, u) differs from step_events(x, u) on a row "
                                          "without events")
            out.append((x1, ev))
            xs = x1
        return out

    batched = run(seeds)
    again = run(seeds)
    for (a, ea), (b, eb) in zip(batched, again):
        if not np.array_equal(a, b) or any(not np.array_equal(ea[k], eb[k]) for k in ea):
            _fail(who, "determinism", "step_events differs for the same generators")
    for i in seeds:
        for k, ((a, ea), (b, eb)) in enumerate(zip(batched, run([i]))):
            if not np.array_equal(a[i], b[0]) or any(ea[n][i] != eb[n][0] for n in ea):
                _fail(who, "batch invariance", f"step_events row {i} step {k} depends on "
                                               "the batch")


def _reference_plant(plant_cls: Any, plugin_cls: Any = None) -> Any:
    """The plant a reward or learner is checked on: ``plant_cls``, else the plugin's
    ``TEST_PLANT`` (an entry-point name, for plugins that need e.g. a navigation state or
    observation space), else the arm."""
    if plant_cls is None:
        plant_cls = registry.load("plant", getattr(plugin_cls, "TEST_PLANT", "arm"))
    plant = plant_cls(plant_cls.Config())
    return plant


def check_reward(reward_cls: Any, config: Any = None, plant_cls: Any = None,
                 batch: int = 6) -> None:
    who = f"reward {reward_cls.__name__}"
    plant = _reference_plant(plant_cls, reward_cls)
    ss, aspec = plant.state_spec, plant.action_spec
    reward = reward_cls(config if config is not None else reward_cls.Config(), ss, aspec)
    rng = np.random.default_rng(1)
    x = sample_states(ss, rng, batch)
    u = sample_states(aspec, rng, batch)
    with_events = hasattr(plant, "step_events")
    if with_events:  # the reward sees the plant's events, as in a run
        if hasattr(plant, "bind_rngs"):
            plant.bind_rngs(_plant_rngs(list(range(batch))))
        x1, ev = plant.step_events(x, u)
        # Every event also once on each row pattern: the random states rarely trigger them.
        ev = {name: np.where(np.arange(batch) % (len(ev) + 1) == j + 1, 1.0, e)
              for j, (name, e) in enumerate(ev.items())}
    else:
        x1, ev = plant.step(x, u), {}

    def call(f: Any, rows: slice = slice(None)) -> np.ndarray:
        if with_events:
            return f(x[rows], u[rows], x1[rows], {k: v[rows] for k, v in ev.items()})
        return f(x[rows], u[rows], x1[rows])

    ins = (x.copy(), u.copy(), x1.copy())
    r = call(reward)
    _check_array(who, "reward", r, (batch,))
    if not all(np.array_equal(a, b) for a, b in zip((x, u, x1), ins)):
        _fail(who, "pure", "the reward modified its inputs")
    _no_shared(who, r, x, u, x1)
    if not np.array_equal(r, call(reward)):
        _fail(who, "determinism", "the reward differs for the same inputs")
    for i in range(batch):
        if not np.array_equal(call(reward, slice(i, i + 1))[0], r[i]):
            _fail(who, "batch invariance", f"row {i} depends on the other rows")
    for method in ("components", "terms"):  # ``terms``: parts a reward does not store
        if hasattr(reward, method):
            parts = call(getattr(reward, method))
            for name, v in parts.items():
                _check_array(who, f"{method[:-1]} {name}", v, (batch,))
            if not parts:  # a reward may store no components
                continue
            total = np.sum(list(parts.values()), axis=0)
            if not np.allclose(total, r, rtol=1e-12, atol=1e-12):
                _fail(who, "components", f"the {method} do not sum to the reward")
    kernel = reward.kernel() if hasattr(reward, "kernel") else None
    if kernel is not None and hasattr(reward, "components"):
        # The compiled loop stores the kernel's named parts, the Python loop ``components``.
        names = tuple(call(reward.components))
        if names != tuple(kernel.components):
            _fail(who, "components", f"components() gives {names}, its kernel names "
                                     f"{tuple(kernel.components)}")


def check_learner(learner_cls: Any, config: Any = None, plant_cls: Any = None,
                  reward_name: str = "quadratic", batch: int = 4, trials: int = 2,
                  steps: int = 8) -> None:
    """Drive the learner on a plant; a batch of B must equal B single-seed learners.

    The plant is ``plant_cls``, else the learner's ``TEST_PLANT`` (entry-point name) with its
    ``TEST_REWARD``, else the arm with ``reward_name``. The learner is built from the plant's
    observation space and sees its observations and events, as in a run; the config is
    ``config``, else the learner's ``TEST_CONFIG``, else its default; a learner with
    ``needs_plant = True`` is also given ``plant=``, as the runner does."""
    who = f"learner {learner_cls.__name__}"
    plant = _reference_plant(plant_cls, learner_cls)
    ss, aspec = plant.state_spec, plant.action_spec
    # The learner sees the plant's observations where it has them (as in a run).
    ospec = getattr(plant, "observation_spec", ss)
    observe = getattr(plant, "observe", lambda x: x)
    if plant_cls is None:  # a learner checked on its TEST_PLANT may name its TEST_REWARD
        reward_name = getattr(learner_cls, "TEST_REWARD", reward_name)
    reward_cls = registry.load("reward", reward_name)
    reward = reward_cls(reward_cls.Config(), ss, aspec)
    # A learner may name a cheaper TEST_CONFIG (e.g. the oracle's coarse grid) for this check.
    if config is None:
        config = getattr(learner_cls, "TEST_CONFIG", None) or learner_cls.Config()
    extra = {"plant": plant} if getattr(learner_cls, "needs_plant", False) else {}

    def make(seeds: list[int]) -> Any:
        return learner_cls(config, ospec, aspec,
                           generators(BASE_SEED, seeds, Role.LEARNER_EXPLORE),
                           generators(BASE_SEED, seeds, Role.LEARNER_INIT), reward, **extra)

    def drive(seeds: list[int]) -> list[np.ndarray]:
        learner = make(seeds)
        if hasattr(plant, "bind_rngs"):
            plant.bind_rngs(_plant_rngs(seeds))
        b = len(seeds)
        out = []
        for t in range(trials):
            explore = t < trials - 1
            learner.reset_trial(t, explore)
            x = plant.initial_state(generators(BASE_SEED, seeds, Role.PLANT_INIT))
            obs = observe(x)
            for k in range(steps):
                x_in = obs.copy()
                u = learner.act(obs, explore)
                _check_array(who, "act(x)", u, (b, aspec.size))
                if not np.array_equal(obs, x_in):
                    _fail(who, "pure", "act modified its input")
                _no_shared(who, u, obs)
                if ((u < aspec.low_array) | (u > aspec.high_array)).any():
                    _fail(who, "bounds", "act returned an action outside the action bounds")
                x1, ev = _step(plant, x, u)
                r = reward(x, u, x1, ev) if ev else reward(x, u, x1)
                obs1 = observe(x1)
                diag = learner.update(Transition(x=obs, u=u, reward=r, x_next=obs1, step=k,
                                                 trial=t, explore=explore,
                                                 active=np.ones(b, bool), events=ev))
                if not isinstance(diag, dict):
                    _fail(who, "diagnostics", "update must return a dict of (B,) arrays")
                for name, v in diag.items():
                    _check_array(who, f"diagnostic {name}", np.asarray(v, dtype=np.float64),
                                 (b,))
                out.append(u.copy())
                x, obs = x1, obs1
        return out

    seeds = list(range(batch))
    batched = drive(seeds)
    if not all(np.array_equal(a, b) for a, b in zip(batched, drive(seeds))):
        _fail(who, "determinism", "two runs with the same seeds differ")
    for i in seeds:
        single = drive([i])
        for k, (a, b) in enumerate(zip(batched, single)):
            if not np.array_equal(a[i], b[0]):
                _fail(who, "batch invariance", f"seed {i} step {k} depends on the batch")


def check_registered(kind: str, name: str) -> None:
    klass = registry.load(kind, name)
    {"plant": check_plant, "reward": check_reward, "learner": check_learner}[kind](klass)
