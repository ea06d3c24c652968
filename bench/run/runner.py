"""The only training loop: trials × steps of act → step → reward → update, batched over seeds.

Row i of every array is seed ``seeds[i]``; it draws only from that seed's streams, so any
grouping of seeds into batches gives bit-identical rows. A row whose state, action, reward or
learner diagnostics become non-finite is marked diverged and stops: from then on its stored
values are NaN, the plant is fed a finite stand-in state, and the learner sees it inactive.

Episodic schedules (the default) reset the plant at the start of every trial; ``continuing``
schedules reset it once and a trial is then a block of steps. With ``greedy_final`` the last
trial is a greedy test: no exploration and no actor update.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from bench import kernels
from bench.errors import ContractError
from bench.plan.grid import ResolvedCell, build_plugins
from bench.plan.seeding import Role, generators
from bench.run import compiled
from bench.types import Transition


def _rows(value: Any, batch: int, what: str) -> np.ndarray:
    """``value`` if it is a float64 (batch,) array, else ContractError naming ``what``.

    Every plugin output is checked on every step: a wrong shape would otherwise be broadcast
    into the stored arrays and look like data."""
    if not isinstance(value, np.ndarray):
        raise ContractError(f"{what} is a {type(value).__name__}, not a numpy array",
                            "return np.ndarray")
    if value.shape != (batch,):
        raise ContractError(f"{what} has shape {value.shape}, expected {(batch,)}",
                            "return one value per experiment (batch axis first)")
    if value.dtype != np.float64:
        raise ContractError(f"{what} has dtype {value.dtype}, expected float64",
                            "compute in float64")
    return value


def _rows_dict(values: Any, batch: int, what: str) -> dict[str, np.ndarray]:
    if not isinstance(values, dict):
        raise ContractError(f"{what} is a {type(values).__name__}, not a dict of arrays",
                            "return {name: (B,) array}")
    for name, v in values.items():
        _rows(v, batch, f"{what}[{name!r}]")
    return values


@dataclass
class Trajectories:
    """Everything a cell's metrics need, for a batch of seeds (leading axis B).

    ``states[b, t, k]`` is x_k of trial t (k = 0 … steps); ``actions[b, t, k]`` is the applied
    (saturated) u_k and ``rewards[b, t, k]`` is r_{k+1} = ρ(x_k, u_k, x_{k+1}); ``events`` hold
    the plant's events of that step.
    """

    seeds: np.ndarray                  # (B,) int64
    states: np.ndarray                 # (B, T, S+1, n)
    actions: np.ndarray                # (B, T, S, m)
    rewards: np.ndarray                # (B, T, S)
    components: dict[str, np.ndarray]  # name -> (B, T, S), the reward's additive parts
    returns: np.ndarray                # (B, T) undiscounted Σ r (the learning curve's value)
    discounted: np.ndarray             # (B, T) Σ γ^k r_{k+1}
    diverged_trial: np.ndarray         # (B,) first trial that diverged, -1 if none
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (B, T) means
    info: dict[str, Any] = field(default_factory=dict)
    events: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (B, T, S)

    @property
    def diverged(self) -> np.ndarray:
        return self.diverged_trial >= 0

    def select(self, rows: Sequence[int] | np.ndarray) -> Trajectories:
        rows = np.asarray(rows)
        return Trajectories(
            seeds=self.seeds[rows], states=self.states[rows], actions=self.actions[rows],
            rewards=self.rewards[rows],
            components={k: v[rows] for k, v in self.components.items()},
            returns=self.returns[rows], discounted=self.discounted[rows],
            diverged_trial=self.diverged_trial[rows],
            diagnostics={k: v[rows] for k, v in self.diagnostics.items()}, info=dict(self.info),
            events={k: v[rows] for k, v in self.events.items()})

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled as its fields; a ``spread_final`` result as its final trial (the spread
        views would otherwise be pickled at full size, e.g. on the way to the Rerun writer)."""
        spread = self.states.ndim > 1 and self.states.shape[1] > 1 and self.states.strides[1] == 0
        source = self.final_trial() if spread else self
        return (_trajectories, ({f.name: getattr(source, f.name) for f in fields(source)},
                                spread))

    def final_trial(self) -> Trajectories:
        """The per-step arrays of the final trial only (trial axis of length 1); the per-trial
        arrays whole. What a worker sends for ``--log final`` (``spread_final`` undoes it for
        a reader of the final trial)."""
        def last(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[:, -1:])
        return Trajectories(
            seeds=self.seeds, states=last(self.states), actions=last(self.actions),
            rewards=last(self.rewards), components={k: last(v) for k, v in self.components.items()},
            returns=self.returns, discounted=self.discounted, diverged_trial=self.diverged_trial,
            diagnostics=self.diagnostics, info=dict(self.info),
            events={k: last(v) for k, v in self.events.items()})

    def spread_final(self) -> Trajectories:
        """``final_trial``'s result with the trial axis restored (``returns``' length) as
        read-only views in which every trial is the final one: right for ``--log final``,
        which reads the step arrays of the final trial alone."""
        T = self.returns.shape[1]

        def spread(a: np.ndarray) -> np.ndarray:
            return np.broadcast_to(a, (a.shape[0], T) + a.shape[2:])
        return Trajectories(
            seeds=self.seeds, states=spread(self.states), actions=spread(self.actions),
            rewards=spread(self.rewards),
            components={k: spread(v) for k, v in self.components.items()},
            returns=self.returns, discounted=self.discounted, diverged_trial=self.diverged_trial,
            diagnostics=self.diagnostics, info=dict(self.info),
            events={k: spread(v) for k, v in self.events.items()})


