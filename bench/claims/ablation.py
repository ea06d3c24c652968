"""A paper's claims under an ablation: the claims checked once per value of one grid axis.

The ablation grid repeats the paper's cells under each value of ``axis`` (e.g. the ``variant``
axis of a paper's ``<paper>-ablations`` study); each value's cells are checked like the paper's
grid, under the
base seed the ablation grid was last run with, on all of its stored experiments (an ablation
usually runs fewer than the claims file asks for: the table says how many each verdict used).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from bench.claims import engine as claims
from bench.claims.kinds import fmt
from bench.errors import ResultsError
from bench.plan.grid import _show


def claims_by_axis(claims_file: claims.ClaimsFile, results: Path, grid: str,
                   axis: str) -> list[tuple[Any, list[claims.Verdict]]]:
    cells = claims_file.module.load_cells(Path(results), grid, None)
    if not any(axis in c.axes for c in cells):
        raise ResultsError(f"no cell of grid {grid} has the axis '{axis}'",
                           f"axes: {', '.join(sorted({a for c in cells for a in c.axes}))}")
    values: list[Any] = []
    for c in cells:
        if c.axes.get(axis) not in values:
            values.append(c.axes.get(axis))
    every = dataclasses.replace(claims_file, experiments=None)
    out = []
    for value in values:
        subset = [c for c in cells if c.axes.get(axis) == value]
        out.append((value, claims.evaluate(every, subset)))
    return out


def _short(v: claims.Verdict) -> str:
    est = f" {fmt(v.parts[0].estimate)}" if len(v.parts) == 1 else ""
    return f"{v.verdict}{est}"


def table(rows: list[tuple[Any, list[claims.Verdict]]], axis: str) -> str:
    """One row per claim, one column per axis value: the verdict, and our estimate."""
    header = ["claim"] + [_show(value) for value, _ in rows]
    ids = [v.claim.id for v in rows[0][1]]
    body = [[cid] + [_short(verdicts[i]) for _, verdicts in rows] for i, cid in enumerate(ids)]
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def line(r: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"

    ns = sorted({v.n for _, verdicts in rows for v in verdicts if v.parts})
    return "\n".join([f"claims by {axis} (n = {', '.join(map(str, ns))} experiments per verdict):",
                      line(header),
                      "|" + "|".join("-" * (w + 2) for w in widths) + "|"] +
                     [line(r) for r in body])
