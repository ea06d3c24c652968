"""The sensitivity section of a report: how every claim of a paper moves when one learner
parameter is changed at a time (grid ``<paper grid>-sensitivity``: a paper's study
``bench/papers/<paper>/sensitivity/grid.toml``, :mod:`bench.plan.catalog`).

Such a grid has the paper grid's axes plus a ``variant`` axis whose values each set one
parameter (``{}`` is the paper grid's own setting, the baseline). For every variant the paper's
claims are evaluated by the claims engine exactly as for the paper grid (same kinds, metrics,
reading and bootstrap), on the variant's cells and on as many experiments as every cell holds.
The section shows

- one tornado figure per claim: per parameter, the estimate and 95 % CI at the lower and at the
  higher value, the baseline's estimate and CI as a band, the paper's value as a line and the
  claim's tolerance band shaded, parameters sorted by how far they move the estimate;
- a table of the parameter changes under which each claim's verdict differs from the
  baseline's.

A finding about the paper's robustness to settings it does not give, not a search for settings
that make a claim pass: the claims' own grid keeps its parameters.
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import textwrap
from pathlib import Path
from typing import Any

from bench.claims import engine as claims
from bench.errors import ResultsError
from reports.plotting import plt, save

SUFFIX = "-sensitivity"
AXIS = "variant"


def base_grid(grid: str) -> str | None:
    """The paper grid a sensitivity grid varies (``<paper>-sensitivity`` -> ``<paper>``)."""
    return grid[:-len(SUFFIX)] if grid.endswith(SUFFIX) and len(grid) > len(SUFFIX) else None


@dataclasses.dataclass
class Change:
    """One variant: the parameter it sets, its value and the spec's (baseline) value."""

    label: str                     # e.g. "learner.actor_size=1000"; "baseline" for {}
    parameter: str | None
    value: Any
    baseline: Any
    verdicts: dict[str, claims.Verdict]

    @property
    def side(self) -> str:
        """"lower" or "higher" than the baseline value (a switched-off guard is higher)."""
        try:
            return "lower" if float(self.value) < float(self.baseline) else "higher"
        except (TypeError, ValueError):
            return "higher"


@dataclasses.dataclass
class Analysis:
    paper: str
    grid: str
    seed: int | None
    experiments: int
    baseline: Change
    changes: list[Change]          # every variant but the baseline, in the grid's order
    claims: list[claims.Claim]


def _variant_key(cell: Any) -> str:
    return json.dumps(cell.axes.get(AXIS, {}), sort_keys=True)


def analyse(paper: str, results: Path, grid: str) -> Analysis:
    """Evaluate ``paper``'s claims on every variant of the sensitivity grid ``grid``."""
    cf = claims.load_claims(paper)
    seed = claims.stored_seeds(cf, results, grid)[0]
    cells = cf.module.load_cells(Path(results), grid, seed)
    if not cells:
        raise ResultsError(f"no cells of grid {grid} under {results}", f"run rewardlab run {grid}")
    if any(AXIS not in c.axes for c in cells):
        raise ResultsError(f"grid {grid} has no '{AXIS}' axis: it is not a sensitivity grid",
                           f"give its variants as a '{AXIS}' axis")
    groups: dict[str, list[Any]] = {}
    for c in cells:
        groups.setdefault(_variant_key(c), []).append(
            dataclasses.replace(c, axes={k: v for k, v in c.axes.items() if k != AXIS}))
    if "{}" not in groups:
        raise ResultsError(f"grid {grid} has no baseline variant {{}}",
                           "add {} to its variant axis (the paper grid's own parameters)")
    n = min(int(c.seeds.size) for c in cells)
    # Every variant on the same experiments (the first n seeds), whatever the claims file's
    # own budget: the comparison is between variants, at the sensitivity grid's size.
    local = dataclasses.replace(cf, experiments=n)
    base_doc = groups["{}"][0].document

    def change(key: str) -> Change:
        setting = json.loads(key)
        verdicts = {v.claim.id: v for v in claims.evaluate(local, groups[key], seed)}
        if not setting:
            return Change("baseline", None, None, None, verdicts)
        if len(setting) != 1:
            raise ResultsError(f"variant {key} of grid {grid} sets {len(setting)} parameters",
                               "a sensitivity variant changes one parameter at a time")
        (param, value), = setting.items()
        section, _, name = param.partition(".")
        base = base_doc.get(section, {}).get("config", {}).get(name)
        return Change(f"{param}={value}", param, value, base, verdicts)

    order = list(groups)
    return Analysis(paper=cf.paper, grid=grid, seed=seed, experiments=n,
                    baseline=change("{}"),
                    changes=[change(k) for k in order if k != "{}"],
                    claims=list(cf.claims))


