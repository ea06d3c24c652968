"""The arm paper's claims glue (Engel et al., ``001_04568ab9104054c1``): cells, metrics,
readings and its own claim kind, for ``bench/papers/engel2014/claims.toml``.

Metrics (the formulas are :mod:`bench.papers.engel2014.metrics` and :mod:`bench.claims.metrics`):

- ``steady_state_error``: Table 3, per experiment, of the final greedy trial;
- ``reach_time``: Fig. 8, the time the final greedy response first reaches 90 % of the way to
  the target (censored at the trial's length when it never does);
- ``learning_settling_time``, ``learning_rise_time``: Table 2, Eqs. (A.3)–(A.5), statistics of
  the mean learning curve (A.1).

Readings of Appendix A (``READINGS``; a claims file names one in ``[reading]``):

- ``normalisation``: ``minmax`` (R̄ − min)/(max − min) over the curve's trials;
  ``minmax-skip1`` the same with min and max taken over trials 2 … N (the first trial of an
  untrained learner can dwarf the rest); ``final`` no normalisation, the settling band is
  ε |R̄_f| on the raw returns (A.3 applied to the returns as they are). The rise time (A.5) is
  invariant to these (an increasing affine map), the settling time is not.
- ``greedy_in_curve``: whether the final greedy test trial is a point of the learning curve
  (the paper's curve has N_t = 200 learning trials; Table 3 and Fig. 8 come from a response
  "after learning").

Kind ``more_variable`` (T2-sqrt-unstable, the paper's "unstable learning"): ``metric``'s
standard deviation over experiments in ``cells[0]`` exceeds that of every other cell (paired CI
of each difference above 0), and the learning curve of ``cells[0]`` settles later than every
other's or never (paired CI of each settling-time difference above 0; a curve that never
settles is later than any that does, two that never settle are undefined).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.claims import metrics as response
from bench.claims.kinds import Context, Outcome, difference_part, short_name, std_difference_part
from bench.claims.paper import Cell, CurveMetric, ExperimentMetric, Reading, Values
from bench.claims.verdicts import ABOVE_ZERO
from bench.papers.engel2014 import metrics
from bench.store import results as store

C_FINAL = 25
"""Appendix A: c = 25 trials."""
EPS_BAND = 0.05
"""Appendix A: ε = 0.05."""
LAST_SAMPLES = 25
"""Table 3: "based on the 25 last samples of each experiment"."""
READINGS = {"normalisation": ("minmax", "minmax-skip1", "final"),
            "greedy_in_curve": (False, True)}


@dataclass
class ArmCell(Cell):
    returns: np.ndarray = None     # (E, T) undiscounted Σ r per trial
    final_phi: np.ndarray = None   # (E, S+1) angle path of the last trial
    dt: float = 0.0
    steps: int = 0
    greedy_final: bool = True

    @property
    def trial_duration(self) -> float:
        return self.dt * self.steps  # T_t of Table 1

    @property
    def target(self) -> float:
        return float(self.document["reward"]["config"]["target"][0])

    @property
    def start(self) -> float:
        return float(self.document["plant"]["config"]["phi0"])


def load_cells(results: Path, grid: str, seed: int | None) -> list[ArmCell]:
    cells = []
    for entry in store.read_index(results, grid, seed):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        traj = store.load_trajectories(folder)
        cells.append(ArmCell(key=entry["key"], axes=entry["axes"], document=record["document"],
                             seeds=traj.seeds, diverged=traj.diverged, returns=traj.returns,
                             final_phi=traj.states[:, -1, :, 0], dt=float(traj.info["dt"]),
                             steps=int(traj.info["steps"]),
                             greedy_final=bool(traj.info.get("greedy_final", True))))
    return cells


# ---------------------------------------------------------------- per-experiment metrics

def steady_state_error(cell: ArmCell, reading: Reading) -> Values:
    """Table 3: mean |wrap(φ^d − φ)| over the last 25 samples of the final greedy trial."""
    return Values(response.steady_state_error(cell.final_phi, cell.target, last=LAST_SAMPLES))


def reach_time(cell: ArmCell, reading: Reading) -> Values:
    """Fig. 8: time of the first sample at ≥ 90 % of the way to the target; a response that
    never gets there counts as the trial's length T_t, censored (it is at least that late)."""
    t = response.step_response_metrics(cell.final_phi, cell.start, cell.target,
                                      cell.dt).reach_time
    never = np.isnan(t) & ~np.asarray(cell.diverged, bool)
    return Values(np.where(never, cell.trial_duration, t), censored=never)