def _trajectories(values: dict[str, Any], spread: bool) -> Trajectories:
    """Unpickle :class:`Trajectories` (see ``Trajectories.__reduce__``)."""
    traj = Trajectories(**values)
    return traj.spread_final() if spread else traj


def run(cell: ResolvedCell, seeds: Sequence[int],
        progress: Callable[[int], None] | None = None,
        fused: bool | None = None) -> Trajectories:
    """Run ``cell`` for ``seeds`` (one batch) and return their trajectories.

    When the plant, reward and learner provide row kernels (``bench.kernels``) the rows run
    through the compiled trial loop (``bench.run.compiled``), one row at a time, which calls the
    same kernels as the plugins' batched methods: the same results bit for bit.
    ``fused=False`` forces the Python loop (None: on unless ``REWARDLAB_FUSED=0``)."""
    classes, configs = build_plugins(cell.document)
    seeds = np.asarray(seeds, dtype=np.int64)
    base = cell.base_seed
    B, T, S = len(seeds), cell.trials, cell.steps
    gamma = cell.discount

    plant = classes["plant"](configs["plant"])
    sspec, aspec = plant.state_spec, plant.action_spec
    ospec = getattr(plant, "observation_spec", sspec)
    observe = getattr(plant, "observe", None)
    event_names = tuple(getattr(plant, "event_names", ()))
    if hasattr(plant, "bind_rngs"):
        plant.bind_rngs(generators(base, seeds, Role.PLANT_EVENTS))
    reward = classes["reward"](configs["reward"], sspec, aspec)
    # A planning learner (the oracle) declares needs_plant = True and is given the plant too.
    extra = {"plant": plant} if getattr(classes["learner"], "needs_plant", False) else {}
    learner = classes["learner"](configs["learner"], ospec, aspec,
                                 generators(base, seeds, Role.LEARNER_EXPLORE),
                                 generators(base, seeds, Role.LEARNER_INIT), reward, **extra)
    plant_rngs = generators(base, seeds, Role.PLANT_INIT)
    n, m = sspec.size, aspec.size
    low, high = aspec.low_array, aspec.high_array

    states = np.full((B, T, S + 1, n), np.nan)
    actions = np.full((B, T, S, m), np.nan)
    rewards = np.full((B, T, S), np.nan)
    components: dict[str, np.ndarray] = {}
    events = {name: np.full((B, T, S), np.nan) for name in event_names}
    diag_sums: dict[str, np.ndarray] = {}
    diverged_trial = np.full(B, -1, dtype=np.int64)
    active = np.ones(B, dtype=bool)
    discounts = gamma ** np.arange(S)
    x = safe = None

    found = _kernels(plant, reward, learner) if kernels.enabled(fused) else None
    if fused and found is None:
        raise ContractError("no compiled trial loop for this plant, reward and learner",
                            "run with fused=None or False")
    if found is not None:
        components, diag_sums = _run_compiled(found, cell, plant, plant_rngs, sspec, aspec, B,
                                              T, S, states, actions, rewards, events,
                                              diverged_trial, progress)
    for t in range(T if found is None else 0):
        explore = not (cell.greedy_final and t == T - 1)
        if t == 0 or not cell.continuing:
            x = sspec.validate(plant.initial_state(plant_rngs), B, "plant.initial_state")
            safe = x.copy()
        learner.reset_trial(t, explore)
        states[active, t, 0] = x[active]
        obs = ospec.validate(observe(x), B, "plant.observe") if observe else x
        diag_trial: dict[str, np.ndarray] = {}
        for k in range(S):
            u = np.clip(aspec.validate(learner.act(obs, explore), B, "learner.act"),
                        low, high)
            if event_names:
                x_next, ev = plant.step_events(x, u)
                _rows_dict(ev, B, "plant.step_events events")
            else:
                x_next, ev = plant.step(x, u), {}
            sspec.validate(x_next, B, "plant.step")
            r = _rows(reward(x, u, x_next, ev), B, "reward")
            parts = _rows_dict(reward.components(x, u, x_next, ev), B, "reward.components")
            obs_next = ospec.validate(observe(x_next), B, "plant.observe") if observe \
                else x_next
            diag = _rows_dict(learner.update(Transition(
                x=obs, u=u, reward=r, x_next=obs_next, step=k, trial=t, explore=explore,
                active=active.copy(), events=ev)), B, "learner.update diagnostics")
            ok = np.isfinite(x_next).all(axis=1) & np.isfinite(u).all(axis=1) & np.isfinite(r)
            for v in diag.values():
                ok &= np.isfinite(v)
            bad = active & ~ok
            if bad.any():
                diverged_trial[bad] = t
                active &= ~bad
                # The trial's earlier samples of a diverged seed are not a full trial: drop them.
                for arr in (states, actions, rewards, *components.values(), *events.values()):
                    arr[bad, t] = np.nan
            if active.all():
                states[:, t, k + 1] = x_next
                actions[:, t, k] = u
                rewards[:, t, k] = r
            else:
                states[active, t, k + 1] = x_next[active]
                actions[active, t, k] = u[active]
                rewards[active, t, k] = r[active]
                x_next = np.where(active[:, None], x_next, safe)
                obs_next = observe(x_next) if observe else x_next
            for name, value in parts.items():
                if name not in components:
                    components[name] = np.full((B, T, S), np.nan)
                components[name][active, t, k] = value[active]
            for name, value in ev.items():
                events[name][active, t, k] = value[active]
            for name, v in diag.items():
                acc = diag_trial.setdefault(name, np.zeros(B))
                acc += np.where(active, v, 0.0)
            x, obs = x_next, obs_next
        for name, acc in diag_trial.items():
            if name not in diag_sums:
                diag_sums[name] = np.full((B, T), np.nan)
            diag_sums[name][active, t] = acc[active] / S
        if progress is not None:
            progress(B * S)

    returns = rewards.sum(axis=2)
    discounted = (rewards * discounts).sum(axis=2)
    info = {
        "dt": float(plant.dt),
        "state_names": list(sspec.names), "state_units": list(sspec.units),
        "state_wrap": list(sspec.wrap),
        "action_names": list(aspec.names), "action_units": list(aspec.units),
        "component_names": list(components), "event_names": list(event_names),
        "gamma": gamma, "trials": T, "steps": S,
        "continuing": cell.continuing, "greedy_final": cell.greedy_final,
    }
    return Trajectories(seeds=seeds, states=states, actions=actions, rewards=rewards,
                        components=components, returns=returns, discounted=discounted,
                        diverged_trial=diverged_trial, diagnostics=diag_sums, info=info,
                        events=events)