# ---------------------------------------------------------------- figures

def _parameters(a: Analysis) -> dict[str, list[Change]]:
    out: dict[str, list[Change]] = {}
    for ch in a.changes:
        out.setdefault(ch.parameter, []).append(ch)
    return out


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def tornado(a: Analysis, claim: claims.Claim, path: Path) -> str:
    """One claim: per parameter its estimates at the lower and higher value (95 % CI bars),
    sorted by the larger shift from the baseline; the baseline's CI as a grey band, the paper's
    value as a dashed line, the claim's band shaded green. Returns the caption."""
    base = a.baseline.verdicts[claim.id]
    nparts = max(1, len(base.parts))
    params = _parameters(a)

    def shift(p: str, i: int) -> float:
        b = base.parts[i].estimate if i < len(base.parts) else float("nan")
        d = [abs(ch.verdicts[claim.id].parts[i].estimate - b) for ch in params[p]
             if i < len(ch.verdicts[claim.id].parts)
             and _finite(ch.verdicts[claim.id].parts[i].estimate) and _finite(b)]
        return max(d, default=-1.0)

    fig, axes = plt.subplots(1, nparts, figsize=(max(7.5, 5.6 * nparts),
                                                 0.42 * len(params) + 2.6), squeeze=False)
    for i, ax in enumerate(axes[0]):
        names = sorted(params, key=lambda p: shift(p, i))  # largest shift at the top
        if i < len(base.parts):
            bp = base.parts[i]
            if _finite(bp.low) and _finite(bp.high):
                ax.axvspan(bp.low, bp.high, color="0.85", zorder=0, label="baseline 95 % CI")
            if _finite(bp.estimate):
                ax.axvline(bp.estimate, color="0.45", lw=1, label="baseline estimate")
            band = bp.band
            lo = band.low if _finite(band.low) else None
            hi = band.high if _finite(band.high) else None
            if lo is not None or hi is not None:
                ax.axvspan(lo if lo is not None else -1e12, hi if hi is not None else 1e12,
                           color="tab:green", alpha=0.12, zorder=0, label="claim's band")
        for row, p in enumerate(names):
            for ch in params[p]:
                parts = ch.verdicts[claim.id].parts
                if i >= len(parts):
                    continue
                part = parts[i]
                if not _finite(part.estimate):
                    continue
                dy = -0.15 if ch.side == "lower" else 0.15
                colour = "tab:blue" if ch.side == "lower" else "tab:red"
                err = [[max(part.estimate - part.low, 0) if _finite(part.low) else 0],
                       [max(part.high - part.estimate, 0) if _finite(part.high) else 0]]
                ax.errorbar(part.estimate, row + dy, xerr=err, fmt="o", color=colour, ms=4,
                            capsize=2, lw=1)
                ax.annotate(f"{ch.value:g}" if isinstance(ch.value, (int, float)) else
                            str(ch.value), (part.estimate, row + dy), fontsize=6,
                            xytext=(3, 2), textcoords="offset points", color=colour)
        paper_value = _paper_value(claim)
        if paper_value is not None and nparts == 1:
            ax.axvline(paper_value, color="k", ls="--", lw=1, label=f"paper {paper_value:g}")
        ax.set_yticks(range(len(names)))
        ax.set_ylim(-0.6, len(names) - 0.4)
        ax.set_yticklabels([p.split(".")[-1] for p in names], fontsize=8)
        title = base.parts[i].name if i < len(base.parts) and nparts > 1 else claim.id
        if i < len(base.parts) and _finite(base.parts[i].estimate):
            title += f" (baseline {base.parts[i].estimate:.3g}, {base.label})"
        ax.set_title(title, fontsize=9)
        unit = claim.unit or ""
        ax.set_xlabel(f"estimate{f' ({unit})' if unit else ''}; blue: lower value, red: higher",
                      fontsize=8)
        if i < len(base.parts) and _finite(base.parts[i].low):
            ests = [ch.verdicts[claim.id].parts[i] for ch in a.changes
                    if i < len(ch.verdicts[claim.id].parts)]
            xs = [v for p in ests + [base.parts[i]] for v in (p.low, p.high, p.estimate)
                  if _finite(v)]
            if paper_value is not None and nparts == 1:
                xs.append(paper_value)
            if xs:
                pad = 0.05 * (max(xs) - min(xs) or 1.0)
                ax.set_xlim(min(xs) - pad, max(xs) + pad)
    legend: dict[str, Any] = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    if legend:
        fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=len(legend),
                   fontsize=7, frameon=False)
    fig.suptitle(textwrap.fill(f"{claim.id}: {claim.statement}", 110), fontsize=9)
    save(fig, path, rect=(0, 0.35 / fig.get_figheight(), 1, 1))
    return (f"Sensitivity of {claim.id} ({claim.source}) to each learner parameter of grid "
            f"{a.grid}, one at a time, {a.experiments} experiments per cell (base seed "
            f"{a.seed}): per parameter the estimate and 95 % CI at the lower value (blue) and at "
            f"the higher value (red); grey: the baseline's (spec parameters) 95 % CI; green: the "
            "claim's band (reproduces when a CI lies inside it)"
            + ("; dashed: the paper's value" if _paper_value(claim) is not None and nparts == 1
               else "") + ". Parameters are sorted by their larger shift of the estimate.")


