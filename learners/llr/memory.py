"""One row of an LLR memory, for the learners' row kernels: the memory's arrays as a record,
the query buffers, and the row's query and update."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bench import kernels
from learners.llr.query import _query_row
from learners.llr.update import _update_row


class Memory(NamedTuple):
    """One LLR's arrays (batch first) and parameters as its row kernels read them
    (:meth:`LLR.memory`); ``scratch`` holds a scratch per row (the arrays of :func:`_scratch`
    with a batch axis first), kept from one query to the next of that row (a query may reuse
    its distances or fit)."""

    XT: np.ndarray
    Y: np.ndarray
    score: np.ndarray
    trace: np.ndarray
    fill: np.ndarray
    last: np.ndarray
    IX: np.ndarray
    W: np.ndarray
    wrap: np.ndarray
    low: np.ndarray
    high: np.ndarray
    K: int
    robust: bool
    misfit: bool
    keep: float
    gain: float
    trace_decay: float
    alpha: float
    scratch: tuple


class Query(NamedTuple):
    """The results of one query per row (batch first): output ``y (B, m)``, gradient
    ``g (B, d, m)``, and for the ``cnt (B,)`` neighbours their slots ``nb``, local-fit values
    ``fit (B, K, m)`` and measures ``meas``; ``nb``/``meas`` hold ``spare`` more entries
    (``_query_row_spare``)."""

    y: np.ndarray
    g: np.ndarray
    nb: np.ndarray
    fit: np.ndarray
    meas: np.ndarray
    cnt: np.ndarray


def query_buffers(batch: int, in_dim: int, out_dim: int, neighbours: int,
                  spare: int = 0) -> Query:
    """Zeroed :class:`Query` arrays for ``batch`` rows."""
    k = max(neighbours, 1)
    return Query(np.zeros((batch, out_dim)), np.zeros((batch, in_dim, out_dim)),
                 np.zeros((batch, k + spare), dtype=np.int64), np.zeros((batch, k, out_dim)),
                 np.zeros((batch, k + spare)), np.zeros(batch, dtype=np.int64))


@kernels.inline
def row_scratch(mem, b):  # pragma: no cover - jit
    """Row b's scratch tuple of ``mem`` (views, as :func:`_scratch` lays them out)."""
    s = mem.scratch
    return (s[0][b], s[1][b], s[2][b], s[3][b], s[4][b], s[5][b], s[6][b], s[7][b], s[8][b],
            s[9][b], s[10][b], s[11][b])


@kernels.inline
def query_into(mem, b, q, out, sc):  # pragma: no cover - jit
    """Query steps 1–6 (``docs/design.md``) of row b at q into row b of ``out``; returns the
    count."""
    cnt, _status = _query_row(mem.XT[b], mem.IX[b], mem.Y[b], mem.fill[b], q, mem.W, mem.wrap,
                              mem.robust, mem.misfit, mem.K, out.y[b], out.g[b], out.nb[b],
                              out.fit[b], out.meas[b], sc)
    out.cnt[b] = cnt
    return cnt


@kernels.inline
def update_from(mem, b, err, x, y, q):  # pragma: no cover - jit
    """"Update (err, x, y)" (``docs/design.md``) of row b given its query at x (row b of ``q``)."""
    slot, n = _update_row(mem.XT[b], mem.IX[b], mem.W, mem.Y[b], mem.score[b], mem.trace[b],
                          mem.fill[b], mem.last[b], err, x, y, mem.misfit, mem.keep, mem.gain,
                          mem.trace_decay, mem.alpha, mem.low, mem.high, q.y[b], q.nb[b],
                          q.cnt[b], q.fit[b], q.meas[b])
    mem.last[b] = slot
    mem.fill[b] = n
