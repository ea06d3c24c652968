"""The per-cell sections of a report, for any grid (``rewardlab report RESULTS --grid NAME``).

Built from the results folder only. Per cell: the learning curve (mean return per trial over
experiments, 95 % percentile bootstrap band of the mean from :func:`bench.claims.stats.bootstrap_ci`),
the final trial's responses (every experiment's states and actions against time, the median
experiment bold, the reward's target dashed), the reward components (each additive part summed
over a trial, mean over experiments) and the plant's events per trial, a final-trial table
(return, events) and, where it applies, the step-response table
(:func:`bench.claims.metrics.step_response_metrics` and :func:`bench.claims.metrics.steady_state_error` on the
final trial), plus each cell's provenance.

Memory: a cell is read per seed and per column (``pyarrow.parquet``), keeping the trial records,
the final trial's rows and the per-trial sums of the reward parts and events; whole
trajectories are never loaded (a long continuing grid stores every state of every step).

The step-response table applies to a cell whose reward has a ``target`` with one value per
state column, whose first state column is a wrapped angle, and whose experiments all start the
final trial at the same angle, different from the target (a set-point task of an angle); for
other plants (e.g. the unicycle) it is left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.ticker import MaxNLocator

from bench.claims import metrics, stats
from bench.errors import ResultsError
from bench.plan.seeding import Role, generator
from bench.run import numeric
from bench.store import results as store
from reports.plotting import drawable, legend, plt, save

N_RESAMPLES = 2000  # per trial of a learning curve: a band for the eye, not a claim


@dataclass
class CellSummary:
    """What the per-cell sections need of one stored cell (E experiments, T trials, S steps)."""

    key: str
    label: str
    document: dict[str, Any]
    info: dict[str, Any]
    meta: dict[str, Any]
    seeds: np.ndarray                   # (E,)
    returns: np.ndarray                 # (E, T)
    discounted: np.ndarray              # (E, T)
    diverged: np.ndarray                # (E,) bool
    final_states: np.ndarray            # (E, S+1, n), the final trial
    final_actions: np.ndarray           # (E, S, m)
    parts: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (E, T) trial sums
    events: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (E, T) trial counts

    @property
    def trials(self) -> int:
        return int(self.info["trials"])

    @property
    def steps(self) -> int:
        return int(self.info["steps"])

    @property
    def dt(self) -> float:
        return float(self.info["dt"])

    @property
    def base_seed(self) -> int:
        return int(self.document["schedule"]["base_seed"])


def load_cell(folder: Path, label: str) -> CellSummary:
    """Read one cell (see the module docstring: per seed, per column)."""
    record = store.read_cell(folder)
    info = store.read_json(folder / "trajectory_info.json")
    meta = store.read_json(folder / "meta.json") if (folder / "meta.json").exists() else {}
    seeds = sorted(store.completed_seeds(folder, check=False))
    if not seeds:
        raise store.no_seeds_error(folder)
    T, S = int(info["trials"]), int(info["steps"])
    states, actions = list(info["state_names"]), list(info["action_names"])
    parts, events = list(info.get("component_names", [])), list(info.get("event_names", []))
    columns = ([f"state.{n}" for n in states] + [f"action.{n}" for n in actions]
               + [f"reward.{n}" for n in parts] + [f"event.{n}" for n in events])
    E = len(seeds)
    out = CellSummary(key=record["key"], label=label, document=record["document"], info=info,
                      meta=meta, seeds=np.asarray(seeds, dtype=np.int64),
                      returns=np.empty((E, T)), discounted=np.empty((E, T)),
                      diverged=np.zeros(E, dtype=bool),
                      final_states=np.empty((E, S + 1, len(states))),
                      final_actions=np.empty((E, S, len(actions))),
                      parts={n: np.empty((E, T)) for n in parts},
                      events={n: np.empty((E, T)) for n in events})
    manifest = store.read_manifest(folder)
    for b, seed in enumerate(seeds):
        steps_path, trials_path = store.seed_paths(folder, seed)
        # Checked against the cell's manifest (sha256) and the pages' checksums.
        tr = store.read_table(folder, trials_path, ["return", "discounted_return", "diverged"],
                              manifest)
        st = store.read_table(folder, steps_path, columns, manifest)
        if st.num_rows != T * (S + 1) or tr.num_rows != T:
            raise ResultsError(f"results of seed {seed} in {folder} have the wrong length",
                               "delete the seed's files and rerun")
        out.returns[b] = tr.column("return").to_numpy()
        out.discounted[b] = tr.column("discounted_return").to_numpy()
        out.diverged[b] = bool(tr.column("diverged").to_numpy(zero_copy_only=False).any())

        def col(name: str) -> np.ndarray:
            return st.column(name).to_numpy().reshape(T, S + 1)

        for j, n in enumerate(states):
            out.final_states[b, :, j] = col(f"state.{n}")[-1]
        for j, n in enumerate(actions):
            out.final_actions[b, :, j] = col(f"action.{n}")[-1, :S]
        for n in parts:
            out.parts[n][b] = col(f"reward.{n}")[:, :S].sum(axis=1)
        for n in events:
            out.events[n][b] = col(f"event.{n}")[:, :S].sum(axis=1)
    return out


def load_cells(results: Path, grid: str, seed: int | None = None) -> list[CellSummary]:
    """The cells of ``grid`` as last run (or as last run under base seed ``seed``)."""
    cells = []
    for e in store.read_index(results, grid, seed):
        with numeric.about(f"cell {e['label']}"):
            cells.append(load_cell(store.grid_dir(results, grid) / e["key"], e["label"]))
    return cells


# ---------------------------------------------------------------- statistics

def cell_rng(cell: CellSummary) -> np.random.Generator:
    """The statistics stream of a cell: the seed tree's STATISTICS role, keyed by the cell."""
    return generator(cell.base_seed, int(cell.key[:8], 16), Role.STATISTICS)


