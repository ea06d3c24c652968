"""Published claims against our results: claims.toml → verdicts.

A paper folder ``bench/papers/<paper>/`` holds ``grid.toml`` (the exact source of every number)
and ``claims.toml``: the paper's values verbatim, each claim with a tolerance and its reason,
written before the results were seen, and a status: ``reproduces``, or ``deviates`` with a
written reason after an honest attempt. Claims are checked on stored results only.

Claim kinds (``kind``):

- ``within``: the cell's ``metric`` lies within ±``tolerance`` (relative) of ``paper``.
- ``order``: ``metric`` increases along ``cells``; each paired bootstrap CI of the difference of
  neighbours excludes 0.
- ``less``: ``metric`` of ``cells[0]`` is below that of ``cells[1]``; the paired CI of the
  difference lies below 0.
- ``no_later``: the mean of ``metric`` for ``cells[0]`` is at most that of ``cells[1]``.
- ``more_variable``: the standard deviation over experiments of ``metric`` in ``cells[0]`` exceeds
  that of every other cell (paired CI of each difference above 0), and the learning curve of
  ``cells[0]`` does not settle or settles later than every other's.

Kinds of the navigation (reward-shaping) claims, whose thresholds are ours (the paper gives no
numbers); their metrics read the plant's events and the learner's R̄ (:mod:`bench.nav_metrics`):

- ``greater``: ``metric`` of ``cells[0]`` is above that of ``cells[1]``; the paired CI of the
  difference lies above 0.
- ``faster``: the curve metric (a time) of ``cells[0]`` is at most ``tolerance`` times that of
  ``cells[1]``: the paired bootstrap CI of t_0 − tolerance · t_1 lies below 0.
- ``settled``: the change of the mean ``metric`` curve (R̄) over the last 10 % of training
  (least-squares slope × window length), relative to its level there, is below ``tolerance``.
- ``matches``: the mean ``metric`` (R̄) over the last 10 % of training is within ``tolerance``
  (relative) of the empirical reward per step of the same steps.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench import metrics, nav_metrics, stats, store
from bench.errors import ResultsError, RewardlabError, did_you_mean
from bench.grid import PAPERS
from bench.seeding import Role, generator

KINDS = ("within", "order", "less", "no_later", "more_variable", "greater", "faster", "settled",
         "matches")
STATUSES = ("reproduces", "deviates")
CLAIM_KEYS = ("id", "kind", "metric", "cells", "paper", "unit", "tolerance", "reason", "status",
              "deviation", "source", "statement")
N_RESAMPLES = 4000
C_FINAL = 25  # Appendix A: c = 25 trials
EPS_BAND = 0.05  # Appendix A: ε = 0.05


class ClaimsError(RewardlabError):
    """A claims file that cannot be read or validated."""


# ---------------------------------------------------------------- per-cell data

@dataclass
class CellData:
    """What the claims of one cell need, read from the store (no plugin is built)."""

    key: str
    axes: dict[str, Any]
    document: dict[str, Any]
    seeds: np.ndarray
    returns: np.ndarray          # (E, T) undiscounted, the learning curve's values
    final_phi: np.ndarray        # (E, S+1) angle path of the final greedy trial
    diverged: np.ndarray         # (E,)
    dt: float
    steps: int
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)
    counts: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """Navigation cells: events per block (E, T), e.g. ``goal`` and ``collision``."""
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """Navigation cells: the learner's per-block diagnostics (E, T), e.g. ``avg_reward``."""

    @property
    def trial_duration(self) -> float:
        return self.dt * self.steps  # T_t of Table 1

    @property
    def target(self) -> float:
        return float(self.document["reward"]["config"]["target"][0])

    @property
    def start(self) -> float:
        return float(self.document["plant"]["config"]["phi0"])


def load_cells(results: Path, grid: str) -> list[CellData]:
    cells = []
    for entry in store.read_index(results, grid):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        traj = store.load_trajectories(folder)
        cells.append(CellData(key=entry["key"], axes=entry["axes"], document=record["document"],
                              seeds=traj.seeds, returns=traj.returns,
                              final_phi=traj.states[:, -1, :, 0], diverged=traj.diverged,
                              dt=float(traj.info["dt"]), steps=int(traj.info["steps"])))
    return cells


