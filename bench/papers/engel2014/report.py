"""The arm paper's sections of a report (:mod:`reports.report` asks for them): the heading of
its claims, the optimal-control reference beside Tables 2 and 3, and Figs. 3-8."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from bench.claims import engine as claims
from bench.claims import metrics as response
from bench.errors import ResultsError
from bench.papers.engel2014 import figures
from bench.plan.seeding import Role, generator
from bench.store import results as store

HEADING = "Claims (Tables 2 and 3 beside ours)"

ORACLE_GRID = "{grid}-oracle"
"""The optimal-control reference of the paper's grid (``rewardlab run engel2014-oracle``)."""


def claims_extra(results: Path, grid: str, check: claims.Check,
                 cells: list[Any]) -> tuple[str, str] | None:
    """The oracle row beside Tables 2 and 3: per reward, the paper's steady-state error, ours
    (the T3 claim's estimate and CI under the first base seed) and the optimal-control oracle's
    (``learners/oracle.py``, stored under ``<grid>-oracle``), with the greedy trial's return of
    both. None when no oracle results are stored beside the grid's."""
    oracle_grid = ORACLE_GRID.format(grid=grid)
    if not (Path(results) / oracle_grid / "index.json").is_file():
        return None
    oracle = {}
    for entry in store.read_index(results, oracle_grid):
        folder = store.grid_dir(results, oracle_grid) / entry["key"]
        doc = store.read_cell(folder)["document"]
        traj = store.load_trajectories(folder)
        target = float(doc["reward"]["config"]["target"][0])
        sse = response.steady_state_error(traj.states[:, -1, :, 0], target)
        oracle[doc["reward"]["name"]] = (float(np.nanmean(sse)),
                                         float(np.nanmean(traj.returns[:, -1])))
    seed = check.seeds[0]
    by_id = {r.claim.id: r for r in check.results}
    ours_return = {c.document["reward"]["name"]: float(np.nanmean(c.returns[:, -1]))
                   for c in cells if getattr(c, "returns", None) is not None}
    rows = [("reward", "paper Table 3 SSE", f"MLAC SSE (seed {seed}, 95 % CI)",
             "oracle SSE", "MLAC greedy return (mean)", "oracle return",
             "paper Table 2 rise / settling")]
    order = [r.claim.id for r in check.results]
    for name, (o_sse, o_ret) in sorted(oracle.items(), key=lambda kv: (
            order.index(f"T3-{kv[0]}") if f"T3-{kv[0]}" in order else len(order), kv[0])):
        t3 = by_id.get(f"T3-{name}")
        v = t3.by_seed[seed] if t3 is not None else None
        t2 = [by_id[i].by_seed[seed].paper for i in (f"T2-rise-{name}", f"T2-settling-{name}")
              if i in by_id]
        rows.append((name, v.paper if v else "n.a.", f"{v.ours} {v.ci}" if v else "n.a.",
                     f"{o_sse:.2e} rad", f"{ours_return.get(name, float('nan')):.2f}",
                     f"{o_ret:.2f}", " / ".join(t2) if t2 else "n.a."))
    why = ("Optimal-control reference (`learners/oracle.py`, grid "
           f"`{oracle_grid}`: modified policy iteration on a fine state grid, the plant's own "
           "step and the reward plugin, gamma of the grid; it does not learn, so Table 2's "
           "learning-curve times do not apply to it). Where the oracle's steady-state error is "
           "near zero, a learner's steady-state error under that reward is a property of the "
           "learner, not of the reward.")
    md = "\n".join(["### Optimal-control reference", "", why, "", claims._md_table(rows)])
    e = html.escape
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
    head = "".join(f"<th>{e(c)}</th>" for c in rows[0])
    return md, (f"<h3>Optimal-control reference</h3><p>{e(why)}</p><table><tr>{head}</tr>"
                f"{body}</table>")


def _cells_by_reward(results: Path, grid: str,
                     seed: int | None = None) -> tuple[dict[str, Any], dict[str, dict]]:
    trajs, records = {}, {}
    for entry in store.read_index(results, grid, seed):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        name = record["document"]["reward"]["name"]
        if len(entry["axes"]) > 1 or name in trajs:
            continue  # ablation axes: the report shows the paper's cells
        trajs[name] = store.load_trajectories(folder)
        records[name] = record
    return trajs, records


def figures_of(results: Path, grid: str, cells: list[Any], seed: int | None,
               out: Path) -> list[tuple[str, str]]:
    """Figs. 3-8 from the trajectories of the grid's reward cells (under the first stored base
    seed of the claims file); (file name, caption) pairs."""
    trajs, records = _cells_by_reward(results, grid, seed)
    if not trajs:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    first = next(iter(records.values()))["document"]
    target = float(first["reward"]["config"]["target"][0])
    q = tuple(first["reward"]["config"]["q"])
    gamma = float(first["schedule"]["discount"])
    rng = generator(int(first["schedule"]["base_seed"]), 0, Role.STATISTICS)
    figs: list[tuple[str, str]] = []

    def fig(name: str, draw: Any, *args: Any) -> None:
        figs.append((name, draw(*args, out / name)))

    fig("fig3_8_step_responses.png", figures.step_responses, trajs, target)
    fig("fig7_learning_curves.png", figures.learning_curves, trajs, rng)
    if "quadratic" in trajs:
        fig("fig4_5_cumulative_parts.png", figures.cumulative_parts, trajs["quadratic"], target,
            gamma)
        fig("fig6_normalised_discounted.png", figures.normalised_discounted_rewards,
            trajs["quadratic"], target, q, gamma)
    return figs
