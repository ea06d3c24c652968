"""Building blocks of the compiled trial loops: pre-drawn noise and the critic's requery.

- ``GaussianStream.take`` / ``_ActorCritic.take_noise`` return exactly what the same number of
  one-at-a-time draws would (the compiled loops consume them in that order);
- ``llr._requery_row`` (the critic's query at x_k brought up to date from its query at
  x_{k+1} of the step before) gives ``_query_row``'s results bit for bit, whether the moved
  slot was a neighbour or not, and while the memory is still filling.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.plan.seeding import Role, generators
from learners import llr as L
from learners.differential_ac import DifferentialAC, DifferentialConfig
from learners.llr.index import _INDEX_MIN_N, _IX_HEAD
from learners.llr.query import _query_row, _query_row_spare, _requery_row
from learners.llr.scratch import _new_scratch
from learners.llr.update import _update_row
from learners.sac import GaussianStream
from plants.unicycle import Unicycle, UnicycleConfig


@pytest.mark.parametrize("width, first, count", [(1, 0, 300), (1, 5, 128), (2, 130, 257),
                                                 (3, 127, 1)])
def test_gaussian_stream_take_equals_draws(width, first, count):
    a = GaussianStream(generators(0, range(3), Role.LEARNER_EXPLORE), width)
    b = GaussianStream(generators(0, range(3), Role.LEARNER_EXPLORE), width)
    for _ in range(first):
        np.testing.assert_array_equal(a.draw(), b.draw())
    block = a.take(count)
    assert block.shape == (3, count, width)
    for k in range(count):
        np.testing.assert_array_equal(block[:, k], b.draw())
    np.testing.assert_array_equal(a.draw(), b.draw())   # and the stream goes on the same


def _nav_learner(control="omega"):
    plant = Unicycle(UnicycleConfig(control=control))
    rngs = generators(1, range(2), Role.LEARNER_EXPLORE)
    return DifferentialAC(DifferentialConfig(), plant.observation_spec, plant.action_spec, rngs,
                          generators(1, range(2), Role.LEARNER_INIT))


@pytest.mark.parametrize("control", ["omega", "omega_v"])
def test_take_noise_equals_draws(control):
    a, b = _nav_learner(control), _nav_learner(control)
    for _ in range(7):
        np.testing.assert_array_equal(a._draw(), b._draw())
    block = a.take_noise(1100)                 # crosses two refills of 512 draws
    for k in range(1100):
        np.testing.assert_array_equal(block[:, k], b._draw())
    np.testing.assert_array_equal(a._draw(), b._draw())


NOIX = np.zeros(_IX_HEAD, dtype=np.int64)
"""No spatial index (state ``_IX_OFF``): the full scan, whose distances the requery reuses."""


def _critic(rng, N, fill):
    spec = L.LLRSpec(in_dim=2, out_dim=1, capacity=N, neighbours=15, weights=(1.0, 0.1),
                     wrap=(True, False), robust=True, alpha=0.3, trace_decay=0.97 * 0.65)
    llr = L.LLR(spec, 1)
    llr.X[0, :, 0] = rng.uniform(-np.pi, np.pi, N)
    llr.X[0, :, 1] = rng.uniform(-8, 8, N)
    llr.X[0, ::7] = llr.X[0, 3]                  # duplicates: ties in distance
    llr.Y[0] = rng.normal(size=(N, 1))
    llr.score[0] = rng.uniform(0, 1, N)
    llr.fill[0] = fill
    llr.last[0] = fill - 1
    return llr


def _query(llr, q, sc, ix=NOIX, spare=None):
    """``_query_row`` (or, with ``spare``, ``_query_row_spare``: then also the count selected)."""
    K = llr.spec.neighbours
    S = K + (spare or 0)
    out = (np.zeros(1), np.zeros((2, 1)), np.zeros(S, dtype=np.int64), np.zeros((K, 1)),
           np.zeros(S))
    args = (llr.XT[0], ix, llr.Y[0], int(llr.fill[0]), q, llr._W, llr._wrap, True, False, K)
    if spare is None:
        return _query_row(*args, *out, sc), out
    cnt, st, sel = _query_row_spare(*args, spare, *out, sc)
    return (cnt, st), out, sel


@pytest.mark.parametrize("spare", [0, 1])
@pytest.mark.parametrize("N, fill, indexed", [(400, 400, False), (400, 9, False),
                                              (400, 200, False), (2000, 2000, False),
                                              (600, 600, True), (2000, 2000, True),
                                              (2000, 700, True)])
def test_requery_equals_a_fresh_query_after_one_update(N, fill, indexed, spare):
    """Through the scan (the scratch's distances reused) and, for a large memory, through
    the spatial index (no distances kept: the merge, or a fresh query); with a spare
    neighbour kept by the previous query (``_query_row_spare``), always the merge."""
    rng = np.random.default_rng(N + fill)
    llr = _critic(rng, N, fill)
    assert llr._indexed == (N >= _INDEX_MIN_N)
    ix = llr.IX[0] if indexed else NOIX
    sc = _new_scratch(N, 15, 2, 1)
    moved_neighbour = 0
    for step in range(150):
        q = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-8, 8)])
        if step % 5 == 0:
            q = llr.X[0, rng.integers(0, llr.fill[0])].copy()      # on a sample: ties
        (c0, s0), prev, sel = _query(llr, q, sc, ix, spare)         # the query at x_{k+1}
        assert sel == min(int(llr.fill[0]), 15 + spare)
        prev_n = int(llr.fill[0])
        # the critic update of step k, at a point near q (often a neighbour's slot moves)
        x = q + rng.normal(0, 0.05, 2)
        (cx, sx), qx = _query(llr, x, _new_scratch(N, 15, 2, 1), ix)
        slot, n = _update_row(llr.XT[0], ix, llr._W, llr.Y[0], llr.score[0], llr.trace[0],
                                prev_n,
                                int(llr.last[0]), np.array([0.3]), x, np.array([0.5]), False,
                                0.95, 0.05, llr.spec.trace_decay, 0.3, llr._low, llr._high,
                                qx[0], qx[2], cx, qx[3], qx[4])
        llr.fill[0], llr.last[0] = n, slot
        moved_neighbour += slot in prev[2][:min(prev_n, 15)]
        # step k + 1: the query at the same point, fresh and brought up to date
        (c1, s1), fresh = _query(llr, q, _new_scratch(N, 15, 2, 1))     # the scan
        re = (np.zeros(1), np.zeros((2, 1)), prev[2].copy(), np.zeros((15, 1)), prev[4].copy())
        c2, s2 = _requery_row(llr.XT[0], ix, llr.Y[0], n, q, llr._W, llr._wrap, True, False,
                                15, *re, sc, prev_n, slot, sel)
        assert (c1, s1) == (c2, s2)
        for a, b in zip(fresh, re):
            np.testing.assert_array_equal(a[:c1] if a.ndim and a.shape[0] == 15 else a,
                                          b[:c1] if b.ndim and b.shape[0] >= 15 else b)
    if fill == N:
        assert moved_neighbour > 0                # the re-selection branch ran too