# ---------------------------------------------------------------- metrics of a cell

def steady_state_error(cell: CellData) -> np.ndarray:
    """Per-experiment steady-state error of the final greedy trial (Table 3)."""
    return metrics.steady_state_error(cell.final_phi, cell.target, last=25)


def reach_time(cell: CellData) -> np.ndarray:
    """Per-experiment time to first reach 90 % of the way to the target (Fig. 8)."""
    return metrics.step_response_metrics(cell.final_phi, cell.start, cell.target,
                                         cell.dt).reach_time


def _settling(trial_duration: float) -> Callable[[np.ndarray], float]:
    def fn(curve: np.ndarray) -> float:
        try:
            s = metrics.learning_settling_time(metrics.normalise_curve(curve), trial_duration,
                                               c=C_FINAL, eps=EPS_BAND)
        except metrics.MetricError:  # a flat curve: no settling time (n.a.), not an error
            return float("nan")
        return s.time if s.settled else float("nan")
    return fn


def _rise(trial_duration: float) -> Callable[[np.ndarray], float]:
    def fn(curve: np.ndarray) -> float:
        try:
            r = metrics.learning_rise_time(metrics.normalise_curve(curve), trial_duration,
                                           c=C_FINAL)
        except metrics.MetricError:
            return float("nan")
        return r.rise if r.defined else float("nan")
    return fn


PER_EXPERIMENT: dict[str, Callable[[CellData], np.ndarray]] = {
    "steady_state_error": steady_state_error,
    "reach_time": reach_time,
}
CURVE: dict[str, Callable[[float], Callable[[np.ndarray], float]]] = {
    "learning_settling_time": _settling,
    "learning_rise_time": _rise,
}


# ---------------------------------------------------------------- navigation metrics

NAV_SHARE = 0.1
"""The final window: the last 10 % of training (N2, N3, the final goal rate)."""
NAV_WINDOW_STEPS = 5000
"""Moving window of the goal-rate curve whose time to 80 % N1 measures [steps]."""
NAV_FRACTION = 0.8
"""N1: time to reach 80 % of the final goal rate."""


