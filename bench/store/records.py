"""The record of a cell as ``cell.json`` holds it (light: the logs' writers need it without the
store's readers and the runner)."""

from __future__ import annotations

from typing import Any

from bench.plan.grid import ResolvedCell


def cell_record(cell: ResolvedCell) -> dict[str, Any]:
    """Grid, key, digest, axis values and the resolved document of ``cell``."""
    return {"grid": cell.grid, "key": cell.key, "digest": cell.digest,
            "axes": {k: v for k, v in cell.axes}, "document": cell.document}
