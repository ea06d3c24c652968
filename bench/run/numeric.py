"""NumPy's numeric warnings (overflow, invalid value, divide by zero, mean of an empty slice)
shown as one line per cell instead of a multi-line warning from every call site: counted where
they happen, by their message, and told once at the end.

Two users: a job's plugins during ``run`` (:func:`counted`, in the worker; the parent prints a
line per cell) and the readers of stored results (``report``, ``claims``: :func:`by_subject`
with :func:`about` naming the cell or claim being summarised). Warnings of other kinds pass
through unchanged.

Only what is shown changes: the floating-point operations and their results are the same (the
non-finite values they produce are what the runner stores as diverged trials, and what the
readers show as gaps or "n.a.")."""

from __future__ import annotations

import contextlib
import contextvars
import warnings
from collections import Counter
from collections.abc import Callable, Iterator

# What the warnings of a reader belong to ("cell <label>", "claim <id>"; "" outside any).
_subject: contextvars.ContextVar[str] = contextvars.ContextVar("numeric_subject", default="")


@contextlib.contextmanager
def _diverted(count: Callable[[str], None]) -> Iterator[None]:
    with warnings.catch_warnings():   # restores the filters and showwarning on the way out
        warnings.simplefilter("always", RuntimeWarning)
        show = warnings.showwarning

        def divert(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
            if issubclass(category, RuntimeWarning):
                count(str(message))
            else:
                show(message, category, filename, lineno, file, line)

        warnings.showwarning = divert
        yield


@contextlib.contextmanager
def counted(into: Counter) -> Iterator[None]:
    """Within the block, every ``RuntimeWarning`` is counted in ``into`` by its message (the
    same warning repeats once per step: counted, not kept, so a long job holds no list of
    them); other warnings are shown as usual."""
    def count(message: str) -> None:
        into[message] += 1

    with _diverted(count):
        yield


@contextlib.contextmanager
def by_subject(into: dict[str, Counter]) -> Iterator[None]:
    """As :func:`counted`, into ``into[subject]``: the subject named by the innermost
    :func:`about` around the code that warned ("" outside any)."""
    def count(message: str) -> None:
        into.setdefault(_subject.get(), Counter())[message] += 1

    with _diverted(count):
        yield


@contextlib.contextmanager
def about(subject: str) -> Iterator[None]:
    """Warnings within the block belong to ``subject`` (e.g. ``"cell reward.name=sqrt"``)."""
    token = _subject.set(subject)
    try:
        yield
    finally:
        _subject.reset(token)


def summary(counts: Counter) -> str:
    """``overflow encountered in multiply (40 times), ...``, the most frequent first."""
    return ", ".join(f"{message} ({n} time{'s' if n != 1 else ''})"
                     for message, n in counts.most_common())


def _cause(counts: Counter) -> str:
    """What the messages say happened to the stored values, in a reader's words."""
    text = " ".join(counts).lower()
    causes = []
    if "overflow" in text:
        causes.append("the stored values overflow float64 in sums, squares or quotients")
    if "empty slice" in text or "degrees of freedom" in text:
        causes.append("no experiment is left once the diverged ones are set aside")
    return "; ".join(causes) or "some of its values are not finite"


def _shown(subject: str) -> str:
    if subject.startswith("claim "):
        return "its estimate and interval are computed from them (inf or nan where they overflow)"
    return "its figures leave out what is not finite and its tables show it as inf, nan or n.a."


def reader_lines(counts: dict[str, Counter]) -> list[str]:
    """One warning line per subject of :func:`by_subject`'s counts, in the order first met."""
    return [f"rewardlab: warning: {subject or 'the results'}: numeric warnings while "
            f"summarising it ({summary(c)}): {_cause(c)}; {_shown(subject)}"
            for subject, c in counts.items() if c]
