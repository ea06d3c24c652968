"""Our versions of the arm paper's figures (Engel et al., Figs. 3-8), from stored results only.

Each function takes loaded trajectories (``bench.store.results.load_trajectories``) and a path, draws
one PNG with matplotlib (Agg: no display needed) and returns its caption.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.claims import metrics as response
from bench.papers.engel2014 import metrics
from bench.run.runner import Trajectories
from bench.types import wrap_angle
from reports.plotting import plt
from reports.plotting import save as _save

COLOURS = {"quadratic": "#1f77b4", "absolute": "#d62728", "sqrt": "#2ca02c"}


def _unwrapped_phi(traj: Trajectories, trial: int = -1) -> np.ndarray:
    """φ of a trial, unwrapped along time and put on the start's branch (rad), (E, S+1)."""
    phi = np.unwrap(traj.states[:, trial, :, 0], axis=-1)
    return phi + 2 * np.pi * np.round((traj.states[:, trial, :1, 0] - phi[:, :1]) / (2 * np.pi))


def _time(traj: Trajectories) -> np.ndarray:
    return np.arange(traj.info["steps"] + 1) * traj.info["dt"]


NONE_LEFT = "every experiment diverged: nothing to draw"


def _nothing(path: Path, caption: str) -> str:
    """A figure of one reward cell none of whose experiments is left to draw."""
    fig, ax = plt.subplots(figsize=(7, 2.5))
    ax.text(0.5, 0.5, NONE_LEFT, ha="center", va="center", transform=ax.transAxes)
    ax.axis("off")
    _save(fig, path)
    return f"{caption} ({NONE_LEFT}.)"