def _paper_value(claim: claims.Claim) -> float | None:
    try:
        v = float(claim.paper)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def figures(a: Analysis, out: Path) -> list[tuple[str, str]]:
    figs = []
    for claim in a.claims:
        name = f"sensitivity_{claim.id}.png"
        figs.append((name, tornado(a, claim, out / name)))
    return figs


# ---------------------------------------------------------------- tables

def verdict_changes(a: Analysis) -> list[tuple[str, ...]]:
    """Per claim: the baseline verdict (estimate, CI) and every parameter change under which
    the verdict is different (with its estimate)."""
    rows = [("claim", "baseline verdict", "baseline estimate [95 % CI]",
             "changes that move the verdict (new verdict: estimate)", "changes tried")]
    for claim in a.claims:
        b = a.baseline.verdicts[claim.id]
        moved = [f"{ch.label} -> {ch.verdicts[claim.id].label}: "
                 f"{ch.verdicts[claim.id].ours}"
                 for ch in a.changes if ch.verdicts[claim.id].verdict != b.verdict]
        rows.append((claim.id, b.label, b.error or f"{b.ours} {b.ci}", "; ".join(moved) or "none",
                     str(len(a.changes))))
    return rows


def estimates(a: Analysis) -> list[tuple[str, ...]]:
    """Every variant's estimate of every claim (the numbers behind the tornado figures)."""
    rows = [("change", *[c.id for c in a.claims])]
    for ch in [a.baseline, *a.changes]:
        rows.append((ch.label, *[f"{ch.verdicts[c.id].ours} ({ch.verdicts[c.id].label})"
                                 for c in a.claims]))
    return rows


def section(a: Analysis, figs: list[tuple[str, str]]) -> tuple[str, str, str]:
    """(heading, markdown, html) of the section; the figures are embedded by the report."""
    heading = "Sensitivity of the claims to the learner's parameters"
    intro = (f"Paper `{a.paper}`'s claims evaluated on every variant of grid `{a.grid}` (one "
             f"parameter at a time, {len(a.changes)} changes, {a.experiments} experiments per "
             f"cell, base seed {a.seed}) by the same claims engine as the paper grid. This is a "
             "finding about the claims' robustness to settings the paper does not give, not a "
             "search for settings that make them pass; the claims' own grid keeps the spec's "
             "parameters.")
    changes, table = verdict_changes(a), estimates(a)
    md = "\n".join([intro, "", "Verdict changes:", "", claims._md_table(changes), "",
                    "Estimates per change:", "", claims._md_table(table)])
    e = html.escape

    def html_table(rows: list[tuple[str, ...]]) -> str:
        head = "".join(f"<th>{e(c)}</th>" for c in rows[0])
        body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>"
                       for r in rows[1:])
        return f"<table><tr>{head}</tr>{body}</table>"

    return heading, md, (f"<p>{e(intro)}</p><h3>Verdict changes</h3>{html_table(changes)}"
                         f"<h3>Estimates per change</h3>{html_table(table)}")
