"""Claim kinds: each a small function from a claim and its cells to the parts that decide it.

A kind takes ``(claim, ctx)`` (:class:`Context`: the selected cells, the paper's metrics, the
reading, the statistics stream) and returns an :class:`Outcome`: its :class:`bench.claims.verdicts.Part`
list (statistic, 95 % CI, band), what the paper says, and a detail line. The verdict itself is
:mod:`bench.claims.verdicts`' (reproduces / deviates / inconclusive), the same for every kind.

Kinds of the core (any paper can use them):

- ``within``: the cell's ``metric`` lies within ``paper`` · (1 ± ``tolerance``).
- ``less`` / ``greater``: ``metric`` of ``cells[0]`` is below / above that of ``cells[1]``
  (paired over the seeds the cells share: the CI of the difference lies below / above 0).
- ``order``: ``metric`` increases along ``cells`` (each neighbouring difference above 0).

A paper adds its own in its module's ``KINDS`` (:mod:`bench.claims.paper`), built from the same helpers.

Statistics (:mod:`bench.claims.stats`): per-experiment metrics by the BCa bootstrap of the mean (or of
the paired difference, or of the difference of standard deviations); curve metrics by the
percentile bootstrap of a statistic of the mean curve, experiments resampled together across
cells for paired comparisons. Diverged experiments are left out (and counted in the detail).
Censoring: a per-experiment value given as a bound (e.g. a level never reached) enters at its
bound; a pair where both values are censored says nothing about their order and is undefined;
a curve statistic that is +inf (never settles) makes the CI unbounded on that side.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.claims import stats
from bench.claims.paper import Cell, CurveMetric, ExperimentMetric, Metric, Paper, Reading
from bench.claims.verdicts import ABOVE_ZERO, BELOW_ZERO, Band, Part, tolerance_band
from bench.errors import ResultsError


@dataclass
class Context:
    cells: list[Cell]
    paper: Paper
    reading: Reading
    rng: np.random.Generator
    n_resamples: int

    def cell(self, where: dict[str, Any], claim: Any) -> Cell:
        hits = [c for c in self.cells if all(c.axes.get(k) == v for k, v in where.items())]
        if len(hits) != 1:
            raise ResultsError(f"claim {claim.id}: {len(hits)} cells match {where}",
                               "the results must hold exactly one cell per claimed combination")
        return hits[0]

    def metric(self, name: str) -> Metric:
        return self.paper.metrics[name]


@dataclass
class Outcome:
    parts: list[Part]
    paper: str
    detail: str = ""


Kind = Callable[[Any, Context], Outcome]


def short_name(where: dict[str, Any]) -> str:
    """A short name for a selected cell: its axis values (a variant's values, joined)."""
    def show(v: Any) -> str:
        return "/".join(str(x) for x in v.values()) if isinstance(v, dict) else str(v)
    return ",".join(show(v) for v in where.values())


# ---------------------------------------------------------------- the statistics of parts

def _valid(cell: Cell) -> np.ndarray:
    return ~np.asarray(cell.diverged, dtype=bool)


def paired(a: Cell, b: Cell) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of the seeds both cells hold and neither diverged in, in seed order."""
    common = sorted(set(a.seeds[_valid(a)].tolist()) & set(b.seeds[_valid(b)].tolist()))
    pos_a = {int(s): i for i, s in enumerate(a.seeds)}
    pos_b = {int(s): i for i, s in enumerate(b.seeds)}
    return (np.array([pos_a[s] for s in common], dtype=np.int64),
            np.array([pos_b[s] for s in common], dtype=np.int64))


def _censored(v: Any, size: int) -> np.ndarray:
    return np.zeros(size, dtype=bool) if v.censored is None else np.asarray(v.censored, bool)


def _diverged_note(*cells: Cell) -> str:
    k = sum(int(np.asarray(c.diverged).sum()) for c in cells)
    return f"{k} diverged experiment(s) left out" if k else ""


def _join(*notes: str) -> str:
    return "; ".join(n for n in notes if n)


def mean_part(ctx: Context, cell: Cell, metric: ExperimentMetric, band: Band,
              name: str) -> Part:
    """Mean over the cell's experiments of a per-experiment metric (BCa CI)."""
    v = metric.values(cell, ctx.reading)
    ok = _valid(cell)
    x, cens = v.values[ok], _censored(v, v.values.size)[ok]
    defined = np.isfinite(x)
    share = float(defined.mean()) if x.size else 0.0
    note = _join(_diverged_note(cell), f"{int(cens[defined].sum())} of {int(defined.sum())} "
                 "values censored (counted at their bound)" if cens[defined].any() else "")
    if defined.sum() < 2:
        return Part(name, math.nan, math.nan, math.nan, band, int(defined.sum()), share,
                    "experiments", _join(note, "fewer than 2 defined values"))
    iv = stats.bootstrap_ci(x[defined], ctx.rng, n_resamples=ctx.n_resamples)
    return Part(name, iv.estimate, iv.low, iv.high, band, int(defined.sum()), share,
                "experiments", note)


def curve_part(ctx: Context, cell: Cell, metric: CurveMetric, band: Band, name: str) -> Part:
    """A statistic of the cell's mean curve (percentile CI over resampled experiments)."""
    ok = _valid(cell)
    rows = metric.rows(cell, ctx.reading)[ok]
    if rows.shape[0] < 2:
        return Part(name, math.nan, math.nan, math.nan, band, rows.shape[0], 0.0,
                    note="fewer than 2 experiments")
    iv = stats.curve_statistic_ci(rows, metric.statistic(cell, ctx.reading), ctx.rng,
                                  n_resamples=ctx.n_resamples)
    return Part(name, iv.estimate, iv.low, iv.high, band, rows.shape[0], iv.defined_share,
                note=_diverged_note(cell))


def single_part(ctx: Context, cell: Cell, metric: Metric, band: Band, name: str) -> Part:
    if isinstance(metric, CurveMetric):
        return curve_part(ctx, cell, metric, band, name)
    return mean_part(ctx, cell, metric, band, name)


def difference_part(ctx: Context, a: Cell, b: Cell, metric: Metric, band: Band, name: str,
                    scale_b: float = 1.0) -> Part:
    """metric(a) − scale_b · metric(b) over the experiments the cells share (paired)."""
    ia, ib = paired(a, b)
    note = _diverged_note(a, b)
    if isinstance(metric, CurveMetric):
        ra, rb = metric.rows(a, ctx.reading)[ia], metric.rows(b, ctx.reading)[ib]
        if ra.shape[0] < 2:
            return Part(name, math.nan, math.nan, math.nan, band, ra.shape[0], 0.0,
                        note=_join(note, "fewer than 2 paired experiments"))
        fa, fb = metric.statistic(a, ctx.reading), metric.statistic(b, ctx.reading)
        T = ra.shape[1]

        def diff(c: np.ndarray) -> float:
            x, y = fa(c[:T]), fb(c[T:])
            if math.isinf(x) and math.isinf(y):
                return math.nan  # both censored: their order is unknown
            return x - scale_b * y

        iv = stats.curve_statistic_ci(np.concatenate([ra, rb], axis=1), diff, ctx.rng,
                                      n_resamples=ctx.n_resamples)
        return Part(name, iv.estimate, iv.low, iv.high, band, ra.shape[0], iv.defined_share,
                    note=note)
    va, vb = metric.values(a, ctx.reading), metric.values(b, ctx.reading)
    xa, xb = va.values[ia], vb.values[ib]
    ca, cb = _censored(va, va.values.size)[ia], _censored(vb, vb.values.size)[ib]
    both = ca & cb
    keep = np.isfinite(xa) & np.isfinite(xb) & ~both
    share = float(keep.mean()) if keep.size else 0.0
    if both.any():
        note = _join(note, f"{int(both.sum())} of {keep.size} pairs censored in both cells "
                           "(order unknown: undefined)")
    if (ca | cb)[keep].any():
        note = _join(note, f"{int((ca | cb)[keep].sum())} pairs with one value censored "
                           "(counted at its bound)")
    if keep.sum() < 2:
        return Part(name, math.nan, math.nan, math.nan, band, int(keep.sum()), share, "pairs",
                    _join(note, "fewer than 2 defined pairs"))
    iv = stats.paired_difference_ci(xa[keep], scale_b * xb[keep], ctx.rng,
                                    n_resamples=ctx.n_resamples)
    return Part(name, iv.estimate, iv.low, iv.high, band, int(keep.sum()), share, "pairs",
                note)


def std_difference_part(ctx: Context, a: Cell, b: Cell, metric: ExperimentMetric, band: Band,
                        name: str) -> Part:
    """sd(metric(a)) − sd(metric(b)) over the paired experiments (BCa, pairs resampled)."""
    ia, ib = paired(a, b)
    xa = metric.values(a, ctx.reading).values[ia]
    xb = metric.values(b, ctx.reading).values[ib]
    keep = np.isfinite(xa) & np.isfinite(xb)
    share = float(keep.mean()) if keep.size else 0.0
    if keep.sum() < 3:
        return Part(name, math.nan, math.nan, math.nan, band, int(keep.sum()), share, "pairs",
                    "fewer than 3 defined pairs")
    iv = stats.std_difference_ci(xa[keep], xb[keep], ctx.rng, paired=True,
                                 n_resamples=ctx.n_resamples)
    return Part(name, iv.estimate, iv.low, iv.high, band, int(keep.sum()), share, "pairs",
                _diverged_note(a, b))


def fmt(x: Any, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n.a."
    if isinstance(x, float) and math.isinf(x):
        return "never" if x > 0 else "−∞"
    return f"{x:.4g} {unit}".strip()


# ---------------------------------------------------------------- core kinds

def within(claim: Any, ctx: Context) -> Outcome:
    cell = ctx.cell(claim.cells[0], claim)
    band = tolerance_band(float(claim.paper), float(claim.tolerance))
    part = single_part(ctx, cell, ctx.metric(claim.metric), band, short_name(claim.cells[0]))
    return Outcome([part], paper=fmt(float(claim.paper), claim.unit))


def _pair(claim: Any, ctx: Context, band: Band, word: str) -> Outcome:
    a, b = (ctx.cell(w, claim) for w in claim.cells[:2])
    na, nb = short_name(claim.cells[0]), short_name(claim.cells[1])
    part = difference_part(ctx, a, b, ctx.metric(claim.metric), band, f"{na}−{nb}")
    return Outcome([part], paper=f"{na} {word} {nb}")


def less(claim: Any, ctx: Context) -> Outcome:
    return _pair(claim, ctx, BELOW_ZERO, "<")


def greater(claim: Any, ctx: Context) -> Outcome:
    return _pair(claim, ctx, ABOVE_ZERO, ">")


def order(claim: Any, ctx: Context) -> Outcome:
    chosen = [ctx.cell(w, claim) for w in claim.cells]
    metric = ctx.metric(claim.metric)
    parts = []
    for (wa, a), (wb, b) in zip(zip(claim.cells, chosen), zip(claim.cells[1:], chosen[1:])):
        parts.append(difference_part(ctx, b, a, metric, ABOVE_ZERO,
                                     f"{short_name(wb)}−{short_name(wa)}"))
    return Outcome(parts, paper=" < ".join(short_name(w) for w in claim.cells))


def requires(*keys: str) -> Callable[[Kind], Kind]:
    """Declare the claim keys a kind needs besides id, kind, metric, cells and reason (checked
    when the claims file is read)."""
    def mark(fn: Kind) -> Kind:
        fn.requires = keys  # type: ignore[attr-defined]
        return fn
    return mark


requires("paper", "tolerance")(within)
CORE: dict[str, Kind] = {"within": within, "less": less, "greater": greater, "order": order}
