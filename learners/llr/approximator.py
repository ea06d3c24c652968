"""The LLR's Python interface: its parameters (:class:`LLRSpec`), the batched memories
(:class:`LLR`) and their query results."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from learners.llr.index import (
    _GRID_U,
    _GRID_V,
    _IX_BUILD,
    _IX_OFF,
    _MAX_RING,
    index_size,
    indexable,
)
from learners.llr.memory import Memory
from learners.llr.query import _query_batch
from learners.llr.scratch import _batch_scratch, _iscratch_size, _scratch_size
from learners.llr.update import _insert_batch, _update_batch


class LLRQueries:
    """The results of S batched queries of one LLR, stacked (S, B, ...); ``block[s]`` is the
    :class:`LLRQuery` of point s (its arrays are views). ``LLR.query_many`` fills a block in
    one pass over the rows."""

    def __init__(self, size: int, batch: int, in_dim: int, out_dim: int,
                 neighbours: int) -> None:
        k = max(neighbours, 1)
        S, B = size, batch
        self.points = np.zeros((S, B, in_dim))
        self.output = np.zeros((S, B, out_dim))
        self.gradient = np.zeros((S, B, in_dim, out_dim))
        self.neighbours = np.zeros((S, B, k), dtype=np.int64)
        self.count = np.zeros((S, B), dtype=np.int64)
        self.fitted = np.zeros((S, B, k, out_dim))
        self.measure = np.zeros((S, B, k))
        self.status = np.zeros((S, B), dtype=np.int64)
        self.items = [LLRQuery(batch, in_dim, out_dim, neighbours, _block=(self, s))
                      for s in range(S)]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, s: int) -> LLRQuery:
        return self.items[s]


class LLRQuery:
    """The result of a batched query; reusable as an output buffer (``LLR.query(q, out=...)``).

    ``output (B, m)``; ``gradient (B, d, m)`` (∂ŷ_o/∂x_j at the query); for the
    ``count[b]`` neighbours of row b: ``neighbours (B, K)`` slots (nearest first), ``fitted
    (B, K, m)`` local-fit values, ``measure (B, K)`` redundancy measures; ``status (B,)`` one of
    EMPTY, UNDERDETERMINED, FALLBACK, FIT; ``points (B, d)`` the query points. Entries beyond
    ``count[b]`` are undefined.
    """

    _FIELDS = ("points", "output", "gradient", "neighbours", "count", "fitted", "measure",
               "status")

    def __init__(self, batch: int, in_dim: int, out_dim: int, neighbours: int,
                 _block: tuple[LLRQueries, int] | None = None) -> None:
        if _block is None:
            _block = (LLRQueries(1, batch, in_dim, out_dim, neighbours), 0)
            # Be the block's item, so that a query into this buffer marks it (owner and
            # version) and a later update at the same points can reuse it.
            _block[0].items[0] = self
        self.block, self.index = _block
        for name in self._FIELDS:
            setattr(self, name, getattr(self.block, name)[self.index])
        self.owner: LLR | None = None
        self.version = -1


@dataclass(frozen=True)
class LLRSpec:
    """The fixed parameters of one approximator (a row of the table in ``docs/design.md``,
    "Parameters")."""

    in_dim: int
    out_dim: int
    capacity: int
    """N, the memory size."""
    neighbours: int
    """K, the neighbourhood size."""
    weights: tuple[float, ...]
    """W, the distance weights (one per input)."""
    wrap: tuple[bool, ...] = ()
    """Which inputs are angles (wrapped differences, centred fit); default none."""
    robust: bool = False
    """The robust fallback of query step 5."""
    score: Literal["distance", "misfit"] = "distance"
    """Redundancy measure: neighbour distance (actor, critic) or squared misfit (model)."""
    low: tuple[float, ...] = ()
    """Output lower bounds for update step 4; default −inf."""
    high: tuple[float, ...] = ()
    """Output upper bounds for update step 4; default +inf."""
    alpha: float = 0.0
    """Learning rate α of update step 4."""
    trace_decay: float = 0.0
    """γλ, the trace decay of update step 1."""
    score_decay: float = 0.95
    """c in m_i ← c m_i + (1 − c) s_i (insert step 2)."""

    def __post_init__(self) -> None:
        if self.in_dim < 1 or self.out_dim < 1:
            raise ValueError("LLR needs in_dim >= 1 and out_dim >= 1")
        if self.capacity < 1 or self.neighbours < 1:
            raise ValueError("LLR needs capacity >= 1 and neighbours >= 1")
        if len(self.weights) != self.in_dim:
            raise ValueError(f"LLR weights has {len(self.weights)} entries for {self.in_dim} "
                             "inputs")
        if self.wrap and len(self.wrap) != self.in_dim:
            raise ValueError(f"LLR wrap has {len(self.wrap)} entries for {self.in_dim} inputs")
        for name in ("low", "high"):
            if getattr(self, name) and len(getattr(self, name)) != self.out_dim:
                raise ValueError(f"LLR {name} has {len(getattr(self, name))} entries for "
                                 f"{self.out_dim} outputs")
        if self.score not in ("distance", "misfit"):
            raise ValueError(f"LLR score must be 'distance' or 'misfit', got {self.score!r}")


class LLR:
    """B local-linear-regression memories of one shape, stepped together (see module doc)."""

    def __init__(self, spec: LLRSpec, batch: int) -> None:
        self.spec = spec
        self.batch = batch
        B, N, d, m, K = batch, spec.capacity, spec.in_dim, spec.out_dim, spec.neighbours
        self.XT = np.zeros((B, d, N))
        """The inputs column by column (the kernels' layout)."""
        self.X = self.XT.transpose(0, 2, 1)
        """The inputs (B, N, d): a view of ``XT``."""
        self.Y = np.zeros((B, N, m))
        self.score = np.zeros((B, N))
        self.trace = np.zeros((B, N))
        self.fill = np.zeros(B, dtype=np.int64)
        self.last = np.full(B, -1, dtype=np.int64)
        self._W = np.ascontiguousarray(spec.weights, dtype=np.float64)
        self._wrap = np.array(spec.wrap or (False,) * d, dtype=np.bool_)
        self._indexed = indexable(N, d, tuple(self._wrap), spec.weights)
        self.IX = np.zeros((B, index_size(N, d, tuple(self._wrap), spec.weights)),
                           dtype=np.int64)
        """Each row's spatial index (:mod:`learners.llr.index`): a cache of X, built at the first
        query and kept up to date by every insertion; ``reindex`` after writing X directly."""
        self.IX[:, 0] = _IX_BUILD if self._indexed else _IX_OFF
        self.IX[:, 1:4] = (_GRID_U, _GRID_V, _MAX_RING)
        self._low = np.array(spec.low or (-np.inf,) * m, dtype=np.float64)
        self._high = np.array(spec.high or (np.inf,) * m, dtype=np.float64)
        self._robust = bool(spec.robust)
        self._misfit = spec.score == "misfit"
        self._keep = float(spec.score_decay)
        self._gain = 1.0 - float(spec.score_decay)
        # Scratch shared by the rows of one call (each row overwrites what it reads).
        self._work = np.zeros(_scratch_size(N, K, d, m))
        self._iwork = np.zeros(_iscratch_size(N), dtype=np.int64)
        self._all = np.ones(B, dtype=np.bool_)
        self._own_query = LLRQuery(B, d, m, K)
        self.version = 0
        """Bumped on every change of the memory; a query remembers the version it saw."""
        self._memory: Memory | None = None

    # -- queries --------------------------------------------------------------------------

    def query(self, points: np.ndarray, out: LLRQuery | None = None) -> LLRQuery:
        """Query every row b at ``points[b]`` (B, d) (query steps 1–6 of ``docs/design.md``)."""
        if out is None or len(out.block) != 1:
            out = LLRQuery(self.batch, self.spec.in_dim, self.spec.out_dim,
                           self.spec.neighbours)
        return self.query_many([points], out.block)[0]

    def query_many(self, points: list[np.ndarray], out: LLRQueries | None = None
                   ) -> LLRQueries:
        """Query every row at each of the S point sets ``points[s]`` (B, d), in one pass over
        the rows (row b's memory is read once for all S); the same results as S ``query``
        calls."""
        if out is None or len(out) != len(points):
            out = LLRQueries(len(points), self.batch, self.spec.in_dim, self.spec.out_dim,
                             self.spec.neighbours)
        for s, p in enumerate(points):
            np.copyto(out.points[s], p)
        _query_batch(self.XT, self.IX, self.Y, self.fill, out.points, self._W, self._wrap,
                     self._robust, self._misfit, self.spec.neighbours, out.output, out.gradient,
                     out.neighbours, out.count, out.fitted, out.measure, out.status,
                     self._work, self._iwork)
        for item in out.items:
            item.owner = self
            item.version = self.version
        return out

    def _query_at(self, x: np.ndarray, query: LLRQuery | None) -> LLRQuery:
        """``query`` if it is the query at x on the current memory, else a fresh one."""
        if (query is not None and query.owner is self and query.version == self.version
                and np.array_equal(query.points, x, equal_nan=True)):
            return query
        return self.query(x, out=self._own_query)

    # -- learning -------------------------------------------------------------------------

    def _active(self, active: np.ndarray | None) -> np.ndarray:
        if active is None:
            return self._all
        return np.ascontiguousarray(active, dtype=np.bool_)

    def insert(self, x: np.ndarray, y: np.ndarray, active: np.ndarray | None = None,
               query: LLRQuery | None = None) -> np.ndarray:
        """Insert (x[b], y[b]) into every active row (insert steps 1–5 of ``docs/design.md``);
        returns the slots (−1 for inactive rows)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        q = self._query_at(x, query)
        slots = np.empty(self.batch, dtype=np.int64)
        _insert_batch(self.XT, self.IX, self._W, self.Y, self.score, self.trace, self.fill,
                      self.last, x, y, self._active(active), self._misfit, self._keep,
                      self._gain, q.output, q.neighbours, q.count, q.fitted, q.measure, slots)
        self.version += 1
        return slots

    def update(self, err: np.ndarray, x: np.ndarray, y: np.ndarray,
               active: np.ndarray | None = None, query: LLRQuery | None = None) -> np.ndarray:
        """Update steps 1–4 (``docs/design.md``) with error ``err (B, m)`` at x (B, d),
        inserting y (B, m); returns the inserted slots (−1 for inactive rows)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        y = np.ascontiguousarray(y, dtype=np.float64)
        err = np.ascontiguousarray(err, dtype=np.float64)
        q = self._query_at(x, query)
        slots = np.empty(self.batch, dtype=np.int64)
        _update_batch(self.XT, self.IX, self._W, self.Y, self.score, self.trace, self.fill,
                      self.last, err, x, y, self._active(active), self._misfit, self._keep,
                      self._gain, float(self.spec.trace_decay), float(self.spec.alpha), self._low,
                      self._high, q.output, q.neighbours, q.count, q.fitted, q.measure, slots)
        self.version += 1
        return slots

    def reset_traces(self, active: np.ndarray | None = None) -> None:
        """Zero the eligibility traces (start of a trial) of the active rows."""
        if active is None:
            self.trace[:] = 0.0
        else:
            self.trace[np.asarray(active, dtype=bool)] = 0.0
        self.version += 1

    def reset(self, active: np.ndarray | None = None) -> None:
        """Empty the memories of the active rows (all by default)."""
        rows = slice(None) if active is None else np.asarray(active, dtype=bool)
        for a in (self.XT, self.Y, self.score, self.trace):
            a[rows] = 0.0
        self.fill[rows] = 0
        self.last[rows] = -1
        self.reindex(active)

    def memory(self) -> Memory:
        """This LLR's arrays as its row kernels read them, with a scratch per row (made at
        the first call, then the same)."""
        if self._memory is None:
            B, s = self.batch, self.spec
            N, K, d, m = s.capacity, s.neighbours, s.in_dim, s.out_dim
            self._memory = Memory(
                self.XT, self.Y, self.score, self.trace, self.fill, self.last, self.IX,
                self._W, self._wrap, self._low, self._high, int(K), self._robust, self._misfit,
                self._keep, self._gain, float(s.trace_decay), float(s.alpha),
                _batch_scratch(B, N, K, d, m))
        return self._memory

    def reindex(self, active: np.ndarray | None = None) -> None:
        """Rebuild the spatial index of the active rows (all by default) at their next query:
        needed after writing ``X``/``XT`` other than through ``insert``/``update``."""
        rows = slice(None) if active is None else np.asarray(active, dtype=bool)
        self.IX[rows, 0] = _IX_BUILD if self._indexed else _IX_OFF
        self.version += 1
