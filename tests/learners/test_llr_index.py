"""The LLR's spatial index gives the full scan's neighbours, bit for bit (``learners.llr``).

Each check runs the same memory twice: through its index (``LLR.IX``) and with the index
switched off (state ``_IX_OFF``: every query scans all samples), and compares every output
of the query with ``assert_array_equal``. The memories are chosen to be hard for a grid:
exact distance ties, duplicates, samples on cell boundaries and on the ±π seam, velocities
beyond the grid's rows, queries far outside (−π, π] (the critic is queried at the model's
unwrapped prediction), sparse memories whose neighbours are many rings away, and a sequence
of updates that replaces samples (the index kept up to date by every insertion).
"""

from __future__ import annotations

import numpy as np
import pytest

from learners import llr as L
from learners.llr.angles import _wrap
from learners.llr.index import (
    _GRID_U,
    _GRID_V,
    _INDEX_MIN_N,
    _IX_BUILD,
    _IX_HEAD,
    _IX_OFF,
    _IX_ON,
    _cell,
    index_size,
    indexable,
)

K = 15


def _spec(N: int, K: int = K) -> L.LLRSpec:
    return L.LLRSpec(in_dim=2, out_dim=1, capacity=N, neighbours=K, weights=(1.0, 0.1),
                     wrap=(True, False), robust=True, low=(-50.0,), high=(50.0,), alpha=0.3,
                     trace_decay=0.97 * 0.65)


def _pair(N: int, X: np.ndarray, K: int = K) -> tuple[L.LLR, L.LLR]:
    """Two identical memories holding the rows of X (n, 2): indexed, and scanned."""
    rng = np.random.default_rng(len(X))
    n = len(X)
    Y = np.sin(X[:, 0]) + 0.1 * np.clip(X[:, 1], -100, 100) + rng.normal(0, 0.01, n)
    score = rng.uniform(0, 1, n)
    pair = []
    for indexed in (True, False):
        llr = L.LLR(_spec(N, K), 1)
        llr.X[0, :n] = X
        llr.Y[0, :n, 0] = Y
        llr.score[0, :n] = score
        llr.fill[0] = n
        llr.last[0] = n - 1
        if not indexed:
            llr.IX[:, 0] = _IX_OFF
        pair.append(llr)
    assert pair[0]._indexed and pair[0].IX[0, 0] == _IX_BUILD
    return pair[0], pair[1]