def mean_ci(values: np.ndarray, rng: np.random.Generator,
            n_resamples: int = N_RESAMPLES) -> tuple[float, float, float, int]:
    """Mean of the finite values, its 95 % percentile bootstrap CI (NaN with fewer than 2),
    and how many values were finite."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan"), 0
    if v.size < 2:
        return float(v[0]), float("nan"), float("nan"), 1
    ci = stats.bootstrap_ci(v, rng, n_resamples=n_resamples, method="percentile")
    return ci.estimate, ci.low, ci.high, int(v.size)


def learning_band(cell: CellSummary) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per trial: mean return over the experiments that have not diverged, and its 95 %
    percentile bootstrap band. The resamples draw whole experiments (a learning curve is one
    unit) and are shared by every trial: one (R, E) count matrix times the (E, T) returns, so a
    200-experiment curve costs milliseconds instead of a bootstrap call per trial. Trials with a
    non-finite return fall back to :func:`mean_ci` of their finite values."""
    rng = cell_rng(cell)
    rows = np.asarray(cell.returns[~cell.diverged], dtype=np.float64)
    E, T = rows.shape
    mean, lo, hi = (np.full(T, np.nan) for _ in range(3))
    finite = np.isfinite(rows).all(axis=0)
    if E >= 2 and finite.any():
        idx = rng.integers(0, E, size=(N_RESAMPLES, E))
        counts = np.bincount((np.arange(N_RESAMPLES)[:, None] * E + idx).ravel(),
                             minlength=N_RESAMPLES * E).reshape(N_RESAMPLES, E)
        means = counts @ rows[:, finite] / E
        mean[finite] = rows[:, finite].mean(axis=0)
        lo[finite], hi[finite] = np.percentile(means, [2.5, 97.5], axis=0)
    elif E == 1:
        mean[finite] = rows[0, finite]
    for t in np.flatnonzero(~finite):
        mean[t], lo[t], hi[t], _ = mean_ci(rows[:, t], rng)
    return mean, lo, hi