# ---------------------------------------------------------------- learning-curve metrics

def curve_rows(cell: ArmCell, reading: Reading) -> np.ndarray:
    """The per-experiment learning curves (E, T'): every trial, or the learning trials only
    when the last one is a greedy test that ``greedy_in_curve`` leaves out."""
    if cell.greedy_final and not reading["greedy_in_curve"]:
        return cell.returns[:, :-1]
    return cell.returns


def _normalised(curve: np.ndarray, reading: Reading) -> np.ndarray:
    mode = reading["normalisation"]
    if mode == "final":
        return np.asarray(curve, dtype=np.float64)
    return metrics.normalise_curve(curve, exclude_first=mode == "minmax-skip1")


def settling(cell: ArmCell, reading: Reading) -> Callable[[np.ndarray], float]:
    """τ_s of Eq. (A.3) of a mean curve; +inf when the curve is outside the band at its last
    trial (not settled within the experiment: later than any time), NaN for a flat curve."""
    T_t = cell.trial_duration

    def fn(curve: np.ndarray) -> float:
        try:
            s = metrics.learning_settling_time(_normalised(curve, reading), T_t, c=C_FINAL,
                                               eps=EPS_BAND)
        except metrics.MetricError:
            return float("nan")
        return s.time if s.settled else float("inf")
    return fn


def rise(cell: ArmCell, reading: Reading) -> Callable[[np.ndarray], float]:
    """τ_rise of Eqs. (A.4), (A.5) of a mean curve; NaN where undefined (R̄_f = R̄_1)."""
    T_t = cell.trial_duration

    def fn(curve: np.ndarray) -> float:
        try:
            r = metrics.learning_rise_time(_normalised(curve, reading), T_t, c=C_FINAL)
        except metrics.MetricError:
            return float("nan")
        return r.rise if r.defined else float("nan")
    return fn


METRICS = {
    "steady_state_error": ExperimentMetric("steady_state_error", "rad", steady_state_error,
                                           "Table 3"),
    "reach_time": ExperimentMetric("reach_time", "s", reach_time, "Fig. 8"),
    "learning_settling_time": CurveMetric("learning_settling_time", "s", curve_rows, settling,
                                          "Table 2, Eq. (A.3)"),
    "learning_rise_time": CurveMetric("learning_rise_time", "s", curve_rows, rise,
                                      "Table 2, Eqs. (A.4), (A.5)"),
}


# ---------------------------------------------------------------- the paper's own kind

def more_variable(claim: Any, ctx: Context) -> Outcome:
    chosen = [ctx.cell(w, claim) for w in claim.cells]
    x, nx = chosen[0], short_name(claim.cells[0])
    metric = ctx.metric(claim.metric)
    parts = []
    for w, other in zip(claim.cells[1:], chosen[1:]):
        parts.append(std_difference_part(ctx, x, other, metric, ABOVE_ZERO,
                                         f"sd({nx})−sd({short_name(w)})"))
    settle = METRICS["learning_settling_time"]
    for w, other in zip(claim.cells[1:], chosen[1:]):
        part = difference_part(ctx, x, other, settle, ABOVE_ZERO,
                               f"τs({nx})−τs({short_name(w)})")
        parts.append(dataclasses.replace(part, unit=settle.unit))
    return Outcome(parts, paper=f"{nx} more variable, settles later or never",
                   detail="a curve that never settles is later than any that does")


KINDS = {"more_variable": more_variable}
