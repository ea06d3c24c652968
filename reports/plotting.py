"""matplotlib for the report's figures: the Agg backend (no display needed) and one way to lay
out and save a PNG, shared by the per-cell sections and the papers' figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plt", "save"]


def save(fig: Any, path: Path, rect: tuple[float, float, float, float] | None = None) -> None:
    """Lay out (within ``rect`` of the figure, leaving room for a figure legend) and save."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    plt.close(fig)
