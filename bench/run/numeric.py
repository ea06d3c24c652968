"""Numeric warnings of a job's plugins (NumPy's overflow, invalid value, divide by zero),
counted where the job runs and shown by the parent as one line per cell instead of a
multi-line warning from every worker. Warnings of other kinds pass through unchanged.

Only what is shown changes: the floating-point operations and their results are the same (the
non-finite values they produce are what the runner stores as diverged trials)."""

from __future__ import annotations

import contextlib
import warnings
from collections import Counter
from collections.abc import Iterator


@contextlib.contextmanager
def counted(into: Counter) -> Iterator[None]:
    """Within the block, every ``RuntimeWarning`` is counted in ``into`` by its message (the
    same warning repeats once per step: counted, not kept, so a long job holds no list of
    them); other warnings are shown as usual."""
    with warnings.catch_warnings():   # restores the filters and showwarning on the way out
        warnings.simplefilter("always", RuntimeWarning)
        show = warnings.showwarning

        def count(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
            if issubclass(category, RuntimeWarning):
                into[str(message)] += 1
            else:
                show(message, category, filename, lineno, file, line)

        warnings.showwarning = count
        yield


def summary(counts: Counter) -> str:
    """``overflow encountered in multiply (40 times), ...``, the most frequent first."""
    return ", ".join(f"{message} ({n} time{'s' if n != 1 else ''})"
                     for message, n in counts.most_common())