def _target(cell: CellSummary) -> list[float] | None:
    target = (cell.document.get("reward", {}).get("config", {}) or {}).get("target")
    n = len(cell.info["state_names"])
    if isinstance(target, list) and len(target) == n:
        return [float(v) for v in target]
    return None


def step_response_applies(cell: CellSummary) -> bool:
    target = _target(cell)
    wrap = list(cell.info.get("state_wrap", []))
    if target is None or not wrap or not wrap[0]:
        return False
    start = cell.final_states[~cell.diverged, 0, 0]
    return bool(start.size and np.all(start == start[0]) and start[0] != target[0])


STEP_COLUMNS = (("rise_time", "rise time 10–90 %", "s"),
                ("settling_time", "settling time (2 %)", "s"),
                ("overshoot", "overshoot", "%"),
                ("reach_time", "time to 90 %", "s"),
                ("steady_state_error", "steady-state error (last 25)", "rad"))


def step_response_rows(cell: CellSummary) -> dict[str, tuple[float, float, float, int]]:
    """Mean [95 % CI] over the experiments (and how many define it) of each step-response
    metric of the final trial, on its first (angle) state column."""
    ok = ~cell.diverged
    phi = cell.final_states[ok, :, 0]
    target = _target(cell)[0]
    with numeric.about(subject(cell)):
        sr = metrics.step_response_metrics(phi, float(phi[0, 0]), target, cell.dt)
        values = {"rise_time": sr.rise_time, "settling_time": sr.settling_time,
                  "overshoot": sr.overshoot, "reach_time": sr.reach_time,
                  "steady_state_error": metrics.steady_state_error(phi, target,
                                                                   last=min(25, phi.shape[1]))}
        rng = cell_rng(cell)
        return {k: mean_ci(v, rng) for k, v in values.items()}


def final_rows(cell: CellSummary) -> dict[str, tuple[float, float, float, int]]:
    """The final trial's return, discounted return and event counts: mean [95 % CI]."""
    ok = ~cell.diverged
    rng = cell_rng(cell)
    with numeric.about(subject(cell)):
        out = {"return": mean_ci(cell.returns[ok, -1], rng),
               "discounted return": mean_ci(cell.discounted[ok, -1], rng)}
        for name, v in cell.events.items():
            out[f"{name} events"] = mean_ci(v[ok, -1], rng)
    return out


def fmt(estimate: float, low: float, high: float, n: int, of: int) -> str:
    if n == 0:
        return "n.a."
    text = f"{estimate:.4g}" + (f" [{low:.4g}, {high:.4g}]" if np.isfinite(low) else "")
    return text + (f" (n = {n}/{of})" if n < of else "")


# ---------------------------------------------------------------- figures

def learning_curves(cells: list[CellSummary], path: Path) -> str:
    """Every cell's learning curve on one plot (the overview)."""
    fig, ax = plt.subplots(figsize=(9, 4.4))
    for i, cell in enumerate(cells):
        with numeric.about(subject(cell)):
            mean, lo, hi = (drawable(a) for a in learning_band(cell))
        t = np.arange(1, len(mean) + 1)
        ax.fill_between(t, lo, hi, color=f"C{i % 10}", alpha=0.18, lw=0)
        ax.plot(t, mean, color=f"C{i % 10}", lw=1.5, marker="o" if len(t) < 12 else None,
                ms=3, label=cell.label)
    ax.set_xlabel("trial")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("return (sum of rewards per trial)")
    ax.set_title("learning curves: mean over experiments, 95 % bootstrap band")
    ax.legend(fontsize=7, loc="best")
    save(fig, path)
    return ("Learning curves of every cell: the mean return per trial over the experiments "
            "(diverged ones left out), with the 95 % percentile bootstrap band of the mean.")


