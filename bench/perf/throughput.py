"""The measuring loops of ``python -m bench.perf`` and its profile (:mod:`bench.perf.profile`).

The arm plant, the quadratic reward and a learner (MLAC, SAC) B experiments at a time, two
ways: the plugins' batched Python loop (:func:`measure`) and the compiled trial loop
(:func:`measure_compiled`), each after enough exploring trials to fill the actor and critic
memories; and a fresh process loading the compiled kernels (:func:`fresh_load`).
"""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import replace

import numpy as np

from bench.plan.seeding import Role, generators
from bench.types import Transition
from plants.arm import Arm, ArmConfig
from rewards.arm import Quadratic, SetPointConfig


def build(name: str, batch: int, base_seed: int = 0, **overrides):
    """(plant, reward, learner) for ``name`` in {"mlac", "sac"} with ``batch`` experiments."""
    if name == "mlac":
        from learners.mlac import Mlac as cls
    elif name == "sac":
        from learners.sac import Sac as cls
    else:
        raise ValueError(f"unknown learner {name!r}")
    plant = Arm(ArmConfig())
    reward = Quadratic(SetPointConfig(), plant.state_spec, plant.action_spec)
    seeds = list(range(batch))
    config = replace(cls.Config(), **overrides)
    learner = cls(config, plant.state_spec, plant.action_spec,
                  generators(base_seed, seeds, Role.LEARNER_EXPLORE),
                  generators(base_seed, seeds, Role.LEARNER_INIT), reward)
    return plant, reward, learner


def run_trial(plant, reward, learner, trial: int, steps: int, explore: bool = True,
              record: bool = False):
    """One trial of ``steps`` steps; returns the (B,) undiscounted return (and, if ``record``,
    the states (B, steps+1, n), actions (B, steps, m), rewards (B, steps), diagnostics)."""
    B = learner.batch
    x = plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
    active = np.ones(B, dtype=bool)
    learner.reset_trial(trial, explore)
    ret = np.zeros(B)
    xs, us, rs, ds = [x], [], [], []
    for k in range(steps):
        u = learner.act(x, explore)
        xn = plant.step(x, u)
        r = reward(x, u, xn)
        diag = learner.update(Transition(x, u, r, xn, k, trial, explore, active))
        ret += r
        if record:
            xs.append(xn)
            us.append(u)
            rs.append(r)
            ds.append(diag)
        x = xn
    if record:
        diags = {key: np.stack([d[key] for d in ds], axis=1) for key in ds[0]} if ds else {}
        return ret, np.stack(xs, axis=1), np.stack(us, axis=1), np.stack(rs, axis=1), diags
    return ret


def measure(name: str, batch: int, trials: int, steps: int = 100) -> dict[str, float]:
    """Fill the memories, then time ``trials`` trials one by one (CPU time of this process)."""
    plant, reward, learner = build(name, batch)
    warm = 0
    while (learner.actor.fill.min() < learner.actor.spec.capacity
           or learner.critic.fill.min() < learner.critic.spec.capacity):
        run_trial(plant, reward, learner, warm, steps)
        warm += 1
    per_trial = []
    for j in range(trials):
        c0 = time.process_time()
        run_trial(plant, reward, learner, warm + j, steps)
        per_trial.append(batch * steps / (time.process_time() - c0))
    return {"warmup_trials": warm, "experiment_steps": batch * trials * steps,
            "median": float(np.median(per_trial)), "best": float(np.max(per_trial)),
            "worst": float(np.min(per_trial))}


def compiled(name: str, batch: int):
    """(plant, reward, learner, kernels): ``build`` and the three plugins' row kernels (the
    compiled loop's, ``bench.run.compiled``)."""
    plant, reward, learner = build(name, batch)
    found = (plant.kernel(), reward.kernel(), learner.kernel())
    if any(k is None for k in found):
        raise SystemExit(f"{name}: no compiled trial loop")
    return plant, reward, learner, found


def run_compiled(plant, found, batch: int, trials: int, steps: int) -> dict[str, np.ndarray]:
    """``trials`` exploring trials of the arm (episodic) through the compiled loop, every row;
    the arrays it wrote."""
    from bench.run import compiled as loop
    pk, rk, lk = found
    B, T, S = batch, trials, steps
    x0 = np.stack([plant.initial_state(generators(0, range(B), Role.PLANT_INIT))
                   for _ in range(T)], axis=1)
    n, m = plant.state_spec.size, plant.action_spec.size
    out = {"states": np.full((B, T, S + 1, n), np.nan), "actions": np.full((B, T, S, m), np.nan),
           "rewards": np.full((B, T, S), np.nan),
           "components": np.full((len(rk.components), B, T, S), np.nan),
           "events": np.full((0, B, T, S), np.nan),
           "diagnostics": np.full((len(lk.diagnostics), B, T), np.nan),
           "diverged": np.full(B, -1, dtype=np.int64)}
    sched = loop.schedule(pk, rk, x0, np.ones(T, dtype=bool), False,
                          plant.action_spec.low_array, plant.action_spec.high_array, n)
    loop.run(pk, rk, lk, sched, loop.Trajectories(**out))
    return out


def measure_compiled(name: str, batch: int, trials: int, steps: int = 100) -> dict[str, float]:
    """``measure`` for the compiled trial loop: fill the memories, then time ``trials``
    trials one by one (CPU time of this process; the rows of a trial one after another)."""
    plant, _, learner, found = compiled(name, batch)
    warm = 0
    while (learner.actor.fill.min() < learner.actor.spec.capacity
           or learner.critic.fill.min() < learner.critic.spec.capacity):
        run_compiled(plant, found, batch, 1, steps)
        warm += 1
    per_trial = []
    for _ in range(trials):
        c0 = time.process_time()
        run_compiled(plant, found, batch, 1, steps)
        per_trial.append(batch * steps / (time.process_time() - c0))
    return {"warmup_trials": warm, "experiment_steps": batch * trials * steps,
            "median": float(np.median(per_trial)), "best": float(np.max(per_trial)),
            "worst": float(np.min(per_trial))}


_LOAD_SCRIPT = """
import time
w0, c0 = time.perf_counter(), time.process_time()
import numpy as np
from bench.perf.throughput import compiled, run_compiled
w1, c1 = time.perf_counter(), time.process_time()
for name in ("mlac", "sac"):
    plant, _, _, found = compiled(name, 1)
    run_compiled(plant, found, 1, 1, 2)
w2, c2 = time.perf_counter(), time.process_time()
print(w1 - w0, c1 - c0, w2 - w1, c2 - c1)
"""


def fresh_load() -> dict[str, float]:
    """A fresh interpreter: import time, then the time to load (numba cache warm) and first
    run the compiled MLAC and SAC loops; wall and CPU seconds."""
    out = subprocess.run([sys.executable, "-c", _LOAD_SCRIPT], capture_output=True, text=True,
                         check=True).stdout.split()
    iw, ic, lw, lc = map(float, out[-4:])
    return {"import_wall": iw, "import_cpu": ic, "load_wall": lw, "load_cpu": lc}
