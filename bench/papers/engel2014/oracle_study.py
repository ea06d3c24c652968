"""The optimal-control oracle study of the arm paper (``docs/oracle.md``): the oracle's
convergence tables and the summary of a stored ``engel2014-oracle`` run beside Table 3.

::

    python -m bench.papers.engel2014.oracle_study --summary RESULTS
    python -m bench.papers.engel2014.oracle_study --convergence

Convergence criterion, fixed before any result was seen: between the two finest resolutions of
``--convergence`` the steady-state error (Table 3's measure) changes by less than 0.01 rad and
the undiscounted and discounted returns by less than 1 %. Why: 0.01 rad is under a quarter of
the smallest Table 3 value (0.0452, absolute) and a fourteenth of the quadratic one (0.1416), so
a change below it cannot move the oracle across the paper's numbers; 1 % of the return is well
below the differences between policies that the report compares. The command prints two tables
per reward, each judged by this criterion: the grid levels (nodes and VI actions doubling, the
act-time search at its defaults) and the act-time searches (lookahead, search actions,
refinement) at the default grid.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.claims import metrics as response
from bench.errors import RewardlabError
from bench.plan import catalog
from bench.plan.grid import Grid, build_plugins, resolve
from bench.run import runner
from bench.store import results as store
from learners.oracle import OracleConfig
from learners.oracle_cache import clear_memory_cache, no_disk_cache
from learners.oracle_solver import _interp_rows, _solve

DEFAULT_LEVELS = ("64x65x11", "128x129x21", "256x257x41", "512x513x81")
"""Grid levels NODESxNODESxACTIONS of the first table: nodes and actions double per level."""
DEFAULT_SEARCHES = ("1x81x16", "2x41x8", "2x81x16", "2x161x24")
"""Act-time searches LOOKAHEADxSEARCH_ACTIONSxREFINE of the second table, coarse to fine."""
SSE_TOLERANCE = 0.01
"""rad: the SSE may change by less than this between the two finest levels (module docstring)."""
RETURN_TOLERANCE = 0.01
"""Relative: the returns may change by less than 1 % between the two finest levels."""


def _parse(text: str, what: str, example: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.lower().split("x"))
    except ValueError:
        values = ()
    if len(values) < 2:
        raise RewardlabError(f"bad {what} '{text}'", f"write e.g. {example}")
    return values


def evaluate(grid_spec: str, reward: str, seen: set[str] | None = None,
             **learner: Any) -> dict[str, Any]:
    """Run the oracle grid's cell for ``reward`` with the learner parameters ``learner``
    through the runner (one experiment: the problem is deterministic); its metrics (Table 3's
    SSE, the trial's returns), the oracle's V(x0) and the solver's statistics. ``solved`` is
    False when the value function came from a cache or is in ``seen`` (keys already solved)."""
    grid = Grid.load(grid_spec).with_overrides(experiments=1)
    sections = {s: dict(t) for s, t in grid.sections.items()}
    sections["reward"]["name"] = reward
    sections["learner"].update(learner)
    grid = dataclasses.replace(grid, sections=sections, axes=())
    cell = resolve(grid, grid.cells()[0])
    t0 = time.perf_counter()
    traj = runner.run(cell, [0])
    wall = time.perf_counter() - t0
    # The runner's learner solved V (in-process cache): build it again to read its statistics.
    classes, configs = build_plugins(cell.document)
    plant = classes["plant"](configs["plant"])
    rew = classes["reward"](configs["reward"], plant.state_spec, plant.action_spec)
    oracle = classes["learner"](configs["learner"], plant.state_spec, plant.action_spec, [], [],
                                rew, plant=plant)
    info = dict(oracle.solution.info)
    target = float(cell.document["reward"]["config"]["target"][0])
    final = traj.states[:, -1]
    seen = set() if seen is None else seen
    solved = info["source"] == "computed" and oracle.solution.key not in seen
    seen.add(oracle.solution.key)
    return {"sse": float(response.steady_state_error(final[:, :, 0], target)[0]),
            "return": float(traj.returns[0, -1]), "discounted": float(traj.discounted[0, -1]),
            "v0": float(oracle.value(final[:, 0])[0]),
            "peak_omega": float(np.abs(final[0, :, 1]).max()),
            "trial_seconds": wall - (info["seconds_transitions"] + info["seconds_solve"]
                                     if solved else 0.0), "solved": solved, **info}


def convergence(grid_spec: str = "engel2014-oracle",
                rewards: Sequence[str] = ("quadratic", "absolute", "sqrt"),
                levels: Sequence[str] = DEFAULT_LEVELS,
                searches: Sequence[str] = DEFAULT_SEARCHES, level_search: str | None = None,
                out: Any = sys.stdout) -> bool:
    """Print, per reward, two Markdown tables: the oracle at each grid level (the act-time
    search at its defaults), and at the default grid with each act-time search; and whether the
    two finest rows of each agree within SSE_TOLERANCE and RETURN_TOLERANCE. ``level_search``
    (LOOKAHEADxSEARCH_ACTIONSxREFINE) replaces the defaults' search in the first table. Every
    solve is fresh (no disk cache), so the times are compute times."""
    grid_levels = [_parse(v, "level", "256x257x41") for v in levels]
    search_levels = [_parse(v, "search", "2x81x16") for v in searches]
    d = OracleConfig()
    fixed = _parse(level_search, "search", "2x81x16") if level_search else (
        d.lookahead, d.search_actions, d.refine)
    if len(grid_levels) < 2 or any(len(v) != 3 for v in (*search_levels, fixed)) or (
            search_levels and len(search_levels) < 2):
        raise RewardlabError("give two or more --levels (NODESx...xACTIONS) and none or two or "
                             "more --searches (LOOKAHEADxSEARCH_ACTIONSxREFINE)",
                             "e.g. --levels 128x129x21 256x257x41 --searches 2x41x8 2x81x16")
    with no_disk_cache():
        _warm_up()
        return _convergence(grid_spec, rewards, grid_levels, search_levels, fixed, out)


def _warm_up() -> None:
    """Compile the kernels (numba) on a tiny problem, so that no table row times the JIT."""
    V = np.zeros(3)
    base = np.zeros(2, dtype=np.int64)
    frac = np.zeros((2, 1))
    strides = np.ones(1, dtype=np.int64)
    _solve(V, np.arange(2), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
           np.zeros(2), base, frac, strides, 1, 0.5, 1.0, 1, 1)
    _interp_rows(V, base, frac, strides, np.empty(2))


def _verdict(rows: list[dict[str, Any]], what: str, out: Any) -> bool:
    a, b = rows[-2], rows[-1]
    d_sse = abs(b["sse"] - a["sse"])
    d_ret = abs(b["return"] - a["return"]) / max(abs(b["return"]), 1e-12)
    d_dis = abs(b["discounted"] - a["discounted"]) / max(abs(b["discounted"]), 1e-12)
    ok = d_sse < SSE_TOLERANCE and d_ret < RETURN_TOLERANCE and d_dis < RETURN_TOLERANCE
    print(f"\nTwo finest {what}: |dSSE| = {d_sse:.4f} rad (limit {SSE_TOLERANCE}), "
          f"|dreturn| = {100 * d_ret:.2f} % and |ddiscounted| = {100 * d_dis:.2f} % "
          f"(limit {100 * RETURN_TOLERANCE:.0f} %): {'converged' if ok else 'NOT converged'}.",
          file=out)
    return ok


def _convergence(grid_spec: str, rewards: Sequence[str], levels: Sequence[tuple[int, ...]],
                 searches: Sequence[tuple[int, ...]], fixed: tuple[int, ...], out: Any) -> bool:
    d = OracleConfig()
    search = dict(zip(("lookahead", "search_actions", "refine"), fixed))
    ok_all = True
    cols = ("| SSE [rad] | return | discounted | V(x0) | peak abs(omega) | full sweeps | "
            "eval sweeps | transitions [s] | solve [s] | trial [s] |")

    def row(label: str, r: dict[str, Any]) -> str:
        times = (f"{r['seconds_transitions']:.1f} | {r['seconds_solve']:.1f}" if r["solved"]
                 else "same V | same V")
        return (f"| {label} | {r['sse']:.2e} | {r['return']:.4f} | {r['discounted']:.4f} | "
                f"{r['v0']:.4f} | {r['peak_omega']:.2f} | {r['sweeps']} | "
                f"{r['evaluation_sweeps']} | {times} | {r['trial_seconds']:.1f} |")

    seen: set[str] = set()

    print(f"Oracle convergence on grid {grid_spec}: one greedy trial of 100 samples from x0; "
          f"SSE = mean |wrap(phi_d - phi)| over its last 25 samples (Table 3); return and "
          f"discounted return (gamma = {d.gamma}) of that trial; V(x0) the oracle's value at x0. "
          f"Times are wall-clock seconds of this process (VI: transitions + solve; trial: the "
          f"100 act-time searches).", file=out)
    for reward in rewards:
        print(f"\n### reward {reward}\n", file=out)
        print(f"Grid levels (act-time search: lookahead {search['lookahead']}, search_actions "
              f"{search['search_actions']}, refine {search['refine']}):\n", file=out)
        print(f"| nodes x actions {cols}", file=out)
        print("|---" * 11 + "|", file=out)
        rows = []
        for *pts, acts in levels:
            clear_memory_cache()
            r = evaluate(grid_spec, reward, seen, points=list(pts), actions=acts, **search)
            rows.append(r)
            print(row(f"{'x'.join(map(str, pts))} x {acts}", r), file=out, flush=True)
        ok_all &= _verdict(rows, "grid levels", out)
        if not searches:
            continue
        print(f"\nAct-time searches at the default grid ({'x'.join(map(str, d.points))} nodes x "
              f"{d.actions} actions):\n", file=out)
        print(f"| lookahead x search_actions x refine {cols}", file=out)
        print("|---" * 11 + "|", file=out)
        rows = []
        clear_memory_cache()
        for depth, acts, refine in searches:
            r = evaluate(grid_spec, reward, seen, lookahead=depth, search_actions=acts,
                         refine=refine)
            rows.append(r)
            print(row(f"{depth} x {acts} x {refine}", r), file=out, flush=True)
        ok_all &= _verdict(rows, "searches", out)
    return ok_all


def summary(results: str | Path, grid: str = "engel2014-oracle", out: Any = sys.stdout) -> None:
    """Per reward, the stored oracle runs' SSE (Table 3's measure, mean over experiments) and
    returns of the final trial, beside the paper's Table 3 value (read from the engel2014
    claims file)."""
    path = catalog.paper("engel2014").claims
    claims = tomllib.loads(path.read_text(encoding="utf-8"))
    paper = {c["id"]: c.get("paper") for c in claims["claim"]}
    root = store.grid_dir(Path(results), grid)
    print("| reward | resolution | experiments | SSE [rad] | return | discounted | "
          "paper Table 3 SSE [rad] |", file=out)
    print("|---|---|---|---|---|---|---|", file=out)
    for entry in store.read_index(Path(results), grid):
        folder = root / entry["key"]
        doc = store.read_cell(folder)["document"]
        lc = doc["learner"]["config"]
        traj = store.load_trajectories(folder)
        target = float(doc["reward"]["config"]["target"][0])
        sse = response.steady_state_error(traj.states[:, -1, :, 0], target)
        name = doc["reward"]["name"]
        res = (f"{'x'.join(map(str, lc['points']))} x {lc['actions']}, lookahead "
               f"{lc['lookahead']}, {lc['search_actions']} x {lc['refine']}")
        print(f"| {name} | {res} | {len(traj.seeds)} | {sse.mean():.2e} | "
              f"{traj.returns[:, -1].mean():.4f} | {traj.discounted[:, -1].mean():.4f} | "
              f"{paper.get(f'T3-{name}', 'n.a.')} |", file=out)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.papers.engel2014.oracle_study",
                                description="The optimal-control oracle's convergence tables "
                                            "and the summary of a stored oracle grid.")
    p.add_argument("--convergence", action="store_true", help="print the convergence tables")
    p.add_argument("--grid", default="engel2014-oracle", help="grid file or built-in name")
    p.add_argument("--rewards", nargs="+", default=["quadratic", "absolute", "sqrt"])
    p.add_argument("--levels", nargs="+", default=list(DEFAULT_LEVELS),
                   help="grid levels NODESxNODESxACTIONS, coarse to fine")
    p.add_argument("--searches", nargs="*", default=list(DEFAULT_SEARCHES),
                   help="act-time searches LOOKAHEADxSEARCH_ACTIONSxREFINE, coarse to fine")
    p.add_argument("--level-search", default=None, metavar="LxAxR",
                   help="the act-time search of the grid-level table (default: the defaults)")
    p.add_argument("--summary", metavar="RESULTS", default=None,
                   help="print the SSE and returns per reward of a stored run of --grid")
    args = p.parse_args(argv)
    try:
        if args.summary:
            summary(args.summary, Grid.load(args.grid).name)
            return 0
        if args.convergence:
            return 0 if convergence(args.grid, args.rewards, args.levels, args.searches,
                                    args.level_search) else 1
    except RewardlabError as err:
        print(f"oracle: {err}", file=sys.stderr)
        return 2
    p.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