def load_nav_cells(results: Path, grid: str) -> list[CellData]:
    """Cells of a continuing navigation grid: per-block event counts, returns and diagnostics
    only (the per-step states are not read)."""
    import json

    import pyarrow.parquet as pq
    cells = []
    for entry in store.read_index(results, grid):
        folder = store.grid_dir(results, grid) / entry["key"]
        record = store.read_cell(folder)
        try:
            info = json.loads((folder / "trajectory_info.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise ResultsError(f"results of {folder} lack a readable trajectory_info.json",
                               "rerun the grid") from None
        T, S = int(info["trials"]), int(info["steps"])
        events = list(info.get("event_names", []))
        seeds = sorted(store.completed_seeds(folder, check=False))
        if not seeds:
            raise ResultsError(f"no complete seeds in {folder}", "run the grid first")
        E = len(seeds)
        returns = np.empty((E, T))
        diverged = np.zeros(E, dtype=bool)
        counts = {e: np.empty((E, T)) for e in events}
        diags: dict[str, np.ndarray] = {}
        for b, seed in enumerate(seeds):
            steps_path, trials_path = store.seed_paths(folder, seed)
            try:
                tr = pq.read_table(trials_path)
                st = pq.read_table(steps_path, columns=[f"event.{e}" for e in events])
            except Exception:
                raise ResultsError(f"results of seed {seed} in {folder} are corrupt",
                                   "delete the seed's files, or rerun with --force") from None
            returns[b] = tr.column("return").to_numpy()
            diverged[b] = bool(tr.column("diverged").to_numpy(zero_copy_only=False).any())
            for e in events:
                counts[e][b] = st.column(f"event.{e}").to_numpy().reshape(T, S + 1)[:, :S] \
                    .sum(axis=1)
            for name in tr.column_names:
                if name.startswith("diag."):
                    diags.setdefault(name[5:], np.full((E, T), np.nan))[b] = \
                        tr.column(name).to_numpy()
        cells.append(CellData(key=entry["key"], axes=entry["axes"], document=record["document"],
                              seeds=np.asarray(seeds, dtype=np.int64), returns=returns,
                              final_phi=np.empty((E, 0)), diverged=diverged,
                              dt=float(info["dt"]), steps=S, counts=counts, diagnostics=diags))
    return cells


def _counts(cell: CellData, event: str) -> np.ndarray:
    if event not in cell.counts:
        raise ResultsError(f"cell {cell.key} has no '{event}' events",
                           "navigation metrics need a plant with goal and collision events")
    return cell.counts[event]


def final_goal_rate(cell: CellData) -> np.ndarray:
    """Goals per 1000 steps over the last 10 % of training, per experiment."""
    return nav_metrics.final_rate(_counts(cell, "goal"), cell.steps, NAV_SHARE)


def final_collision_rate(cell: CellData) -> np.ndarray:
    """Collisions per 1000 steps over the last 10 % of training, per experiment."""
    return nav_metrics.final_rate(_counts(cell, "collision"), cell.steps, NAV_SHARE)


def final_steps_per_goal(cell: CellData) -> np.ndarray:
    """Steps per goal over the last 10 % of training, per experiment (NaN without a goal)."""
    return nav_metrics.steps_per_goal(_counts(cell, "goal"), cell.steps, NAV_SHARE)


def _time_to_80(block_steps: int) -> Callable[[np.ndarray], float]:
    """Mean goal counts per block (T,) → steps to 80 % of the final goal rate (censored at the
    training length when the curve does not rise, see nav_metrics.time_to_fraction)."""
    def fn(mean_counts: np.ndarray) -> float:
        curve = nav_metrics.rate_curve(mean_counts, block_steps, NAV_WINDOW_STEPS)
        return nav_metrics.time_to_fraction(curve, block_steps, NAV_FRACTION, NAV_SHARE).steps
    return fn


PER_EXPERIMENT.update({
    "final_goal_rate": final_goal_rate,
    "final_collision_rate": final_collision_rate,
    "steps_per_goal": final_steps_per_goal,
})
NAV_CURVE = {"time_to_80pct_goal_rate": _time_to_80}
NAV_METRICS = ("final_goal_rate", "final_collision_rate", "steps_per_goal",
               *NAV_CURVE, "avg_reward")
METRICS = (*PER_EXPERIMENT, *CURVE, *NAV_CURVE, "avg_reward")


# ---------------------------------------------------------------- claims file

@dataclass(frozen=True)
class Claim:
    id: str
    kind: str
    metric: str
    cells: tuple[dict[str, Any], ...]
    paper: Any
    unit: str
    tolerance: float | None
    reason: str
    status: str
    deviation: str
    source: str
    statement: str


@dataclass(frozen=True)
class ClaimsFile:
    paper: str
    title: str
    grid: str
    claims: tuple[Claim, ...]
    path: Path


def claims_path(paper: str) -> Path:
    path = PAPERS / paper / "claims.toml"
    if not path.is_file():
        known = sorted(p.parent.name for p in PAPERS.glob("*/claims.toml"))
        raise ClaimsError(f"no claims for paper '{paper}'.{did_you_mean(paper, known)}",
                          f"Papers with claims: {', '.join(known) or '(none)'}")
    return path


def load_claims(paper: str, path: Path | None = None) -> ClaimsFile:
    path = path or claims_path(paper)
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ClaimsError(f"cannot read claims file {path}: {err}", "fix the file") from None
    claims = []
    seen = set()
    for i, raw in enumerate(doc.get("claim", [])):
        where = f"{path} claim {i + 1}"
        for key in raw:
            if key not in CLAIM_KEYS:
                raise ClaimsError(f"{where}: unknown key '{key}'.{did_you_mean(key, CLAIM_KEYS)}",
                                  f"Known keys: {', '.join(CLAIM_KEYS)}")
        for key in ("id", "kind", "metric", "cells", "reason", "status"):
            if key not in raw:
                raise ClaimsError(f"{where}: missing '{key}'", f"add {key} = ...")
        if raw["kind"] not in KINDS:
            raise ClaimsError(f"{where}: unknown kind '{raw['kind']}'", f"use one of {KINDS}")
        if raw["metric"] not in METRICS:
            raise ClaimsError(f"{where}: unknown metric '{raw['metric']}'."
                              f"{did_you_mean(raw['metric'], METRICS)}", f"use one of {METRICS}")
        if raw["status"] not in STATUSES:
            raise ClaimsError(f"{where}: status must be one of {STATUSES}", "fix the status")
        if raw["status"] == "deviates" and not raw.get("deviation"):
            raise ClaimsError(f"{where}: a deviating claim needs a 'deviation' text",
                              "say what was tried and what the numbers were")
        if raw["id"] in seen:
            raise ClaimsError(f"{where}: duplicate id '{raw['id']}'", "give each claim its id")
        seen.add(raw["id"])
        cells = raw["cells"] if isinstance(raw["cells"], list) else [raw["cells"]]
        if raw["kind"] == "within" and ("paper" not in raw or "tolerance" not in raw):
            raise ClaimsError(f"{where}: a 'within' claim needs paper and tolerance",
                              "add both")
        if raw["kind"] in ("faster", "settled", "matches") and "tolerance" not in raw:
            raise ClaimsError(f"{where}: a '{raw['kind']}' claim needs a tolerance",
                              "add tolerance = ... (ours, fixed before running)")
        claims.append(Claim(id=raw["id"], kind=raw["kind"], metric=raw["metric"],
                            cells=tuple(cells), paper=raw.get("paper"), unit=raw.get("unit", ""),
                            tolerance=raw.get("tolerance"), reason=raw["reason"],
                            status=raw["status"], deviation=raw.get("deviation", ""),
                            source=raw.get("source", ""), statement=raw.get("statement", "")))
    if not claims:
        raise ClaimsError(f"{path} holds no [[claim]]", "add claims")
    return ClaimsFile(paper=doc.get("paper", paper), title=doc.get("title", ""),
                      grid=doc.get("grid", paper), claims=tuple(claims), path=Path(path))


# ---------------------------------------------------------------- evaluation

@dataclass
class Verdict:
    claim: Claim
    holds: bool
    ours: str
    ci: str
    paper: str
    tolerance: str
    detail: str = ""
    values: dict[str, Any] = field(default_factory=dict)

    @property
    def expected(self) -> bool:
        """Whether the outcome agrees with the claim's status (strict: a deviating claim that
        holds again is unexpected, as a strict xfail)."""
        return self.holds == (self.claim.status == "reproduces")

    @property
    def label(self) -> str:
        if self.claim.status == "reproduces":
            return "pass" if self.holds else "FAIL"
        return "deviates (as recorded)" if not self.holds else "HOLDS NOW: update status"


def _rng(claim: Claim, base_seed: int) -> np.random.Generator:
    stable = int.from_bytes(hashlib.sha256(claim.id.encode()).digest()[:4], "little")
    return generator(base_seed, stable, Role.STATISTICS)


def _select(cells: list[CellData], where: dict[str, Any], claim: Claim) -> CellData:
    hits = [c for c in cells if all(c.axes.get(k) == v for k, v in where.items())]
    if len(hits) != 1:
        raise ResultsError(f"claim {claim.id}: {len(hits)} cells match {where}",
                           "the results must hold exactly one cell per claimed combination")
    return hits[0]


def _fmt(x: float, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n.a."
    text = f"{x:.4g}"
    return f"{text} {unit}".strip()


def _ci(low: float, high: float, unit: str = "") -> str:
    if not (math.isfinite(low) and math.isfinite(high)):
        return "n.a."
    return f"[{low:.4g}, {high:.4g}]" + (f" {unit}" if unit else "")


def _paired_valid(*cells: CellData) -> list[np.ndarray]:
    """Row masks selecting the seeds that all cells share and none diverged in."""
    common = set(cells[0].seeds.tolist())
    for c in cells[1:]:
        common &= set(c.seeds.tolist())
    for c in cells:
        common -= set(c.seeds[c.diverged].tolist())
    return [np.isin(c.seeds, sorted(common)) for c in cells]


def _curve_fn(claim: Claim, cell: CellData) -> Callable[[np.ndarray], float]:
    return CURVE[claim.metric](cell.trial_duration)


def _evaluate_within(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    cell = _select(cells, claim.cells[0], claim)
    paper = float(claim.paper)
    tol = float(claim.tolerance)
    lo_ok, hi_ok = paper * (1 - tol), paper * (1 + tol)
    valid = ~cell.diverged
    if claim.metric in PER_EXPERIMENT:
        values = PER_EXPERIMENT[claim.metric](cell)[valid]
        iv = stats.bootstrap_ci(values, rng, n_resamples=N_RESAMPLES)
        est, low, high, extra = iv.estimate, iv.low, iv.high, ""
    else:
        iv = stats.curve_statistic_ci(cell.returns, _curve_fn(claim, cell), rng,
                                      n_resamples=N_RESAMPLES, valid=valid)
        est, low, high = iv.estimate, iv.low, iv.high
        extra = f"; defined in {100 * iv.defined_share:.0f}% of resamples"
    holds = math.isfinite(est) and lo_ok <= est <= hi_ok
    return Verdict(claim, holds, ours=_fmt(est, claim.unit), ci=_ci(low, high),
                   paper=_fmt(paper, claim.unit),
                   tolerance=f"±{100 * tol:.0f}% → [{lo_ok:.4g}, {hi_ok:.4g}]",
                   detail=f"n = {int(valid.sum())} experiments, {int(cell.diverged.sum())} "
                          f"diverged{extra}",
                   values={"estimate": est, "low": low, "high": high})


def _paired_metric_difference(claim: Claim, a: CellData, b: CellData,
                              rng: np.random.Generator) -> stats.Interval | stats.CurveInterval:
    """CI of metric(a) − metric(b) over paired experiments."""
    va, vb = _paired_valid(a, b)
    if claim.metric in PER_EXPERIMENT:
        xa, xb = PER_EXPERIMENT[claim.metric](a)[va], PER_EXPERIMENT[claim.metric](b)[vb]
        return stats.paired_difference_ci(xa, xb, rng, n_resamples=N_RESAMPLES)
    # Side by side, the two curves are resampled with the same experiments (paired).
    fa, fb = _curve_fn(claim, a), _curve_fn(claim, b)
    T = a.returns.shape[1]
    joint = np.concatenate([a.returns[va], b.returns[vb]], axis=1)
    return stats.curve_statistic_ci(joint, lambda c: fa(c[:T]) - fb(c[T:]), rng,
                                    n_resamples=N_RESAMPLES)


def _name(where: dict[str, Any]) -> str:
    """A short name for a selected cell: its axis values (a variant's values, joined)."""
    def show(v: Any) -> str:
        return "/".join(str(x) for x in v.values()) if isinstance(v, dict) else str(v)
    return ",".join(show(v) for v in where.values())


def _evaluate_order(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    chosen = [_select(cells, w, claim) for w in claim.cells]
    holds, parts, cis, values = True, [], [], {}
    for (wa, a), (wb, b) in zip(zip(claim.cells, chosen), zip(claim.cells[1:], chosen[1:])):
        iv = _paired_metric_difference(claim, b, a, rng)  # b − a > 0 when the order holds
        ok = math.isfinite(iv.low) and iv.low > 0
        holds &= ok
        parts.append(f"{_name(wb)}−{_name(wa)} = {_fmt(iv.estimate, claim.unit)}")
        cis.append(_ci(iv.low, iv.high))
        values[f"{_name(wb)}-{_name(wa)}"] = (iv.estimate, iv.low, iv.high)
    return Verdict(claim, holds, ours="; ".join(parts), ci="; ".join(cis),
                   paper=" < ".join(_name(w) for w in claim.cells),
                   tolerance="each CI > 0", values=values)


def _evaluate_less(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    a, b = (_select(cells, w, claim) for w in claim.cells[:2])
    iv = _paired_metric_difference(claim, a, b, rng)
    holds = math.isfinite(iv.high) and iv.high < 0 and math.isfinite(iv.estimate)
    na, nb = _name(claim.cells[0]), _name(claim.cells[1])
    return Verdict(claim, holds, ours=f"{na}−{nb} = {_fmt(iv.estimate, claim.unit)}",
                   ci=_ci(iv.low, iv.high), paper=f"{na} < {nb}", tolerance="CI < 0",
                   values={"estimate": iv.estimate, "low": iv.low, "high": iv.high})


def _evaluate_no_later(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    a, b = (_select(cells, w, claim) for w in claim.cells[:2])
    va, vb = _paired_valid(a, b)
    xa, xb = PER_EXPERIMENT[claim.metric](a)[va], PER_EXPERIMENT[claim.metric](b)[vb]
    # A response that never reaches 90 % counts as the whole trial (it is at least that late).
    horizon = a.trial_duration
    xa, xb = np.where(np.isfinite(xa), xa, horizon), np.where(np.isfinite(xb), xb, horizon)
    iv = stats.paired_difference_ci(xa, xb, rng, n_resamples=N_RESAMPLES)
    holds = iv.estimate <= 0
    na, nb = _name(claim.cells[0]), _name(claim.cells[1])
    return Verdict(claim, holds, ours=f"{na} {_fmt(xa.mean(), claim.unit)} vs {nb} "
                                      f"{_fmt(xb.mean(), claim.unit)}",
                   ci=f"diff {_ci(iv.low, iv.high)}", paper=f"{na} ≤ {nb}",
                   tolerance="mean difference ≤ 0",
                   detail=f"never reached 90 %: {na} {int((~np.isfinite(PER_EXPERIMENT[claim.metric](a)[va])).sum())}, "
                          f"{nb} {int((~np.isfinite(PER_EXPERIMENT[claim.metric](b)[vb])).sum())}",
                   values={"a": float(xa.mean()), "b": float(xb.mean()), "low": iv.low,
                           "high": iv.high})


def _evaluate_more_variable(claim: Claim, cells: list[CellData],
                            rng: np.random.Generator) -> Verdict:
    chosen = [_select(cells, w, claim) for w in claim.cells]
    x, others = chosen[0], chosen[1:]
    holds, parts, cis, values = True, [], [], {}
    for w, o in zip(claim.cells[1:], others):
        vx, vo = _paired_valid(x, o)
        ex, eo = PER_EXPERIMENT[claim.metric](x)[vx], PER_EXPERIMENT[claim.metric](o)[vo]
        iv = stats.std_difference_ci(ex, eo, rng, paired=True, n_resamples=N_RESAMPLES)
        ok = math.isfinite(iv.low) and iv.low > 0
        holds &= ok
        parts.append(f"sd−sd({_name(w)}) = {_fmt(iv.estimate, claim.unit)}")
        cis.append(_ci(iv.low, iv.high))
        values[f"sd-{_name(w)}"] = (iv.estimate, iv.low, iv.high)
    settle = {}
    for w, c in zip(claim.cells, chosen):
        settle[_name(w)] = _settling(c.trial_duration)(c.returns[~c.diverged].mean(axis=0))
    sx = settle[_name(claim.cells[0])]
    later = (not math.isfinite(sx)) or all(
        math.isfinite(settle[_name(w)]) and sx > settle[_name(w)] for w in claim.cells[1:])
    holds &= later
    settle_text = ", ".join(f"{k} {_fmt(v, 's')}" for k, v in settle.items())
    return Verdict(claim, holds, ours="; ".join(parts) + f"; settling: {settle_text}",
                   ci="; ".join(cis), paper=f"{_name(claim.cells[0])} more variable, settles "
                                             "later or never",
                   tolerance="each sd CI > 0 and later/no settling",
                   values={**values, "settling": settle})


def _evaluate_greater(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    a, b = (_select(cells, w, claim) for w in claim.cells[:2])
    va, vb = _paired_valid(a, b)
    xa, xb = PER_EXPERIMENT[claim.metric](a)[va], PER_EXPERIMENT[claim.metric](b)[vb]
    iv = stats.paired_difference_ci(xa, xb, rng, n_resamples=N_RESAMPLES)
    holds = math.isfinite(iv.low) and iv.low > 0
    na, nb = _name(claim.cells[0]), _name(claim.cells[1])
    return Verdict(claim, holds, ours=f"{na} {_fmt(float(xa.mean()))} vs {nb} "
                                      f"{_fmt(float(xb.mean()))} {claim.unit}; diff "
                                      f"{_fmt(iv.estimate)}",
                   ci=_ci(iv.low, iv.high), paper=f"(no number) {na} > {nb}",
                   tolerance="ours: paired CI of the difference > 0",
                   detail=f"n = {int(va.sum())} paired experiments",
                   values={"a": float(xa.mean()), "b": float(xb.mean()), "estimate": iv.estimate,
                           "low": iv.low, "high": iv.high})


def _evaluate_faster(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    a, b = (_select(cells, w, claim) for w in claim.cells[:2])
    va, vb = _paired_valid(a, b)
    tol = float(claim.tolerance)
    ca, cb = _counts(a, "goal")[va], _counts(b, "goal")[vb]
    fa, fb = NAV_CURVE[claim.metric](a.steps), NAV_CURVE[claim.metric](b.steps)
    T = ca.shape[1]
    iv = stats.curve_statistic_ci(np.concatenate([ca, cb], axis=1),
                                  lambda c: fa(c[:T]) - tol * fb(c[T:]), rng,
                                  n_resamples=N_RESAMPLES)
    ta, tb = fa(ca.mean(axis=0)), fb(cb.mean(axis=0))
    holds = math.isfinite(iv.high) and iv.high < 0
    na, nb = _name(claim.cells[0]), _name(claim.cells[1])

    def info(c: np.ndarray, steps: int) -> str:
        curve = nav_metrics.rate_curve(c.mean(axis=0), steps, NAV_WINDOW_STEPS)
        r = nav_metrics.time_to_fraction(curve, steps, NAV_FRACTION, NAV_SHARE)
        return (f"final {r.final:.3g}/1000 steps, first window {r.initial:.3g}"
                + (", did not rise: censored at the training length" if r.censored else ""))

    return Verdict(claim, holds, ours=f"{na} {_fmt(ta, claim.unit)} vs {nb} "
                                      f"{_fmt(tb, claim.unit)} (ratio {_fmt(ta / tb)})",
                   ci=f"t_a − {tol:g} t_b {_ci(iv.low, iv.high)}",
                   paper=f"(no number) {na} ≤ {tol:g} × {nb}",
                   tolerance=f"ours: CI of t_a − {tol:g} t_b < 0",
                   detail=f"{na}: {info(ca, a.steps)}; {nb}: {info(cb, b.steps)}; "
                          f"defined in {100 * iv.defined_share:.0f}% of resamples",
                   values={"a": ta, "b": tb, "ratio": ta / tb, "low": iv.low, "high": iv.high})


def _rbar(cell: CellData, claim: Claim) -> np.ndarray:
    if claim.metric not in cell.diagnostics:
        raise ResultsError(f"claim {claim.id}: cell {cell.key} has no diagnostic "
                           f"'{claim.metric}'", "use a learner that reports it (differential_ac)")
    return cell.diagnostics[claim.metric]


def _evaluate_settled(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    cell = _select(cells, claim.cells[0], claim)
    valid = ~cell.diverged
    rbar = _rbar(cell, claim)
    tol = float(claim.tolerance)
    iv = stats.curve_statistic_ci(rbar, lambda c: nav_metrics.relative_trend(c, NAV_SHARE),
                                  rng, n_resamples=N_RESAMPLES, valid=valid)
    curve = rbar[valid].mean(axis=0)
    k = nav_metrics.final_blocks(curve.size, NAV_SHARE)
    single = nav_metrics.relative_change(curve, NAV_SHARE)
    holds = math.isfinite(iv.estimate) and iv.estimate < tol
    return Verdict(claim, holds, ours=f"{100 * iv.estimate:.3g} % (R̄ ≈ "
                                      f"{curve[-k:].mean():.4g})",
                   ci=_ci(100 * iv.low, 100 * iv.high, "%"),
                   paper="(no number) R̄ converges",
                   tolerance=f"ours: change over the last {100 * NAV_SHARE:.0f} % < "
                             f"{100 * tol:.0f} %",
                   detail=f"n = {int(valid.sum())} experiments; last block vs the block before "
                          f"the window: {curve[-k - 1]:.4g} → {curve[-1]:.4g} "
                          f"({100 * single:.3g} %)",
                   values={"estimate": iv.estimate, "low": iv.low, "high": iv.high,
                           "single_block_change": single})


def _evaluate_matches(claim: Claim, cells: list[CellData], rng: np.random.Generator) -> Verdict:
    cell = _select(cells, claim.cells[0], claim)
    valid = ~cell.diverged
    rbar = _rbar(cell, claim)
    rate = cell.returns / cell.steps  # empirical reward per step of each block
    tol = float(claim.tolerance)
    T = rbar.shape[1]
    iv = stats.curve_statistic_ci(
        np.concatenate([rbar, rate], axis=1),
        lambda c: nav_metrics.relative_mismatch(c[:T], c[T:], NAV_SHARE), rng,
        n_resamples=N_RESAMPLES, valid=valid)
    k = nav_metrics.final_blocks(T, NAV_SHARE)
    r_est, r_emp = rbar[valid][:, -k:].mean(), rate[valid][:, -k:].mean()
    holds = math.isfinite(iv.estimate) and iv.estimate <= tol
    return Verdict(claim, holds, ours=f"{100 * iv.estimate:.3g} % (R̄ {r_est:.4g} vs "
                                      f"{r_emp:.4g} per step)",
                   ci=_ci(100 * iv.low, 100 * iv.high, "%"),
                   paper="(no number) R̄ = reward rate",
                   tolerance=f"ours: within {100 * tol:.0f} % over the last "
                             f"{100 * NAV_SHARE:.0f} %",
                   detail=f"n = {int(valid.sum())} experiments",
                   values={"estimate": iv.estimate, "low": iv.low, "high": iv.high,
                           "rbar": float(r_est), "rate": float(r_emp)})


EVALUATORS = {"within": _evaluate_within, "order": _evaluate_order, "less": _evaluate_less,
              "no_later": _evaluate_no_later, "more_variable": _evaluate_more_variable,
              "greater": _evaluate_greater, "faster": _evaluate_faster,
              "settled": _evaluate_settled, "matches": _evaluate_matches}


def evaluate(claims: ClaimsFile, cells: list[CellData]) -> list[Verdict]:
    if not cells:
        raise ResultsError("no cells in the results", "run the grid first")
    base_seed = int(cells[0].document["schedule"]["base_seed"])
    return [EVALUATORS[c.kind](c, cells, _rng(c, base_seed)) for c in claims.claims]


def cells_for(claims: ClaimsFile, results: Path, grid: str | None = None) -> list[Any]:
    """The stored cells a claims file needs, of its grid or of ``grid`` (e.g. an ablation)."""
    # Navigation claims read per-block event counts, not every state (load_nav_cells).
    nav = any(c.metric in NAV_METRICS for c in claims.claims)
    return (load_nav_cells if nav else load_cells)(results, grid or claims.grid)


def check(paper: str, results: Path,
          grid: str | None = None) -> tuple[ClaimsFile, list[Verdict]]:
    claims = load_claims(paper)
    return claims, evaluate(claims, cells_for(claims, results, grid))


def table(verdicts: list[Verdict]) -> str:
    """The claims table as Markdown (claim, paper, ours, 95 % CI, tolerance, verdict)."""
    rows = [("claim", "paper", "ours", "95 % CI", "tolerance", "verdict")]
    rows += [(v.claim.id, v.paper, v.ours, v.ci, v.tolerance, v.label) for v in verdicts]
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)
