"""A paper's claims under an ablation: the claims checked once per value of one grid axis.

The ablation grid repeats the paper's cells under each value of ``axis`` (e.g. the ``variant``
axis of ``engel2014-ablations``); each value's cells are checked like the paper's grid.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bench import claims
from bench.errors import ResultsError
from bench.grid import _show


def claims_by_axis(paper: str, results: Path, grid: str,
                   axis: str) -> list[tuple[Any, list[claims.Verdict]]]:
    claims_file = claims.load_claims(paper)
    cells = claims.cells_for(claims_file, results, grid)
    if not any(axis in c.axes for c in cells):
        raise ResultsError(f"no cell of grid {grid} has the axis '{axis}'",
                           f"axes: {', '.join(sorted({a for c in cells for a in c.axes}))}")
    values: list[Any] = []
    for c in cells:
        if c.axes.get(axis) not in values:
            values.append(c.axes.get(axis))
    out = []
    for value in values:
        subset = [c for c in cells if c.axes.get(axis) == value]
        out.append((value, claims.evaluate(claims_file, subset)))
    return out


def _short(v: claims.Verdict) -> str:
    mark = "✓" if v.holds else "✗"
    est = v.values.get("estimate") if isinstance(v.values, dict) else None
    if isinstance(est, float):
        return f"{mark} {est:.4g}"
    return mark


def table(rows: list[tuple[Any, list[claims.Verdict]]], axis: str) -> str:
    """One row per claim, one column per axis value: ✓ holds / ✗ fails, and our estimate."""
    header = ["claim"] + [_show(value) for value, _ in rows]
    ids = [v.claim.id for v in rows[0][1]]
    body = [[cid] + [_short(verdicts[i]) for _, verdicts in rows] for i, cid in enumerate(ids)]
    widths = [max(len(r[i]) for r in [header] + body) for i in range(len(header))]

    def fmt(r: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"

    return "\n".join([f"claims by {axis}:", fmt(header),
                      "|" + "|".join("-" * (w + 2) for w in widths) + "|"] +
                     [fmt(r) for r in body])
