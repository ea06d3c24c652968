"""Throughput of the LLR learners: experiment-steps per second on one core.

``python -m bench.perf`` drives the arm plant, the quadratic reward and each learner (MLAC,
SAC) B experiments at a time, two ways: the plugins' batched Python loop (act → step → reward
→ update, one Python step for the whole batch) and the compiled trial loop the runner uses
when all three plugins provide kernels (``bench.kernels``; each experiment runs on its own).
It first runs enough exploring trials to fill the actor and critic memories (the steady state
of a long experiment: every insertion then replaces a sample), then times ``--trials`` more
trials, plant and reward included. One experiment-step is one row of one step. It also prints
how long a fresh process takes to load the compiled kernels (numba cache warm).

``--profile`` prints where the time of one cell of the grid a paper names for it goes
(``PROFILE_GRID``, :mod:`bench.plan.catalog`; docs/performance.md): per LLR
query and update, plant, reward, the compiled step and the Python loop's step, process start,
imports, kernel loading, result writing and viewer logs.

The loop is the script's own (no files, no workers): it measures the learners' kernels.
``--grid NAME`` instead times a whole grid through the CLI (``rewardlab run``), as a user runs
it: wall time, experiment-steps per second per core, and the peak memory of the process tree
(sampled from /proc), with the results written to a temporary folder.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.perf import profile
from bench.perf.throughput import build, fresh_load, measure, measure_compiled, run_trial
from bench.plan.grid import Grid, resolve_all
from bench.store import atomic


def _tree_rss(pid: int) -> int:
    """Resident memory of a process and its descendants, in bytes (Linux /proc)."""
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
        size = sum(f.stat().st_size for f in Path(out).rglob("*")
                   if f.is_file())
    return {"steps": steps, "wall": wall, "per_core": steps / wall / cores,
            "peak_rss": peak, "bytes": size}


BEGIN = "<!-- begin: written by python -m bench.perf --profile --write; do not edit -->"
END = "<!-- end of the generated block -->"


def write_block(path: Path, text: str) -> None:
    """Replace the generated block of ``path`` (between :data:`BEGIN` and :data:`END`) with
    ``text``, the machine it was measured on and when; the rest of the file is prose. Measured
    numbers are written by this command only, never typed in."""
    doc = path.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"python -m bench.perf: error: {path} has no generated block; add the "
                         f"lines {BEGIN} and {END} where the profile goes")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=Path(__file__).parent.parent).stdout.strip()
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
                        help="where the time of one cell of the profiled paper grid goes "
                             "(docs/performance.md)")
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
        if args.write is None:
            profile.main(args.batch)
            return
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            profile.main(args.batch)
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
