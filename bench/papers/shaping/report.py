"""The navigation paper's sections of a report (:mod:`reports.report` asks for them): the
heading and note of its claims (the thresholds are ours) and its figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bench.papers.shaping import figures
from bench.plan.seeding import Role, generator

HEADING = "Claims (the thresholds are ours: the paper gives no numbers)"

NOTE = ("The paper gives no numbers and no experiment: claims N1–N3 are our measurable "
        "reading of its arguments, and every threshold (tolerance) below is ours; the "
        "claims file says which choices were made before any run and which after a first "
        "one.")


def figures_of(results: Path, grid: str, cells: list[Any], seed: int | None,
               out: Path) -> list[tuple[str, str]]:
    """Paths, goal rates and R̄ of the claims' cells (those of the first stored base seed)."""
    rng = generator(cells[0].base_seed, 0, Role.STATISTICS)
    return figures.figures(results, grid, cells, rng, out)
