"""Throughput of the LLR learners: experiment-steps per second on one core.

``python -m bench.perf`` drives the arm plant, the quadratic reward and each learner (MLAC,
SAC) B experiments at a time, two ways: the plugins' batched Python loop (act → step → reward
→ update, one Python step for the whole batch) and the compiled trial loop the runner uses
when all three plugins provide kernels (``bench.kernels``; each experiment runs on its own).
It first runs enough exploring trials to fill the actor and critic memories (the steady state
of a long experiment: every insertion then replaces a sample), then times ``--trials`` more
trials, plant and reward included. One experiment-step is one row of one step. It also prints
how long a fresh process takes to load the compiled kernels (numba cache warm).

``--profile`` prints where the time of one engel2014 cell goes (docs/performance.md): per LLR
query and update, plant, reward, the compiled step and the Python loop's step, process start,
imports, kernel loading, result writing and viewer logs.

The loop is the script's own (no files, no workers): it measures the learners' kernels.
``--grid NAME`` instead times a whole grid through the CLI (``rewardlab run``), as a user runs
it: wall time, experiment-steps per second per core, and the peak memory of the process tree
(sampled from /proc), with the results written to a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.seeding import Role, generators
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
    compiled loop's, ``bench.compiled``)."""
    plant, reward, learner = build(name, batch)
    found = (plant.kernel(), reward.kernel(), learner.kernel())
    if any(k is None for k in found):
        raise SystemExit(f"{name}: no compiled trial loop")
    return plant, reward, learner, found


def run_compiled(plant, found, batch: int, trials: int, steps: int) -> dict[str, np.ndarray]:
    """``trials`` exploring trials of the arm (episodic) through the compiled loop, every row;
    the arrays it wrote."""
    from bench import compiled as loop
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
from bench.perf import compiled, run_compiled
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
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", _LOAD_SCRIPT], capture_output=True, text=True,
                         check=True).stdout.split()
    iw, ic, lw, lc = map(float, out[-4:])
    return {"import_wall": iw, "import_cpu": ic, "load_wall": lw, "load_cpu": lc}


def _tree_rss(pid: int) -> int:
    """Resident memory of a process and its descendants, in bytes (Linux /proc)."""
    import os
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    stack.extend(int(c) for c in fh.read().split())
        except (OSError, ValueError):
            continue
    return total


def time_grid(grid: str, workers: int | None, log: str) -> dict[str, float]:
    """Run ``rewardlab run GRID`` into a temporary folder; wall time, steps/s/core, peak RSS."""
    import os
    import subprocess
    import sys
    import tempfile

    from bench.grid import Grid, resolve_all
    g = Grid.load(grid)
    steps = len(resolve_all(g)) * g.experiments * g.trials * g.steps
    cores = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "bench", "run", grid, "--out", out, "--progress", "none",
               "--log", log] + (["--workers", str(workers)] if workers else [])
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        peak = 0
        while proc.poll() is None:
            peak = max(peak, _tree_rss(proc.pid))
            time.sleep(0.2)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(f"rewardlab run {grid} failed with status {proc.returncode}")
        size = sum(f.stat().st_size for f in __import__("pathlib").Path(out).rglob("*")
                   if f.is_file())
    return {"steps": steps, "wall": wall, "per_core": steps / wall / cores,
            "peak_rss": peak, "bytes": size}


BEGIN = "<!-- begin: written by python -m bench.perf --profile --write; do not edit -->"
END = "<!-- end of the generated block -->"


def write_block(path: Path, text: str) -> None:
    """Replace the generated block of ``path`` (between :data:`BEGIN` and :data:`END`) with
    ``text``, the machine it was measured on and when; the rest of the file is prose. Measured
    numbers are written by this command only, never typed in."""
    import datetime
    import platform
    import subprocess
    from bench import atomic
    doc = path.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"python -m bench.perf: error: {path} has no generated block; add the "
                         f"lines {BEGIN} and {END} where the profile goes")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        commit = ""
    load = os.getloadavg()
    head = (f"Measured {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')} on "
            f"{platform.machine()}, {os.cpu_count()} cores, load average before the run "
            f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, commit {commit or 'unknown'}:")
    before, rest = doc.split(BEGIN, 1)
    after = rest.split(END, 1)[1]
    atomic.write_text(path, f"{before}{BEGIN}\n{head}\n\n```text\n{text.rstrip()}\n```\n"
                            f"{END}{after}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.perf",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=50, help="experiments per batch (B)")
    parser.add_argument("--trials", type=int, default=10, help="timed trials (100 steps each)")
    parser.add_argument("--learners", nargs="+", default=["mlac", "sac"])
    parser.add_argument("--grid", default=None, help="time this grid end to end instead")
    parser.add_argument("--workers", type=int, default=None, help="with --grid: workers")
    parser.add_argument("--log", default="none", choices=("all", "final", "none"),
                        help="with --grid: the run's --log option")
    parser.add_argument("--profile", action="store_true",
                        help="where the time of one engel2014 cell goes (docs/performance.md)")
    parser.add_argument("--write", type=Path, default=None, metavar="FILE",
                        help="with --profile: also put the measured profile into FILE's "
                             "generated block (python -m bench.perf --profile --write "
                             "docs/performance.md)")
    args = parser.parse_args(argv)
    if args.grid:
        r = time_grid(args.grid, args.workers, args.log)
        print(f"grid {args.grid} (--log {args.log}): {r['steps']:,} experiment-steps in "
              f"{r['wall']:.1f} s wall = {r['steps'] / r['wall']:,.0f} steps/s, "
              f"{r['per_core']:,.0f} steps/s per core; peak memory of the process tree "
              f"{r['peak_rss'] / 2**20:,.0f} MiB; results {r['bytes'] / 2**20:,.1f} MiB")
        return
    if args.profile:
        from bench.profile import main as profile_main
        if args.write is None:
            profile_main(args.batch)
            return
        import contextlib
        import io
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            profile_main(args.batch)
        print(buf.getvalue(), end="")
        write_block(args.write, buf.getvalue())
        print(f"written into {args.write}")
        return
    print(f"B = {args.batch}, {args.trials} timed trials of 100 steps with full memories, "
          "plant and reward included; experiment-steps/s per core (CPU time), per trial:")
    for name in args.learners:
        run_trial(*build(name, 1), 0, 2)  # import, load (or first compile) the kernels
        res = measure(name, args.batch, args.trials)
        print(f"{name:5s} Python loop    median {res['median']:7.0f}  best {res['best']:7.0f}  "
              f"worst {res['worst']:7.0f}   ({res['warmup_trials']} warm-up trials)")
        res = measure_compiled(name, args.batch, args.trials)
        print(f"{name:5s} compiled loop  median {res['median']:7.0f}  best {res['best']:7.0f}  "
              f"worst {res['worst']:7.0f}   ({res['warmup_trials']} warm-up trials)")
    load = fresh_load()
    print(f"fresh process (numba cache warm): imports {load['import_wall']:.2f} s wall "
          f"({load['import_cpu']:.2f} s CPU), compiled MLAC and SAC loops loaded and first run "
          f"in {load['load_wall']:.2f} s wall ({load['load_cpu']:.2f} s CPU)")


if __name__ == "__main__":
    main()
