"""The reward-shaping paper's claims glue (``000_67690eca70a05920``): cells, metrics and its
own claim kinds for ``bench/papers/shaping/claims.toml``. The paper gives no numbers: claims
N1–N3 and every threshold are ours (``docs/design.md``, "Navigation").

Cells hold per-block event counts, returns and learner diagnostics only (the grid stores every
state of every step; nothing here loads whole trajectories). The final window is the last
:data:`SHARE` (10 %) of training.

Kinds:

- ``faster`` (N1): the curve metric (a time) of ``cells[0]`` is at most ``tolerance`` times
  that of ``cells[1]``: the paired CI of t_0 − tolerance · t_1 lies below 0.
- ``settled`` (N2): the drift of the mean R̄ over the final window, relative to its level there
  (:func:`metrics.relative_trend`), is below ``tolerance``.
- ``matches`` (N2): the mean R̄ over the final window is within ``tolerance`` (relative) of the
  empirical reward per step of the same blocks (:func:`metrics.relative_mismatch`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.claims import stats
from bench.claims.kinds import Context, Outcome, difference_part, requires, short_name
from bench.claims.paper import Cell, CurveMetric, ExperimentMetric, Reading, Values
from bench.claims.verdicts import BELOW_ZERO, Band, Part
from bench.errors import ResultsError
from bench.papers.shaping import metrics
from bench.store import results as store

SHARE = 0.1
"""The final window: the last 10 % of training (N2, N3, the final goal rate)."""
WINDOW_STEPS = 5000
"""Moving window of the goal-rate curve whose time to 80 % N1 measures [steps]."""
FRACTION = 0.8
"""N1: time to reach 80 % of the final goal rate."""


@dataclass
class NavCell(Cell):
    returns: np.ndarray = None  # (E, T) reward summed over each block
    dt: float = 0.0
    steps: int = 0
    counts: dict[str, np.ndarray] = field(default_factory=dict)
    """Events per block (E, T), e.g. ``goal`` and ``collision``."""
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    """The learner's per-block diagnostics (E, T), e.g. ``avg_reward``."""


def load_cells(results: Path, grid: str, seed: int | None) -> list[NavCell]:
    """Cells of a continuing navigation grid: per-block event counts, returns and diagnostics
    (the event columns of the steps files and the trial records; no states)."""
    cells = []
    for entry in store.read_index(results, grid, seed):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        try:
            info = json.loads((folder / "trajectory_info.json").read_text(encoding="utf-8"))
            T, S = int(info["trials"]), int(info["steps"])
        except (OSError, ValueError, KeyError, TypeError):
            raise ResultsError(f"results of {folder} lack a readable trajectory_info.json",
                               "rerun the grid") from None
        events = list(info.get("event_names", []))
        seeds = sorted(store.completed_seeds(folder, check=False))
        if not seeds:
            raise store.no_seeds_error(folder)
        manifest = store.read_manifest(folder)
        E = len(seeds)
        returns = np.empty((E, T))
        diverged = np.zeros(E, dtype=bool)
        counts = {e: np.empty((E, T)) for e in events}
        diags: dict[str, np.ndarray] = {}
        for b, s in enumerate(seeds):
            steps_path, trials_path = store.seed_paths(folder, s)
            tr = store.read_table(folder, trials_path, manifest=manifest)
            st = store.read_table(folder, steps_path, [f"event.{e}" for e in events], manifest)
            returns[b] = tr.column("return").to_numpy()
            diverged[b] = bool(tr.column("diverged").to_numpy(zero_copy_only=False).any())
            for e in events:
                counts[e][b] = st.column(f"event.{e}").to_numpy().reshape(T, S + 1)[:, :S] \
                    .sum(axis=1)
            for name in tr.column_names:
                if name.startswith("diag."):
                    diags.setdefault(name[5:], np.full((E, T), np.nan))[b] = \
                        tr.column(name).to_numpy()
        cells.append(NavCell(key=entry["key"], axes=entry["axes"], document=record["document"],
                             seeds=np.asarray(seeds, dtype=np.int64), diverged=diverged,
                             returns=returns, dt=float(info["dt"]), steps=S, counts=counts,
                             diagnostics=diags))
    return cells


def counts(cell: NavCell, event: str) -> np.ndarray:
    if event not in cell.counts:
        raise ResultsError(f"cell {cell.key} has no '{event}' events",
                           "navigation metrics need a plant with goal and collision events")
    return cell.counts[event]


def diagnostic(cell: NavCell, name: str) -> np.ndarray:
    if name not in cell.diagnostics:
        raise ResultsError(f"cell {cell.key} has no diagnostic '{name}'",
                           "use a learner that reports it (differential_ac)")
    return cell.diagnostics[name]


# ---------------------------------------------------------------- metrics

def final_goal_rate(cell: NavCell, reading: Reading = None) -> Values:
    """Goals per 1000 steps over the last 10 % of training, per experiment."""
    return Values(metrics.final_rate(counts(cell, "goal"), cell.steps, SHARE))


def final_collision_rate(cell: NavCell, reading: Reading = None) -> Values:
    """Collisions per 1000 steps over the last 10 % of training, per experiment."""
    return Values(metrics.final_rate(counts(cell, "collision"), cell.steps, SHARE))


