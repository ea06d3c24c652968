"""Figures of the navigation (reward-shaping) paper, from stored results only.

Memory: the grid stores every state of every step (9 cells x 20 seeds x 200 x 1001 rows), so
nothing here loads whole trajectories. The curves use the per-block event counts, returns and
diagnostics that the claims engine already read (:func:`bench.papers.shaping.paper.load_cells`:
event columns and trial records only); the paths read a few columns of one seed's steps file.

Each figure function draws one PNG (matplotlib, Agg) and returns its caption.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from bench.errors import ResultsError
from bench.papers.shaping import metrics as nav_metrics
from bench.papers.shaping import paper as shaping
from bench.papers.shaping.paper import NavCell
from bench.store import results as store
from plants.unicycle import STAGE2_OBSTACLES, UnicycleConfig
from reports.plotting import legend, plt, save

REWARD_COLOURS = {"sparse": "#d62728", "shaped": "#1f77b4", "robotis": "#2ca02c"}
LEARNER_STYLES = ("-", "--", ":", "-.")
PATH_COLUMNS = ("state.x", "state.y", "state.goal_x", "state.goal_y", "event.goal",
                "event.collision")


# ---------------------------------------------------------------- cell names

def reward_of(cell: NavCell) -> str:
    return str(cell.document["reward"]["name"])


def learner_of(cell: NavCell) -> str:
    """The learner and the parameters its grid axis varies, e.g. 'discounted_ac γ=0.9'."""
    axis = cell.axes.get("learner")
    name = str(cell.document["learner"]["name"])
    if isinstance(axis, dict):
        extra = [f"{'γ' if k == 'gamma' else k}={v}" for k, v in axis.items() if k != "name"]
        return " ".join([name, *extra])
    return name


def _learner_styles(cells: list[NavCell]) -> dict[str, str]:
    names = list(dict.fromkeys(learner_of(c) for c in cells))
    return {n: LEARNER_STYLES[i % len(LEARNER_STYLES)] for i, n in enumerate(names)}


def _colour(reward: str, i: int) -> str:
    return REWARD_COLOURS.get(reward, f"C{i + 3}")


def _differential(cells: list[NavCell]) -> list[NavCell]:
    """One cell per reward: its differential_ac cell (the claims' learner), else its first."""
    def differential(c: NavCell) -> bool:
        return c.document["learner"]["name"] == "differential_ac"

    chosen: dict[str, NavCell] = {}
    for c in cells:
        r = reward_of(c)
        if r not in chosen or (differential(c) and not differential(chosen[r])):
            chosen[r] = c
    return list(chosen.values())


def _bootstrap_band(rows: np.ndarray, rng: np.random.Generator,
                    n_resamples: int = 1000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over experiments (E, T) -> (T,) and the 95 % percentile bootstrap band."""
    e = rows.shape[0]
    mean = rows.mean(axis=0)
    if e < 2:
        return mean, mean, mean
    idx = rng.integers(0, e, size=(n_resamples, e))
    boot = rows[idx].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    return mean, lo, hi


# ---------------------------------------------------------------- paths

def _arena(document: dict[str, Any]) -> dict[str, Any]:
    """The arena geometry of a unicycle cell (defaults of plants/unicycle.py)."""
    cfg = dict(document["plant"].get("config", {}))
    d = UnicycleConfig()
    half = float(cfg.get("arena", d.arena)) / 2
    obstacles = STAGE2_OBSTACLES if cfg.get("obstacles", d.obstacles) else ()
    return {"half": half, "obstacles": obstacles,
            "obstacle_radius": float(cfg.get("obstacle_radius", d.obstacle_radius)),
            "collision_distance": float(cfg.get("collision_distance", d.collision_distance)),
            "goal_radius": float(cfg.get("goal_radius", d.goal_radius)),
            "start": tuple(cfg.get("start", d.start))}


def _median_seed(cell: NavCell) -> int:
    """The experiment with the median final goal rate (ties: the lowest seed)."""
    rate = shaping.final_goal_rate(cell).values
    order = np.argsort(rate, kind="stable")
    return int(cell.seeds[order[(len(order) - 1) // 2]])


def _read_blocks(folder: Path, seed: int, blocks: list[int], steps: int) -> dict[str, np.ndarray]:
    """The path columns of some blocks of one seed, each (len(blocks), S+1)."""
    path = store.seed_paths(folder, seed)[0]
    try:
        table = pq.read_table(path, columns=list(PATH_COLUMNS))
    except Exception:
        raise ResultsError(f"results file {path} is corrupt or lacks the unicycle's state and "
                           f"event columns", "rerun the grid with --force") from None
    out = {}
    for name in PATH_COLUMNS:
        col = table.column(name).to_numpy().reshape(-1, steps + 1)
        out[name] = col[blocks]
    return out


def paths(results: Path, grid: str, cells: list[NavCell], path: Path) -> str:
    """Robot paths seen from above: the first, a middle and the last block of one experiment
    (the median by final goal rate) of each reward's differential_ac cell."""
    chosen = _differential(cells)
    T = int(cells[0].returns.shape[1])
    S = int(cells[0].steps)
    h = _arena(chosen[0].document)["half"]
    blocks = sorted({0, T // 2, T - 1}) if T > 2 else list(range(T))
    fig, axes = plt.subplots(len(chosen), len(blocks), figsize=(3.6 * len(blocks),
                                                                 3.6 * len(chosen)),
                             squeeze=False)
    legend: dict[str, Any] = {}
    for row, cell in zip(axes, chosen):
        geo = _arena(cell.document)
        seed = _median_seed(cell)
        data = _read_blocks(store.grid_dir(results, grid) / cell.key, seed, blocks, S)
        colour = _colour(reward_of(cell), 0)
        for j, (ax, block) in enumerate(zip(row, blocks)):
            x, y = data["state.x"][j].copy(), data["state.y"][j].copy()
            gx, gy = data["state.goal_x"][j], data["state.goal_y"][j]
            goal = data["event.goal"][j][:S] > 0.5
            coll = data["event.collision"][j][:S] > 0.5
            h = geo["half"]
            ax.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], color="k", lw=2)
            m = h - geo["collision_distance"]
            ax.plot([-m, m, m, -m, -m], [-m, -m, m, m, -m], color="0.6", lw=0.8, ls=":")
            for ox, oy in geo["obstacles"]:
                ax.add_patch(plt.Circle((ox, oy), geo["obstacle_radius"], color="0.4"))
            # A collision puts the robot back at the start: break the line there.
            px = np.insert(x, np.flatnonzero(coll) + 1, np.nan)
            py = np.insert(y, np.flatnonzero(coll) + 1, np.nan)
            ax.plot(px, py, color=colour, lw=0.8, alpha=0.85)
            # Goals of the block: each one reached (filled) and the one pending at its end.
            k_goal = np.flatnonzero(goal)
            ax.scatter(gx[k_goal], gy[k_goal], marker="*", s=110, color="gold",
                       edgecolors="k", linewidths=0.6, zorder=3, label="goal reached")
            ax.scatter([gx[-1]], [gy[-1]], marker="*", s=110, facecolors="none",
                       edgecolors="k", linewidths=0.8, zorder=3, label="goal pending at end")
            k_coll = np.flatnonzero(coll)
            if k_coll.size:
                ax.scatter(x[k_coll], y[k_coll], marker="x", s=30, color="k", zorder=3,
                           label="collision (back to the start)")
            ax.plot([x[0]], [y[0]], "o", color=colour, ms=5, mec="k", zorder=4,
                    label="block start")
            ax.set_xlim(-h - 0.1, h + 0.1)
            ax.set_ylim(-h - 0.1, h + 0.1)
            ax.set_aspect("equal")
            ax.set_title(f"{reward_of(cell)}, {learner_of(cell)}, seed {seed}\n"
                         f"block {block + 1}/{T} (steps {block * S}–{(block + 1) * S})\n"
                         f"{k_goal.size} goals, {k_coll.size} collisions", fontsize=8)
            ax.tick_params(labelsize=7)
            for handle, label in zip(*ax.get_legend_handles_labels()):
                legend.setdefault(label, handle)
        row[0].set_ylabel("y [m]")
        for ax in row:
            ax.set_xlabel("x [m]", fontsize=8)
    fig.legend(list(legend.values()), list(legend.keys()), loc="lower center",
               ncol=len(legend), fontsize=8, frameon=False)
    save(fig, path, rect=(0, 0.1 / len(chosen), 1, 1))
    return (f"Robot paths seen from above: blocks {', '.join(str(b + 1) for b in blocks)} of "
            f"{T} ({S} steps each) of one experiment (the one with the median final goal rate) "
            "of each reward's differential_ac cell. Black square: the arena walls at "
            f"±{h:g} m (dotted: the collision distance); stars: goals reached in the block "
            "(filled) and the goal pending at its end (hollow); crosses: collisions, after "
            "which the robot is put back at the start (the line breaks there); dot: the pose at "
            "the start of the block.")


# ---------------------------------------------------------------- curves

def goal_rates(cells: list[NavCell], rng: np.random.Generator, path: Path) -> str:
    """Goals (and collisions) per 1000 steps against steps, mean over experiments with a 95 %
    bootstrap band, one line per reward x learner cell."""
    styles = _learner_styles(cells)
    rewards = list(dict.fromkeys(reward_of(c) for c in cells))
    S = int(cells[0].steps)
    window = shaping.WINDOW_STEPS if shaping.WINDOW_STEPS % S == 0 else S
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    for cell in cells:
        valid = ~cell.diverged
        if not valid.any():
            continue
        c = _colour(reward_of(cell), rewards.index(reward_of(cell)))
        steps = np.arange(1, cell.returns.shape[1] + 1) * S
        for ax, event in zip(axes, ("goal", "collision")):
            if event not in cell.counts:
                continue
            rates = nav_metrics.rate_curve(cell.counts[event][valid], S, window)
            mean, lo, hi = _bootstrap_band(rates, rng)
            ax.fill_between(steps, lo, hi, color=c, alpha=0.15, lw=0)
            ax.plot(steps, mean, color=c, ls=styles[learner_of(cell)], lw=1.4,
                    label=f"{reward_of(cell)}, {learner_of(cell)} (n = {int(valid.sum())})")
    T = cells[0].returns.shape[1]
    k = nav_metrics.final_blocks(T, shaping.SHARE)
    for ax, what in zip(axes, ("goals", "collisions")):
        ax.axvspan((T - k) * S, T * S, color="0.9", zorder=0)
        ax.set_xlabel("steps")
        ax.set_ylabel(f"{what} per 1000 steps")
        ax.set_title(f"{what} per 1000 steps ({window}-step moving window)")
        ax.set_ylim(bottom=0)
    handles, labels = axes[0].get_legend_handles_labels()
    rows = -(-len(labels) // 3)
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    save(fig, path, rect=(0, 0.05 * rows, 1, 1))
    return (f"Goal rate (left) and collision rate (right) per 1000 steps against training "
            f"steps, in a {window}-step moving window (the window of claim N1), mean over "
            "experiments with a 95 % bootstrap band over experiments; one line per reward "
            "(colour) × learner (line style) cell. Grey: the final 10 % of training, the window "
            "of the final goal rate (N3).")


def avg_reward(cells: list[NavCell], rng: np.random.Generator, path: Path) -> str | None:
    """R̄ (the learner's diagnostic ``avg_reward``) against steps for the differential_ac cells,
    beside the empirical reward per step of the same blocks."""
    chosen = [c for c in _differential(cells) if "avg_reward" in c.diagnostics]
    if not chosen:
        return None
    S = int(chosen[0].steps)
    fig, axes = plt.subplots(1, len(chosen), figsize=(4.6 * len(chosen), 3.8), squeeze=False)
    for i, (ax, cell) in enumerate(zip(axes[0], chosen)):
        valid = ~cell.diverged & np.isfinite(cell.diagnostics["avg_reward"]).all(axis=1)
        c = _colour(reward_of(cell), i)
        T = cell.returns.shape[1]
        steps = np.arange(1, T + 1) * S
        k = nav_metrics.final_blocks(T, shaping.SHARE)
        ax.axvspan((T - k) * S, T * S, color="0.9", zorder=0)
        if valid.any():
            mean, lo, hi = _bootstrap_band(cell.diagnostics["avg_reward"][valid], rng)
            emp = (cell.returns[valid] / S).mean(axis=0)
            ax.plot(steps, emp, color="0.55", lw=3, alpha=0.6,
                    label="reward per step (empirical)")
            ax.fill_between(steps, lo, hi, color=c, alpha=0.2, lw=0)
            ax.plot(steps, mean, color=c, lw=1.1, label="R̄ (learner's estimate)")
        ax.axhline(0, color="0.5", lw=0.5)
        ax.set_title(f"{reward_of(cell)}, {learner_of(cell)} (n = {int(valid.sum())})",
                     fontsize=9)
        ax.set_xlabel("steps")
        legend(ax, fontsize=7)
    axes[0][0].set_ylabel("average reward per step")
    save(fig, path)
    return ("The differential actor-critic's average-reward estimate R̄ (diagnostic "
            "avg_reward, the mean over each block of 1000 steps) against training steps, mean "
            "over experiments with a 95 % bootstrap band, one panel per reward; wide grey line: "
            "the empirical reward per step of the same blocks (return / steps), which R̄ "
            "tracks closely once learning is under way. Grey band: the final "
            "10 % of training, where claims N2 ask that R̄ settles and matches the reward rate.")


def figures(results: Path, grid: str, cells: list[NavCell], rng: np.random.Generator,
            out: Path) -> list[tuple[str, str]]:
    """Draw the navigation figures into ``out``; returns (file name, caption) pairs."""
    figs = []
    for name, draw, args in (("nav_paths.png", paths, (results, grid, cells)),
                             ("nav_goal_rates.png", goal_rates, (cells, rng)),
                             ("nav_avg_reward.png", avg_reward, (cells, rng))):
        caption = draw(*args, out / name)
        if caption is not None:
            figs.append((name, caption))
    return figs