def _plane(ax: Any, cell: CellSummary, ok: np.ndarray) -> None:
    """The final trial in the plane of the first two state columns (the arm's phase portrait,
    the unicycle's path seen from above), every experiment, start dots, the target cross."""
    names, units = cell.info["state_names"], cell.info["state_units"]
    wrap = list(cell.info.get("state_wrap", [False, False]))[:2]
    segments, colours = [], []
    final = drawable(cell.final_states[ok])
    for i, row in enumerate(final):
        # a wrapped angle jumps by 2π at ±π: break the line there instead of crossing the plot
        jump = np.zeros(len(row) - 1, dtype=bool)
        for j in (0, 1):
            if j < len(wrap) and wrap[j]:
                jump |= np.abs(np.diff(row[:, j])) > np.pi
        for piece in np.split(row[:, :2], np.flatnonzero(jump) + 1):
            segments.append(piece)
            colours.append(f"C{i % 10}")
    if segments:  # one collection for every experiment: a Line2D each is slow to draw
        ax.add_collection(LineCollection(segments, colors=colours, linewidths=0.8, alpha=0.8),
                          autolim=True)
        ax.scatter(final[:, 0, 0], final[:, 0, 1], s=9,
                   c=[f"C{i % 10}" for i in range(len(final))], zorder=3)
        ax.autoscale_view()
    target = _target(cell)
    if target is not None:
        ax.plot([target[0]], [target[1]], "kx", ms=9, mew=2, label="reward target")
        ax.legend(fontsize=7)
    if {"x", "y"} <= set(names[:2]):
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{names[0]} [{units[0]}]")
    ax.set_ylabel(f"{names[1]} [{units[1]}]")
    ax.set_title(f"final trial: {names[1]} against {names[0]}")


def _lines(ax: Any, x: np.ndarray, rows: np.ndarray, step: bool = False) -> None:
    """Every row of ``rows`` (E, len) against ``x`` as one grey collection: one artist for
    all experiments (a Line2D per experiment made a 200-experiment cell take 13 s to draw).
    ``step``: a zero-order hold, each value held until the next sample (``len(x) = len + 1``)."""
    if rows.size == 0:
        return
    if step:
        x, rows = np.repeat(x, 2)[1:-1], np.repeat(rows, 2, axis=1)
    segments = np.stack([np.broadcast_to(x, rows.shape), rows], axis=-1)
    ax.add_collection(LineCollection(segments, colors="0.7", linewidths=0.7), autolim=True)
    ax.autoscale_view()


def subject(cell: CellSummary) -> str:
    """How a warning about ``cell`` names it (:func:`bench.run.numeric.about`)."""
    return f"cell {cell.label}"


def cell_figure(cell: CellSummary, path: Path) -> str:
    """One cell: learning curve, reward parts and events per trial, final-trial responses."""
    with numeric.about(subject(cell)):
        return _cell_figure(cell, path)