def steps_per_goal(cell: NavCell, reading: Reading = None) -> Values:
    """Steps per goal over the last 10 % of training, per experiment (NaN without a goal)."""
    return Values(metrics.steps_per_goal(counts(cell, "goal"), cell.steps, SHARE))


def time_to_80(cell: NavCell, reading: Reading = None) -> Callable[[np.ndarray], float]:
    """Mean goal counts per block (T,) → steps to 80 % of the final goal rate (censored at the
    training length when the curve does not rise, see :func:`metrics.time_to_fraction`)."""
    def fn(mean_counts: np.ndarray) -> float:
        curve = metrics.rate_curve(mean_counts, cell.steps, WINDOW_STEPS)
        return metrics.time_to_fraction(curve, cell.steps, FRACTION, SHARE).steps
    return fn


def _avg_reward_trend(cell: NavCell, reading: Reading = None) -> Callable[[np.ndarray], float]:
    return lambda c: metrics.relative_trend(c, SHARE)


METRICS = {
    "final_goal_rate": ExperimentMetric("final_goal_rate", "goals/1000 steps", final_goal_rate),
    "final_collision_rate": ExperimentMetric("final_collision_rate", "collisions/1000 steps",
                                             final_collision_rate),
    "steps_per_goal": ExperimentMetric("steps_per_goal", "steps", steps_per_goal),
    "time_to_80pct_goal_rate": CurveMetric("time_to_80pct_goal_rate", "steps",
                                           lambda cell, r: counts(cell, "goal"), time_to_80),
    "avg_reward": CurveMetric("avg_reward", "", lambda cell, r: diagnostic(cell, "avg_reward"),
                              _avg_reward_trend, "R̄, the learner's average-reward estimate"),
}


# ---------------------------------------------------------------- the paper's own kinds

def _rise_info(cell: NavCell, rows: np.ndarray) -> str:
    curve = metrics.rate_curve(rows.mean(axis=0), cell.steps, WINDOW_STEPS)
    r = metrics.time_to_fraction(curve, cell.steps, FRACTION, SHARE)
    return (f"final {r.final:.3g}/1000 steps, first window {r.initial:.3g}"
            + (", did not rise: censored at the training length" if r.censored else ""))


@requires("tolerance")
def faster(claim: Any, ctx: Context) -> Outcome:
    a, b = (ctx.cell(w, claim) for w in claim.cells[:2])
    tol = float(claim.tolerance)
    na, nb = short_name(claim.cells[0]), short_name(claim.cells[1])
    part = difference_part(ctx, a, b, ctx.metric(claim.metric), BELOW_ZERO,
                           f"t({na})−{tol:g}·t({nb})", scale_b=tol)
    ga, gb = counts(a, "goal")[~a.diverged], counts(b, "goal")[~b.diverged]
    return Outcome([part], paper=f"(no number) {na} ≤ {tol:g} × {nb}",
                   detail=f"{na}: {_rise_info(a, ga)}; {nb}: {_rise_info(b, gb)}")


@requires("tolerance")
def settled(claim: Any, ctx: Context) -> Outcome:
    cell = ctx.cell(claim.cells[0], claim)
    tol = float(claim.tolerance)
    valid = ~cell.diverged
    rbar = diagnostic(cell, claim.metric)[valid]
    iv = stats.curve_statistic_ci(rbar, lambda c: metrics.relative_trend(c, SHARE), ctx.rng,
                                  n_resamples=ctx.n_resamples)
    part = Part(short_name(claim.cells[0]), iv.estimate, iv.low, iv.high,
                Band(0.0, tol, high_open=True), int(valid.sum()), iv.defined_share)
    curve = rbar.mean(axis=0)
    k = metrics.final_blocks(curve.size, SHARE)
    return Outcome([part], paper="(no number) R̄ converges",
                   detail=f"relative drift over the last {100 * SHARE:.0f} % (R̄ ≈ "
                          f"{curve[-k:].mean():.4g}); last block vs the block before the "
                          f"window: {100 * metrics.relative_change(curve, SHARE):.3g} %")


@requires("tolerance")
def matches(claim: Any, ctx: Context) -> Outcome:
    cell = ctx.cell(claim.cells[0], claim)
    tol = float(claim.tolerance)
    valid = ~cell.diverged
    rbar = diagnostic(cell, claim.metric)[valid]
    rate = cell.returns[valid] / cell.steps  # empirical reward per step of each block
    T = rbar.shape[1]
    iv = stats.curve_statistic_ci(
        np.concatenate([rbar, rate], axis=1),
        lambda c: metrics.relative_mismatch(c[:T], c[T:], SHARE), ctx.rng,
        n_resamples=ctx.n_resamples)
    part = Part(short_name(claim.cells[0]), iv.estimate, iv.low, iv.high, Band(0.0, tol),
                int(valid.sum()), iv.defined_share)
    k = metrics.final_blocks(T, SHARE)
    return Outcome([part], paper="(no number) R̄ = reward rate",
                   detail=f"R̄ {rbar[:, -k:].mean():.4g} vs {rate[:, -k:].mean():.4g} reward "
                          f"per step over the last {100 * SHARE:.0f} %")


KINDS = {"faster": faster, "settled": settled, "matches": matches}