def step_responses(cells: dict[str, Trajectories], target: float, path: Path) -> str:
    """Figs. 3 and 8: the final greedy step response per reward, median experiment (by
    steady-state error) with the band of the middle 50 % of experiments."""
    fig, axes = plt.subplots(1, len(cells), figsize=(4.2 * len(cells), 3.4), sharey=True,
                             squeeze=False)
    for ax, (name, traj) in zip(axes[0], cells.items()):
        ok = ~traj.diverged
        if not ok.any():
            ax.text(0.5, 0.5, NONE_LEFT, ha="center", va="center", transform=ax.transAxes,
                    fontsize=8)
            ax.set_title(name)
            continue
        phi = _unwrapped_phi(traj)[ok]
        t = _time(traj)
        sse = response.steady_state_error(traj.states[ok, -1, :, 0], target)
        median = int(np.argsort(sse)[len(sse) // 2])
        q25, q75 = np.percentile(phi, [25, 75], axis=0)
        c = COLOURS.get(name, "k")
        ax.fill_between(t, q25, q75, color=c, alpha=0.25, label="middle 50 %")
        ax.plot(t, phi[median], color=c, lw=2, label=f"median experiment (seed "
                                                      f"{traj.seeds[ok][median]})")
        ax.axhline(target, color="k", ls="--", lw=1, label="target φ_d")
        ax.set_title(f"{name}: SSE median {np.median(sse):.3f} rad")
        ax.set_xlabel("time [s]")
        ax.legend(fontsize=7, loc="upper right")
    axes[0][0].set_ylabel("φ [rad]")
    _save(fig, path)
    return ("Final greedy step response per reward (Figs. 3 and 8): the experiment with the "
            "median steady-state error, and the band between the 25th and 75th percentile of φ "
            "over experiments; dashed: the target π/2.")


def learning_curves(cells: dict[str, Trajectories], rng: np.random.Generator, path: Path,
                    n_resamples: int = 1000) -> str:
    """Fig. 7: normalised mean learning curves with 95 % bootstrap bands and the settling and
    rise markers of Appendix A."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for name, traj in cells.items():
        ok = ~traj.diverged
        if not ok.any():
            continue
        returns = traj.returns[ok]
        t_t = traj.info["steps"] * traj.info["dt"]
        curve = metrics.learning_curve(returns)
        lo, hi = curve.min(), curve.max()
        if hi == lo:
            continue
        norm = (curve - lo) / (hi - lo)
        e = returns.shape[0]
        idx = rng.integers(0, e, size=(n_resamples, e))
        boot = (returns[idx].mean(axis=1) - lo) / (hi - lo)
        band = np.percentile(boot, [2.5, 97.5], axis=0)
        trials = np.arange(1, len(curve) + 1) * t_t
        c = COLOURS.get(name, "k")
        ax.fill_between(trials, band[0], band[1], color=c, alpha=0.2)
        ax.plot(trials, norm, color=c, lw=1.5, label=name)
        settle = metrics.learning_settling_time(norm, t_t)
        rise = metrics.learning_rise_time(norm, t_t)
        if settle.settled:
            ax.axvline(settle.time, color=c, ls="--", lw=1)
            ax.annotate(f"τs={settle.time:.0f}s", (settle.time, 0.05), color=c, fontsize=8,
                        rotation=90)
        if rise.defined:
            ax.plot([rise.tau10, rise.tau90], [norm[rise.trial10 - 1],
                                                norm[rise.trial90 - 1]], "o", color=c, ms=4)
    ax.set_xlabel("interaction time [s] (trial × T_t)")
    ax.set_ylabel("normalised mean return")
    ax.set_ylim(-0.05, 1.05)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "flat learning curves: nothing was learned", ha="center",
                transform=ax.transAxes)
    _save(fig, path)
    return ("Normalised mean learning curves (Fig. 7) with 95 % bootstrap bands over "
            "experiments; dashed lines: settling time τs (Eq. (A.3)); dots: the 10 % and 90 % "
            "trials of the rise time (Eqs. (A.4), (A.5)).")


def cumulative_parts(traj: Trajectories, target: float, gamma: float, path: Path) -> str:
    """Figs. 4 and 5: step responses of two policies (largest and smallest steady-state error)
    and the position/velocity parts of their cumulative reward, undiscounted and discounted."""
    ok = np.flatnonzero(~traj.diverged)
    if not ok.size:
        return _nothing(path, "Figs. 4 and 5: two final greedy step responses of the "
                              "quadratic reward and their cumulative reward")
    sse = response.steady_state_error(traj.states[ok, -1, :, 0], target)
    picks = {"policy 1 (largest SSE)": ok[int(np.argmax(sse))],
             "policy 2 (smallest SSE)": ok[int(np.argmin(sse))]}
    t = _time(traj)
    fig, axes = plt.subplots(3, 2, figsize=(10, 8))
    phi = _unwrapped_phi(traj)
    for (label, row), ls in zip(picks.items(), ("-", "--")):
        parts = {k: v[row:row + 1, -1] for k, v in traj.components.items()
                 if k in ("phi", "omega")}
        cum = metrics.cumulative_reward_parts(parts, gamma)
        axes[0][0].plot(t, phi[row], ls=ls, label=f"{label}, seed {traj.seeds[row]}")
        axes[0][1].step(t[:-1], traj.actions[row, -1, :, 0], where="post", ls=ls, label=label)
        k = np.arange(1, traj.info["steps"] + 1)
        for r, kind in ((1, "undiscounted"), (2, "discounted")):
            source = cum.undiscounted if kind == "undiscounted" else cum.discounted
            axes[r][0].plot(k, source["phi"][0] + source["omega"][0], ls=ls, label=label)
            axes[r][1].plot(k, source["phi"][0], ls=ls, color="C0", label=f"R_φ {label}")
            axes[r][1].plot(k, source["omega"][0], ls=ls, color="C1", label=f"R_ω {label}")
    axes[0][0].axhline(target, color="k", lw=1, ls=":")
    axes[0][0].set_ylabel("φ [rad]")
    axes[0][1].set_ylabel("u [V]")
    axes[0][0].set_title("final greedy step responses")
    axes[0][1].set_title("their actions")
    for col in range(2):
        axes[0][col].set_xlabel("time [s]")
        axes[0][col].legend(fontsize=7)
    for r, kind in ((1, "R(k), Eq. (9)"), (2, "R^γ(k), Eq. (8)")):
        axes[r][0].set_title(f"total {kind}")
        axes[r][1].set_title(f"position and velocity parts of {kind}")
        for col in range(2):
            axes[r][col].set_xlabel("sample k")
            axes[r][col].legend(fontsize=7)
    _save(fig, path)
    return ("Two final greedy step responses of the quadratic reward (the experiments with the "
            "largest and smallest steady-state error) and their cumulative reward: total and "
            "split into position (R_φ) and velocity (R_ω) parts, undiscounted (Fig. 4, Eq. (9)) "
            "and discounted (Fig. 5, Eq. (8)).")


def normalised_discounted_rewards(traj: Trajectories, target: float, q: tuple[float, float],
                                  gamma: float, path: Path) -> str:
    """Fig. 6: the discounted cumulative reward of the three reward functions along one step
    response (the quadratic reward's median experiment), each normalised to [0, 1]."""
    ok = np.flatnonzero(~traj.diverged)
    if not ok.size:
        return _nothing(path, "Fig. 6: the normalised discounted cumulative reward along the "
                              "quadratic reward's median step response")
    sse = response.steady_state_error(traj.states[ok, -1, :, 0], target)
    row = ok[int(np.argsort(sse)[len(sse) // 2])]
    x_next = traj.states[row, -1, 1:]
    e_phi = np.abs(wrap_angle(target - x_next[:, 0]))
    e_omega = np.abs(0.0 - x_next[:, 1])
    shapes = {"quadratic": lambda e: e * e, "absolute": np.abs,
              "sqrt": lambda e: np.sqrt(np.abs(e))}
    k = np.arange(1, len(e_phi) + 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, f in shapes.items():
        r = -(q[0] * f(e_phi) + q[1] * f(e_omega))
        cum = np.cumsum(gamma ** np.arange(len(r)) * r)
        norm = cum / cum[-1]  # share of the final discounted cumulative reward reached by k
        ax.plot(k, norm, color=COLOURS[name], label=name)
    ax.axvline(10, color="k", ls=":", lw=1)
    ax.set_xlabel("sample k")
    ax.set_ylabel("normalised discounted cumulative reward")
    ax.set_title(f"along the quadratic reward's median step response (seed {traj.seeds[row]})")
    ax.legend()
    _save(fig, path)
    return ("Normalised discounted cumulative reward of the three reward functions along one "
            "step response (Fig. 6): the share of the trial's discounted return reached by "
            "sample k; dotted: k = 10, where the paper reads > 90 % (quadratic), ~60 % "
            "(absolute) and ~40 % (square root).")
