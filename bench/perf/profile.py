"""Where the time of one cell goes: ``python -m bench.perf --profile``.

The cell is the first of the grid that a registered paper names as its ``PROFILE_GRID``
(:mod:`bench.plan.catalog`); the per-step part measures the MLAC learner on the arm with the
quadratic reward (:mod:`bench.perf.throughput`).

Every figure is measured by this module when it runs (nothing is typed in): CPU time
(``time.process_time``) for the in-process parts, so that other load on the machine inflates
them less than wall time; the best of several repetitions for the small kernels.

1. Per step, on the steady state of an experiment (memories full, one row, the real
   memories and states of a warmed-up MLAC run): each LLR query (actor N = 2000, K = 25;
   critic N = 2000, K = 15; process model N = 100, K = 10), each LLR update (the query it
   reuses not counted), the arm's RK4 sample and the reward, all through the compiled kernels
   the runner uses; then the whole compiled MLAC step and the Python loop's step (B = 50).
2. Per process and per job: interpreter start, imports, loading the compiled loops (numba
   cache warm), writing a seed's Parquet files, and the viewer logs of a job.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from bench.errors import GridError
from bench.perf.throughput import compiled, fresh_load, measure, measure_compiled, run_compiled
from bench.plan import catalog
from bench.plan.grid import Grid, resolve_all
from bench.run.runner import run
from bench.store import meta
from bench.store import results as store
from learners.llr.query import _query_row
from learners.llr.scratch import _new_scratch
from learners.llr.update import _update_row
from plants.arm import _step_row
from rewards.arm import _setpoint_row


@njit  # not cached: a cached copy would keep stale copies of the kernels it calls
def _queries(XT, ix, Y, n, pts, W, wrap, robust, misfit, K, reps):  # pragma: no cover - jit
    d = XT.shape[0]
    m = Y.shape[1]
    sc = _new_scratch(XT.shape[1], K, d, m)
    y = np.zeros(m)
    g = np.zeros((d, m))
    nb = np.zeros(K, dtype=np.int64)
    fit = np.zeros((K, m))
    meas = np.zeros(K)
    c = 0
    for _ in range(reps):
        for i in range(pts.shape[0]):
            cnt, st = _query_row(XT, ix, Y, n, pts[i], W, wrap, robust, misfit, K, y, g, nb,
                                 fit, meas, sc)
            c += st
    return c


@njit  # not cached: a cached copy would keep stale copies of the kernels it calls
def _query_updates(XT, ix, Y, S, Tr, n, last, pts, ys, W, wrap, robust, misfit, K, keep, gain,
                   trace_decay, alpha, low, high, reps):  # pragma: no cover - jit
    d = XT.shape[0]
    m = Y.shape[1]
    sc = _new_scratch(XT.shape[1], K, d, m)
    y = np.zeros(m)
    g = np.zeros((d, m))
    nb = np.zeros(K, dtype=np.int64)
    fit = np.zeros((K, m))
    meas = np.zeros(K)
    err = np.full(m, 0.01)
    for _ in range(reps):
        for i in range(pts.shape[0]):
            cnt, st = _query_row(XT, ix, Y, n, pts[i], W, wrap, robust, misfit, K, y, g, nb,
                                 fit, meas, sc)
            last, n = _update_row(XT, ix, W, Y, S, Tr, n, last, err, pts[i], ys[i], misfit, keep,
                                  gain, trace_decay, alpha, low, high, y, nb, cnt, fit, meas)
    return n


@njit  # not cached: a cached copy would keep stale copies of the kernels it calls
def _plant_reward(xs, us, ps, rs, reps):  # pragma: no cover - jit
    xn = np.zeros(2)
    parts = np.zeros(3)
    ev = np.zeros(0)
    s = 0.0
    for _ in range(reps):
        for i in range(xs.shape[0]):
            _step_row(ps, 0, xs[i], us[i], xn, ev)
            s += xn[0]
    t = 0.0
    for _ in range(reps):
        for i in range(xs.shape[0]):
            t += _setpoint_row(rs, 0, xs[i], us[i], xs[i], ev, parts)
    return s + t


def _best(fn, *args, repeat: int = 7) -> float:
    """The best CPU time of ``repeat`` calls (after one to load/compile)."""
    fn(*args)
    best = np.inf
    for _ in range(repeat):
        c0 = time.process_time()
        fn(*args)
        best = min(best, time.process_time() - c0)
    return best


def _llr_args(llr):
    s = llr.spec
    return (llr.XT[0], llr.IX[0], llr.Y[0], int(llr.fill[0]), llr._W, llr._wrap, llr._robust,
            llr._misfit, int(s.neighbours))


def steady_state():
    """A warmed-up MLAC experiment (B = 1, memories full) and the states and actions of its
    last trial."""
    plant, reward, learner, found = compiled("mlac", 1)
    while learner.actor.fill[0] < 2000 or learner.critic.fill[0] < 2000:
        run_compiled(plant, found, 1, 1, 100)
    out = run_compiled(plant, found, 1, 1, 100)
    xs = np.ascontiguousarray(out["states"][0, 0, :100])
    us = np.ascontiguousarray(out["actions"][0, 0])
    return plant, reward, learner, xs, us


def components(reps: int = 5) -> list[tuple[str, float]]:
    """Microseconds per call of each per-step kernel on the steady state."""
    plant, reward, learner, xs, us = steady_state()
    rows = []
    n_pts = xs.shape[0]
    for name, llr, pts in (("actor", learner.actor, xs), ("critic", learner.critic, xs),
                           ("process model", learner.model, np.column_stack([xs, us]))):
        pts = np.ascontiguousarray(pts)
        q = _best(_queries, *_llr_args(llr)[:4], pts, *_llr_args(llr)[4:], reps)
        rows.append((f"LLR query, {name} (N = {llr.spec.capacity}, K = {llr.spec.neighbours})",
                     q / (reps * n_pts) * 1e6))
        ys = (np.ascontiguousarray(us) if name == "actor" else
              np.zeros((n_pts, 1)) if name == "critic" else np.ascontiguousarray(xs))
        s = llr.spec

        def upd(llr=llr, pts=pts, ys=ys, s=s):
            XT, ix, Y = llr.XT[0].copy(), llr.IX[0].copy(), llr.Y[0].copy()
            S, Tr = llr.score[0].copy(), llr.trace[0].copy()
            return _query_updates(XT, ix, Y, S, Tr, int(llr.fill[0]), int(llr.last[0]), pts, ys,
                                  llr._W, llr._wrap, llr._robust, llr._misfit,
                                  int(s.neighbours), llr._keep, llr._gain,
                                  float(s.trace_decay), float(s.alpha), llr._low, llr._high,
                                  reps)
        qu = _best(upd)
        rows.append((f"LLR update, {name} (query not counted)",
                     max(qu - q, 0.0) / (reps * n_pts) * 1e6))
    both = _best(_plant_reward, xs, us, plant.kernel().state, reward.kernel().state, reps)
    rows.append(("arm plant RK4 sample + quadratic reward", both / (reps * n_pts) * 1e6))
    return rows


def _python(code: str) -> float:
    """Wall seconds of ``python -c code`` in a fresh process (the best of 3)."""
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t)
    return best


def profile_grid() -> str:
    """The grid of the first registered paper that names a ``PROFILE_GRID``."""
    for pkg in catalog.papers().values():
        name = pkg.declared("PROFILE_GRID")
        if name is not None:
            return str(name)
    raise GridError("no registered paper names a PROFILE_GRID",
                    "set PROFILE_GRID = \"<grid>\" in a paper package's __init__")


def writing(grid_name: str, seeds: int = 5) -> dict[str, float]:
    """CPU seconds per seed to write a seed's Parquet files of the first cell of ``grid_name``,
    and per job (``seeds`` seeds) for the viewer logs (--log final, --log all)."""
    # bench.logs brings the viewer libraries (Rerun, MCAP, Foxglove) that only these lines use
    from bench import logs
    grid = Grid.load(grid_name).with_overrides(experiments=seeds)
    cell = resolve_all(grid)[0]
    traj = run(cell, list(range(seeds)))
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder, _ = store.prepare_cell(Path(tmp), cell)
        store.write_index(Path(tmp), grid.name, grid.source, [cell])
        c0 = time.process_time()
        store.write_seeds(folder, traj)
        out["parquet_per_seed"] = (time.process_time() - c0) / seeds
        for mode in ("final", "all"):
            # a warm-up write (first-use imports and encoder checks are paid once per run,
            # not per job), then the best of two; a job's logs are prepared untimed
            cpu = []
            for _ in range(3):
                job_logs = logs.GridLogs(Path(tmp), [cell], {0: list(range(seeds))},
                                         logs.Options(mode, True, True))
                job_logs.prepare()
                c0 = time.process_time()
                job_logs.write(0, traj)
                cpu.append(time.process_time() - c0)
                job_logs.close()
            out[f"logs_{mode}_per_job"] = min(cpu[1:])
            out[f"logs_{mode}_rrd_process"] = _recording_cpu(Path(tmp), cell, traj, mode)
    return out


def _recording_cpu(folder: Path, cell: Any, traj: Any, mode: str) -> float:
    """CPU seconds of what the Rerun writer process (``bench.logs.isolated``) does for a job:
    write and check its recording. Measured here, in this process (``process_time`` counts the
    SDK's threads too), the best of the second and third writes: the SDK's import and start-up
    are paid once per run, not per job."""
    # the viewer libraries, as in writing()
    from bench.logs import JobContext, isolated, rerun_log
    ctx = JobContext.of(cell, int(traj.seeds[0]), int(traj.seeds[-1]), mode, meta.versions())
    path = folder / "timed.rrd"

    def write_and_check() -> None:
        rerun_log.write(path, traj, ctx)
        isolated.check_rrd(path)

    cpu = _best(write_and_check, repeat=2)
    path.unlink()
    return cpu


def main(batch: int = 50) -> None:
    grid = profile_grid()
    print(f"Where the time of one {grid} cell goes (CPU time; best of repetitions)\n")
    rows = components()
    fused = measure_compiled("mlac", 4, 5)
    python = measure("mlac", batch, 5)
    print(f"{'per step (steady state: memories full)':62s} {'µs':>9s}")
    for name, us in rows:
        print(f"  {name:60s} {us:9.2f}")
    us = dict(rows)
    names = list(us)
    per_step = (us[names[0]] + us[names[1]] + 3 * us[names[2]] + us[names[3]]
                + 2 * us[names[4]] + us[names[5]] + us[names[6]])
    print(f"  {'sum: 1 actor, 3 critic, 2 model queries, 3 updates, plant, reward':60s} "
          f"{per_step:9.2f}")
    print(f"  {'MLAC step, compiled loop (measured; the critic query at x_k':60s}")
    print(f"  {'  is brought up to date from the step before)':60s} "
          f"{1e6 / fused['median']:9.2f}")
    print(f"  {f'MLAC step, Python loop (B = {batch})':60s} {1e6 / python['median']:9.2f}")
    print(f"  {'  Python and batching overhead per experiment-step':60s} "
          f"{1e6 / python['median'] - 1e6 / fused['median']:9.2f}")
    start = _python("pass")
    imports = _python("import bench.run.executor, bench.run.runner, bench.plan.grid") - start
    load = fresh_load()
    w = writing(grid)
    print(f"\n{'per process / per job':62s} {'s':>9s}")
    print(f"  {'interpreter start (python -c pass, wall)':60s} {start:9.3f}")
    print(f"  {'imports of a worker (bench.run.executor, runner, grid; wall)':60s} {imports:9.3f}")
    print(f"  {'compiled MLAC + SAC loops loaded and first run (CPU)':60s} "
          f"{load['load_cpu']:9.3f}")
    print(f"  {'Parquet files of one seed (200 trials x 101 steps; CPU)':60s} "
          f"{w['parquet_per_seed']:9.3f}")
    print(f"  {'viewer logs of a 5-seed job, --log final (CPU)':60s} "
          f"{w['logs_final_per_job']:9.3f}")
    print(f"  {'viewer logs of a 5-seed job, --log all (CPU)':60s} "
          f"{w['logs_all_per_job']:9.3f}")
    for mode in ("final", "all"):
        print(f"  {f'  and its recording in the Rerun writer process, --log {mode}':60s} "
              f"{w[f'logs_{mode}_rrd_process']:9.3f}")
    seed_compute = 20000 / fused["median"]
    print(f"\n  one seed's compute (200 trials x 100 steps, compiled loop): "
          f"{seed_compute:.2f} s CPU")
