"""matplotlib for the report's figures: the Agg backend (no display needed) and one way to lay
out and save a PNG, shared by the per-cell sections and the papers' figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["drawable", "legend", "plt", "save"]

# matplotlib's autoscaling and tick placement subtract and pad the data limits: a span near
# float64's maximum overflows there (an error, not a warning). Values beyond this bound are
# left out of a figure like the non-finite ones; the tables still show them.
PLOT_LIMIT = 1e300


def drawable(values: Any) -> np.ndarray:
    """``values`` as float64 with what a figure cannot draw (beyond :data:`PLOT_LIMIT`, inf)
    as NaN, which matplotlib leaves out."""
    a = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(a) <= PLOT_LIMIT, a, np.nan)


def save(fig: Any, path: Path, rect: tuple[float, float, float, float] | None = None) -> None:
    """Lay out (within ``rect`` of the figure, leaving room for a figure legend) and save."""
    fig.tight_layout(rect=rect)
    # tight_layout leaves a placeholder layout engine behind, and savefig draws the whole
    # figure once more before printing whenever a figure has an engine: the layout is done.
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def legend(ax: Any, **kwargs: Any) -> None:
    """``ax.legend(**kwargs)`` if anything on ``ax`` has a label (an axis with nothing to draw,
    e.g. a cell whose experiments all diverged, has none: matplotlib would warn)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)