def _cell_figure(cell: CellSummary, path: Path) -> str:
    names, units = cell.info["state_names"], cell.info["state_units"]
    anames, aunits = cell.info["action_names"], cell.info["action_units"]
    shown = list(range(min(3, len(names))))
    ncol = max(2, len(shown) + 1)
    fig, axes = plt.subplots(2, ncol, figsize=(4.0 * ncol, 7.0), squeeze=False)
    ok = ~cell.diverged
    E = int(ok.sum())
    trials = np.arange(1, cell.trials + 1)
    # learning curve
    mean, lo, hi = (drawable(a) for a in learning_band(cell))
    ax = axes[0][0]
    ax.fill_between(trials, lo, hi, color="C0", alpha=0.25, lw=0, label="95 % bootstrap band")
    ax.plot(trials, mean, color="C0", lw=1.5, marker="o" if cell.trials < 12 else None, ms=3,
            label=f"mean return (n = {E})")
    ax.set_xlabel("trial")
    ax.set_ylabel("return")
    ax.set_title("learning curve")
    ax.legend(fontsize=7)
    # reward parts and events per trial
    ax = axes[0][1]
    for i, (name, v) in enumerate(cell.parts.items()):
        ax.plot(trials, drawable(v[ok].mean(axis=0)), color=f"C{i}", lw=1.2,
                label=f"part {name}")
    total = drawable(cell.returns[ok].mean(axis=0))
    ax.plot(trials, total, color="k", lw=1, ls="--", label="reward (sum of the parts)")
    ax.set_xlabel("trial")
    ax.set_ylabel("sum over the trial (mean over experiments)")
    ax.set_title("reward components per trial")
    if cell.events:
        tw = ax.twinx()
        for i, (name, v) in enumerate(cell.events.items()):
            tw.plot(trials, drawable(v[ok].mean(axis=0)), color=f"C{i + 5}", lw=1, ls=":",
                    label=f"{name} events (right axis)")
        tw.set_ylabel("events per trial")
        tw.legend(fontsize=7, loc="lower right")
    ax.legend(fontsize=7, loc="upper left")
    if ncol > 2 and len(names) >= 2:
        _plane(axes[0][2], cell, ok)
    for j in range(3 if len(names) >= 2 else 2, ncol):
        axes[0][j].axis("off")
    for ax in axes[0][:2]:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    # final trial: states and actions against time
    t = np.arange(cell.steps + 1) * cell.dt
    target = _target(cell)
    final = drawable(cell.final_states[ok])
    actions = drawable(cell.final_actions[ok])
    median = None
    if E:
        end = np.nanmean(np.abs(final[:, -min(25, final.shape[1]):, shown[0]]
                                - (target[0] if target else 0.0)), axis=1)
        median = int(np.argsort(end)[(E - 1) // 2])
    for j, col in enumerate(shown):
        ax = axes[1][j]
        _lines(ax, t, final[:, :, col])
        if median is not None:
            ax.plot(t, final[median, :, col], color="C3", lw=1.8,
                    label=f"median experiment (seed {cell.seeds[ok][median]})")
        if target is not None:
            ax.axhline(target[col], color="k", ls="--", lw=1, label="reward target")
        ax.set_xlabel("time in the final trial [s]")
        ax.set_ylabel(f"{names[col]} [{units[col]}]")
        ax.set_title(f"final trial: {names[col]}")
        legend(ax, fontsize=7)
    ax = axes[1][len(shown)]
    for i, (name, unit) in enumerate(zip(anames, aunits)):
        _lines(ax, t, actions[:, :, i], step=True)
        if median is not None:
            ax.stairs(actions[median, :, i], t, color="C3", lw=1.5,
                      baseline=None, zorder=3, label=f"{name} [{unit}], median experiment")
    ax.set_xlabel("time in the final trial [s]")
    ax.set_ylabel("applied action")
    ax.set_title("final trial: actions")
    if median is not None:
        ax.legend(fontsize=7)
    for j in range(len(shown) + 1, ncol):
        axes[1][j].axis("off")
    fig.suptitle(f"cell {cell.key}: {cell.label}", fontsize=10)
    save(fig, path, rect=(0, 0, 1, 0.96))
    return (f"Cell {cell.key} ({cell.label}). Top: the learning curve (mean return per trial, "
            "95 % bootstrap band) and the reward's additive parts summed per trial"
            + (" with the plant's events per trial" if cell.events else "")
            + (f", and the final trial in the ({names[0]}, {names[1]}) plane (dots: the "
               "starts" + ("; cross: the reward's target" if target else "") + ")"
               if len(names) >= 2 else "")
            + ". Bottom: the final trial of every experiment (grey) against time, the median "
            + ("experiment (by the distance to the target over the last 25 samples; red) and "
               "the reward's target (dashed): " if target else
               f"experiment (by |{names[0]}| over the last 25 samples; red): ")
            + ", ".join(names[c] for c in shown) + " and the actions.")