def _kernels(plant: Any, reward: Any, learner: Any
             ) -> tuple[kernels.PlantKernel, kernels.RewardKernel, kernels.LearnerKernel] | None:
    """The three plugins' row kernels (``bench.kernels``), or None if one has none."""
    found = []
    for plugin in (plant, reward, learner):
        kernel = getattr(plugin, "kernel", None)
        k = kernel() if callable(kernel) else None
        if k is None:
            return None
        found.append(k)
    pk, rk, lk = found
    if tuple(pk.events[:len(rk.events)]) != tuple(rk.events):
        return None
    return pk, rk, lk


def _run_compiled(found: tuple, cell: ResolvedCell, plant: Any, plant_rngs: list, sspec: Any,
                  aspec: Any, B: int, T: int, S: int, states: np.ndarray, actions: np.ndarray,
                  rewards: np.ndarray, events: dict[str, np.ndarray],
                  diverged_trial: np.ndarray, progress: Callable[[int], None] | None
                  ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The compiled loop (``bench.run.compiled``): the start states drawn as the Python loop draws
    them (one per trial, or one for a continuing schedule), then every row through every
    trial."""
    pk, rk, lk = found
    starts = [sspec.validate(plant.initial_state(plant_rngs), B, "plant.initial_state")
              for t in range(1 if cell.continuing else T)]
    x0 = np.ascontiguousarray(np.stack(starts, axis=1))
    explore = np.array([not (cell.greedy_final and t == T - 1) for t in range(T)])
    comps = np.full((len(rk.components), B, T, S), np.nan)
    diags = np.full((len(lk.diagnostics), B, T), np.nan)
    evs = np.full((len(pk.events), B, T, S), np.nan)
    sched = compiled.schedule(pk, rk, x0, explore, cell.continuing, aspec.low_array,
                              aspec.high_array, sspec.size)
    compiled.run(pk, rk, lk, sched, compiled.Trajectories(
        states, actions, rewards, comps, evs, diags, diverged_trial), progress)
    for i, name in enumerate(pk.events):
        events[name][...] = evs[i]
    return ({name: comps[i] for i, name in enumerate(rk.components)},
            {name: diags[i] for i, name in enumerate(lk.diagnostics)})