def _assert_same(a: L.LLRQuery, b: L.LLRQuery) -> None:
    for name in ("count", "status", "output", "gradient"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    c = int(a.count[0])
    for name in ("neighbours", "fitted", "measure"):
        np.testing.assert_array_equal(getattr(a, name)[0, :c], getattr(b, name)[0, :c],
                                      err_msg=name)


def _h() -> float:
    return 2 * np.pi / _GRID_U                      # the cell side (weights (1, 0.1))


def _memories(rng, N: int):
    h = _h()
    uniform = np.column_stack([rng.uniform(-np.pi, np.pi, N), rng.uniform(-30, 30, N)])
    yield "uniform", uniform
    # Trajectory-like: most samples near a few points (the start and the goal), duplicates.
    lumps = np.concatenate([np.tile([[np.pi, 0.0]], (N // 3, 1)),
                            np.column_stack([rng.normal(1.57, 0.01, N // 3),
                                             rng.normal(0, 0.05, N // 3)]),
                            np.column_stack([rng.uniform(-np.pi, np.pi, N - 2 * (N // 3)),
                                             rng.uniform(-5, 5, N - 2 * (N // 3))])])
    yield "lumps", lumps
    # On the cell boundaries: every φ a multiple of 2π/G_U, every ω of h/0.1 (ties galore).
    grid = np.column_stack([(rng.integers(0, _GRID_U, N) * h - np.pi),
                            rng.integers(-_GRID_V, _GRID_V, N) * (h / 0.1)])
    yield "boundaries", grid
    # Far beyond the rows (clamped into the outermost ones) and at the ±π seam.
    wide = np.column_stack([rng.choice([np.pi, -np.pi + 1e-12, 3.14159], N),
                            rng.choice([-1e6, -300.0, 0.0, 300.0, 1e6], N)])
    yield "wide", wide
    # Sparse: a few clusters far apart, so K neighbours need many rings or the full scan.
    sparse = np.column_stack([rng.choice([-2.0, 0.5, 2.9], N) + rng.normal(0, 1e-3, N),
                              rng.choice([-200.0, 0.0, 150.0], N)])
    yield "sparse", sparse


def _queries(rng, X: np.ndarray, count: int):
    h = _h()
    for i in range(count):
        kind = i % 6
        if kind == 0:
            yield X[rng.integers(len(X))].copy()                       # on a sample
        elif kind == 1:
            yield np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-40, 40)])
        elif kind == 2:                                                # unwrapped angle
            yield np.array([rng.uniform(-3 * np.pi, 3 * np.pi) + 2 * np.pi * rng.integers(-3, 4),
                            rng.uniform(-10, 10)])
        elif kind == 3:                                                # on a cell boundary
            yield np.array([rng.integers(0, _GRID_U) * h - np.pi,
                            rng.integers(-_GRID_V, _GRID_V) * h / 0.1])
        elif kind == 4:                                                # near a sample
            yield X[rng.integers(len(X))] + rng.normal(0, 0.02, 2)
        else:                                                          # far away
            yield np.array([np.pi, rng.choice([-1e7, 1e7])])


@pytest.mark.parametrize("N, n", [(2000, 2000), (2000, 700), (600, 600)])
def test_index_query_equals_the_full_scan(N, n):
    rng = np.random.default_rng(N + n)
    for kind, X in _memories(rng, n):
        a, b = _pair(N, X)
        for q in _queries(rng, X, 120):
            qa = a.query(q[None])
            qb = b.query(q[None])
            _assert_same(qa, qb)
        assert a.IX[0, 0] == _IX_ON, kind                # the index was built and used
        assert b.IX[0, 0] == _IX_OFF


def test_index_follows_updates_and_replacements():
    """A critic's updates near a wandering point (neighbours replaced, slots reused): the
    indexed memory stays equal to the scanned one, sample for sample and query for query."""
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, 1500), rng.uniform(-8, 8, 1500)])
    a, b = _pair(2000, X)
    x = np.array([0.0, 0.0])
    for step in range(1200):                                # fills, then replaces
        x = np.array([_wrap(x[0] + rng.normal(0, 0.2)), np.clip(x[1] + rng.normal(0, 1), -9, 9)])
        err = np.array([[rng.normal()]])
        y = np.array([[rng.normal()]])
        sa = a.update(err, x[None], y)
        sb = b.update(err, x[None], y)
        np.testing.assert_array_equal(sa, sb)
        if step % 7 == 0:
            q = x + rng.normal(0, 0.05, 2)
            _assert_same(a.query(q[None]), b.query(q[None]))
    np.testing.assert_array_equal(a.XT, b.XT)
    np.testing.assert_array_equal(a.Y, b.Y)
    np.testing.assert_array_equal(a.score, b.score)
    assert a.IX[0, 0] == _IX_ON and int(a.fill[0]) == 2000


def test_index_lists_hold_every_sample_once_in_its_cell():
    rng = np.random.default_rng(9)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, 900), rng.uniform(-8, 8, 900)])
    a, _ = _pair(1000, X)
    a.query(np.zeros((1, 2)))
    for _ in range(400):
        x = np.array([[rng.uniform(-np.pi, np.pi), rng.uniform(-8, 8)]])
        a.update(np.array([[0.1]]), x, np.array([[0.0]]))
    ix, n, N = a.IX[0], int(a.fill[0]), a.spec.capacity
    C = _GRID_U * _GRID_V
    seen = []
    for c in range(C):
        i = ix[_IX_HEAD + c]
        prev = -1
        while i >= 0:
            assert ix[_IX_HEAD + C + N + i] == prev          # the back link
            assert ix[_IX_HEAD + C + 2 * N + i] == c
            assert _cell(a.XT[0, 0, i], a.XT[0, 1, i], a._W, _GRID_U, _GRID_V) == c
            seen.append(int(i))
            prev, i = i, ix[_IX_HEAD + C + i]
    assert sorted(seen) == list(range(n))


def test_a_non_finite_sample_switches_the_index_off_and_the_results_stay_the_scan():
    rng = np.random.default_rng(11)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, 800), rng.uniform(-8, 8, 800)])
    a, b = _pair(1000, X)
    q = np.array([[0.3, 1.0]])
    _assert_same(a.query(q), b.query(q))
    assert a.IX[0, 0] == _IX_ON
    for llr in (a, b):
        llr.update(np.array([[0.1]]), np.array([[np.nan, 0.0]]), np.array([[1.0]]))
    assert a.IX[0, 0] == _IX_OFF
    _assert_same(a.query(q), b.query(q))
    a.reset()
    assert a.IX[0, 0] == _IX_BUILD


def test_reindex_after_writing_the_inputs_directly():
    rng = np.random.default_rng(13)
    X = np.column_stack([rng.uniform(-np.pi, np.pi, 800), rng.uniform(-8, 8, 800)])
    a, b = _pair(1000, X)
    q = np.array([[1.0, -2.0]])
    a.query(q)
    moved = np.column_stack([rng.normal(1.0, 0.01, 50), rng.normal(-2.0, 0.1, 50)])
    for llr in (a, b):
        llr.X[0, :50] = moved
    a.reindex()
    _assert_same(a.query(q), b.query(q))


def test_small_or_other_memories_are_not_indexed():
    assert not indexable(_INDEX_MIN_N - 1, 2, (True, False), (1.0, 0.1))
    assert not indexable(2000, 3, (True, False, False), (1.0, 0.1, 1.0))
    assert not indexable(2000, 2, (False, False), (1.0, 0.1))
    assert not indexable(2000, 2, (True, False), (1.0, 0.0))
    assert index_size(100, 3, (True, False, False), (1.0, 1.0, 1.0)) == _IX_HEAD
