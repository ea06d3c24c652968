"""The batched LLR kernel against a brute-force reference (plain loops, np.linalg.lstsq).

The reference below re-implements the spec ("LLR approximator": query, insert, update) for
one memory, as directly as possible. Distances are sums of the same terms in the same order,
so neighbour sets (and ties) must agree exactly; fitted values to ~1e-9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.types import wrap_angle
from learners import llr as L
from learners.llr import LLR, LLRSpec
from learners.llr.angles import _wrap
from learners.llr.fit import (
    _fit_beta,
    _fit_beta_21,
    _fit_beta_any,
    _fit_row_21,
    _fit_row_any,
    _lstsq_rows,
)
from learners.llr.scratch import _new_scratch
from learners.llr.search import _select
from learners.llr.update import _argmin, _argmin_scan

PI = math.pi


# --------------------------------------------------------------------------------------------
# Reference
# --------------------------------------------------------------------------------------------

def ref_wrap(a: float) -> float:
    """Wrap to (−π, π]: one ±2π shift when that suffices, else a − 2π·ceil((a − π)/2π)."""
    if a > PI:
        b = a - 2 * PI
        return b if b <= PI else a - 2 * PI * math.ceil((a - PI) / (2 * PI))
    if a <= -PI:
        b = a + 2 * PI
        return b if b > -PI else a - 2 * PI * math.ceil((a - PI) / (2 * PI))
    return a


class Ref:
    """One LLR memory, the spec read literally."""

    def __init__(self, spec: LLRSpec):
        self.s = spec
        N, d, m = spec.capacity, spec.in_dim, spec.out_dim
        self.X = np.zeros((N, d))
        self.Y = np.zeros((N, m))
        self.score = np.zeros(N)
        self.trace = np.zeros(N)
        self.fill = 0
        self.last = -1
        self.wrap = spec.wrap or (False,) * d
        self.low = np.array(spec.low or (-np.inf,) * m)
        self.high = np.array(spec.high or (np.inf,) * m)

    @classmethod
    def from_row(cls, llr: LLR, b: int) -> Ref:
        r = cls(llr.spec)
        r.X[:] = llr.X[b]
        r.Y[:] = llr.Y[b]
        r.score[:] = llr.score[b]
        r.trace[:] = llr.trace[b]
        r.fill = int(llr.fill[b])
        r.last = int(llr.last[b])
        return r

    def query(self, q):
        s, d, m = self.s, self.s.in_dim, self.s.out_dim
        res = dict(out=np.zeros(m), grad=np.zeros((d, m)), nb=[], fit=np.zeros((0, m)),
                   meas=[], status=L.EMPTY)
        n = self.fill
        if n == 0:
            return res
        dist = []
        for i in range(n):
            total = 0
            for j in range(d):
                diff = q[j] - self.X[i, j]
                if self.wrap[j]:
                    diff = ref_wrap(diff)
                total += abs(s.weights[j] * diff)
            dist.append(total)
        k = min(n, s.neighbours)
        nb = sorted(range(n), key=lambda i: (dist[i], i))[:k]
        A = np.array([[ref_wrap(self.X[i, j] - q[j]) if self.wrap[j] else self.X[i, j]
                       for j in range(d)] + [1.0] for i in nb])
        qloc = np.array([0.0 if self.wrap[j] else q[j] for j in range(d)] + [1.0])
        Ynb = self.Y[nb]
        if s.robust and not all(A[:, j].min() < qloc[j] < A[:, j].max() for j in range(d)):
            i = nb[0]
            res.update(out=self.Y[i].copy(), nb=[i], fit=self.Y[[i]].copy(),
                       meas=[0.0 if s.score == "misfit" else dist[i]], status=L.FALLBACK)
            return res
        if k < d + 1:
            fit = np.zeros((k, m))
            status = L.UNDERDETERMINED
            out = np.zeros(m)
            grad = np.zeros((d, m))
        else:
            beta = np.linalg.lstsq(A, Ynb, rcond=None)[0]
            fit = A @ beta
            out = qloc @ beta
            grad = beta[:d]
            status = L.FIT
        if s.score == "misfit":
            meas = [float(np.sum((Ynb[t] - fit[t]) ** 2)) for t in range(k)]
        else:
            meas = [dist[i] for i in nb]
        res.update(out=out, grad=grad, nb=nb, fit=fit, meas=meas, status=status)
        return res

    def insert(self, x, y):
        s = self.s
        q = self.query(x)
        for t, i in enumerate(q["nb"]):
            self.Y[i] = q["fit"][t]
            self.score[i] = s.score_decay * self.score[i] + (1 - s.score_decay) * q["meas"][t]
        if s.score == "misfit":
            new = float(np.sum((q["out"] - y) ** 2))
        elif not q["nb"]:
            new = float(np.sqrt(np.sum(np.asarray(x) ** 2)))
        else:
            new = float(np.mean(q["meas"]))
        if self.fill < s.capacity:
            slot = self.fill
            self.fill += 1
        else:
            slot = int(np.argmin(self.score))
        self.X[slot] = x
        self.Y[slot] = y
        self.score[slot] = new
        self.trace[slot] = 0.0
        self.last = slot
        return slot

    def update(self, err, x, y):
        s = self.s
        self.trace[: self.fill] *= s.trace_decay
        prev = self.last
        for i in self.query(x)["nb"]:
            if i != prev:
                self.trace[i] = 1.0
        slot = self.insert(x, y)
        self.trace[slot] = 1.0
        for i in range(self.fill):
            self.Y[i] = np.clip(self.Y[i] + (self.trace[i] * np.asarray(err)) * s.alpha,
                                self.low, self.high)
        return slot


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

ACTOR = dict(in_dim=2, out_dim=1, weights=(1.0, 0.1), wrap=(True, False), robust=True,
             score="distance", low=(-10.0,), high=(10.0,), alpha=0.05, trace_decay=0.0)
CRITIC = dict(in_dim=2, out_dim=1, weights=(1.0, 0.1), wrap=(True, False), robust=True,
              score="distance", alpha=0.3, trace_decay=0.97 * 0.65)
MODEL = dict(in_dim=3, out_dim=2, weights=(1.0, 0.1, 1.0), robust=False, score="misfit",
             alpha=0.0, trace_decay=0.0)
KINDS = {"actor": ACTOR, "critic": CRITIC, "model": MODEL}


def make_spec(kind: str, capacity: int, neighbours: int, **kw) -> LLRSpec:
    return LLRSpec(capacity=capacity, neighbours=neighbours, **{**KINDS[kind], **kw})


def random_inputs(rng, shape, d, wrap):
    x = np.empty(shape + (d,))
    for j in range(d):
        if j < len(wrap) and wrap[j]:
            x[..., j] = rng.uniform(-PI, PI, shape)
        elif j == 1:
            x[..., j] = rng.uniform(-15, 15, shape)
        else:
            x[..., j] = rng.uniform(-3, 3, shape)
    return x


def random_llr(rng, spec: LLRSpec, batch: int, fills=None) -> LLR:
    llr = LLR(spec, batch)
    N = spec.capacity
    llr.X[:] = random_inputs(rng, (batch, N), spec.in_dim, spec.wrap)
    llr.Y[:] = rng.uniform(-5, 5, (batch, N, spec.out_dim))
    llr.score[:] = rng.uniform(0, 2, (batch, N))
    llr.trace[:] = rng.uniform(0, 1, (batch, N)) * (rng.uniform(size=(batch, N)) < 0.3)
    llr.fill[:] = fills if fills is not None else rng.integers(0, N + 1, batch)
    llr.last[:] = [rng.integers(-1, f) if f else -1 for f in llr.fill]
    return llr


def assert_query_matches(res, b, ref_res, tol=1e-9):
    cnt = int(res.count[b])
    assert int(res.status[b]) == ref_res["status"]
    assert cnt == len(ref_res["nb"])
    assert list(res.neighbours[b, :cnt]) == list(ref_res["nb"])
    np.testing.assert_allclose(res.output[b], ref_res["out"], rtol=tol, atol=tol)
    np.testing.assert_allclose(res.gradient[b], ref_res["grad"], rtol=tol, atol=tol)
    np.testing.assert_allclose(res.fitted[b, :cnt], ref_res["fit"], rtol=tol, atol=tol)
    np.testing.assert_allclose(res.measure[b, :cnt], ref_res["meas"], rtol=tol, atol=tol)


def assert_row_matches(llr: LLR, b: int, ref: Ref, tol=1e-9):
    n = ref.fill
    assert int(llr.fill[b]) == n
    assert int(llr.last[b]) == ref.last
    np.testing.assert_array_equal(llr.X[b, :n], ref.X[:n])
    np.testing.assert_allclose(llr.Y[b, :n], ref.Y[:n], rtol=tol, atol=tol)
    np.testing.assert_allclose(llr.score[b, :n], ref.score[:n], rtol=tol, atol=tol)
    np.testing.assert_allclose(llr.trace[b, :n], ref.trace[:n], rtol=tol, atol=tol)


def row_state(llr: LLR, b: int):
    return (llr.X[b].copy(), llr.Y[b].copy(), llr.score[b].copy(), llr.trace[b].copy(),
            int(llr.fill[b]), int(llr.last[b]))


def single_row(llr: LLR, b: int) -> LLR:
    """A B = 1 LLR holding row b of ``llr``."""
    one = LLR(llr.spec, 1)
    one.XT[0] = llr.XT[b]
    one.Y[0] = llr.Y[b]
    one.score[0] = llr.score[b]
    one.trace[0] = llr.trace[b]
    one.fill[0] = llr.fill[b]
    one.last[0] = llr.last[b]
    return one


# --------------------------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------------------------

def test_wrap_matches_reference_and_bench():
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.uniform(-12, 12, 2000), rng.uniform(-3.3, 3.3, 2000),
                             [PI, -PI, 3 * PI, -3 * PI, 2 * PI, -2 * PI, 0.0, 1e-300,
                              np.nextafter(PI, 4), np.nextafter(-PI, -4), 5 * PI, -5 * PI]])
    ours = np.array([_wrap(v) for v in values])
    assert np.all(ours > -PI) and np.all(ours <= PI)
    np.testing.assert_array_equal(ours, [ref_wrap(v) for v in values])
    np.testing.assert_allclose(ours, wrap_angle(values), rtol=0, atol=1e-14)


def _lstsq(A, Y):
    """``_lstsq_rows``: QR + Jacobi SVD, ``np.linalg.lstsq``'s minimum-norm rule."""
    k, p = A.shape
    m = Y.shape[1]
    beta = np.zeros((p, m))
    _lstsq_rows(A, Y.copy(), k, p, m, np.zeros((k, p)), np.zeros((p, p)), np.zeros((p, p)),
                  beta)
    return beta


def _fit(A, Y):
    """``_fit_beta``: the fit the queries use (normal equations, else ``_lstsq_rows``)."""
    k, p = A.shape
    m = Y.shape[1]
    beta = np.zeros((p, m))
    _fit_beta(A, Y.copy(), k, p, m, np.zeros((k, p)), np.zeros((p, p)), np.zeros((p, p)),
                beta, np.zeros(p - 1 + m))
    return beta


SOLVERS = {"lstsq_rows": _lstsq, "fit_beta": _fit}


def _check(solve, A, Y, tol=1e-9):
    ref = np.linalg.lstsq(A, Y, rcond=None)[0]
    scale = max(1.0, np.abs(ref).max())
    np.testing.assert_allclose(solve(A, Y), ref, rtol=0, atol=tol * scale)


RANK_DEFICIENT = ("constant", "rows", "equal", "zero", "line")


def _rank_deficient(case, rng):
    """Regressors (k, 4) of rank < 4 (or, ``near``, collinear up to 1e-9 of the spread)."""
    k = int(rng.integers(4, 20))
    A = np.column_stack([rng.uniform(-1, 1, k), rng.uniform(-10, 10, k),
                         rng.uniform(-10, 10, k), np.ones(k)])
    if case == "constant":       # saturated action: u column constant, collinear with bias
        A[:, 2] = 10.0
    elif case == "rows":         # duplicated samples: all rows equal
        A[:] = A[0]
    elif case == "equal":        # two equal columns
        A[:, 1] = A[:, 0]
    elif case == "zero":         # a zero column
        A[:, 0] = 0.0
    elif case == "line":         # samples on a line
        A[:, 1] = 3.0 * A[:, 0] - 1.0
        A[:, 2] = -2.0 * A[:, 0]
    else:                        # near: below _fit_beta's _PIVOT
        A[:, 1] = 3.0 * A[:, 0] + 1e-9 * rng.uniform(-1, 1, k)
    return A, rng.normal(size=(k, 2))


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("p", [1, 2, 3, 4])
def test_full_rank_fit_matches_numpy(solver, p):
    rng = np.random.default_rng(p)
    for trial in range(300):
        k = int(rng.integers(p, 26))
        A = rng.normal(size=(k, p)) * rng.uniform(0.01, 30, p) + rng.uniform(-50, 50, p)
        A[:, -1] = 1.0
        _check(SOLVERS[solver], A, rng.normal(size=(k, 2)))


def test_fit_of_the_memories_inputs_matches_numpy():
    """Regressors as queries build them: a wrapped angle difference near 0, a raw velocity far
    from 0 (a strongly uncentred column) and, for the process model, an action."""
    rng = np.random.default_rng(3)
    for trial in range(500):
        k = int(rng.integers(4, 26))
        A = np.column_stack([rng.normal(0, 0.05, k), rng.normal(-30, 0.5, k),
                             rng.uniform(-10, 10, k), np.ones(k)])
        if trial % 2:
            A = A[:, [0, 1, 3]]
        _check(_fit, A, rng.normal(size=(k, 2)) + A[:, :1] * 40)


@pytest.mark.parametrize("case", RANK_DEFICIENT)
def test_lstsq_rank_deficient_is_min_norm(case):
    rng = np.random.default_rng(1)
    for trial in range(40):
        A, Y = _rank_deficient(case, rng)
        _check(_lstsq, A, Y)
        assert np.linalg.matrix_rank(A) < 4


@pytest.mark.parametrize("case", [*RANK_DEFICIENT, "near"])
def test_fit_rank_deficient_is_the_svd_path_bit_for_bit(case):
    """Columns without spread or (nearly) collinear ones take ``_lstsq_rows``: numpy's
    minimum-norm rule exactly, not the normal equations."""
    rng = np.random.default_rng(len(case))
    for trial in range(100):
        A, Y = _rank_deficient(case, rng)
        np.testing.assert_array_equal(_fit(A, Y), _lstsq(A, Y))


@pytest.mark.parametrize("where", ["A", "Y"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_fit_non_finite_is_the_svd_path(where, value):
    rng = np.random.default_rng(7)
    A = np.column_stack([rng.normal(size=(12, 2)), np.ones(12)])
    Y = rng.normal(size=(12, 1))
    (A if where == "A" else Y)[5, 0] = value
    np.testing.assert_array_equal(_fit(A, Y), _lstsq(A, Y))


@pytest.mark.parametrize("solver", SOLVERS)
@settings(max_examples=300, deadline=None)
# k >= d + 1 = 4 rows: the kernel's precondition (fewer neighbours never reach the fit).
# Small integer regressors: often singular or ill-conditioned, so both of _fit_beta's paths.
@given(data=st.integers(4, 12).flatmap(lambda k: st.tuples(
    st.lists(st.lists(st.integers(-3, 3), min_size=3, max_size=3), min_size=k, max_size=k),
    st.lists(st.integers(-5, 5), min_size=k, max_size=k))))
def test_fit_of_small_integer_matrices(solver, data):
    rows, y = data
    A = np.column_stack([np.array(rows, dtype=float), np.ones(len(rows))])
    _check(SOLVERS[solver], A, np.array(y, dtype=float)[:, None])


def _fit_both(A, y):
    """β of ``_fit_beta_21`` and of the general ``_fit_beta_any`` for regressors A (k, 3)."""
    k = A.shape[0]
    out = []
    for fit in (_fit_beta_21, _fit_beta_any):
        beta = np.full((3, 1), np.nan)
        args = (A.copy(), y.copy(), k, 3, 1, np.zeros((k, 3)), np.zeros((3, 3)),
                np.zeros((3, 3)), beta)
        fit(*args) if fit is _fit_beta_21 else fit(*args, np.zeros(3))
        out.append(beta)
    return out


_REGRESSOR = st.one_of(st.floats(-10, 10, allow_subnormal=True), st.sampled_from(
    [0.0, -0.0, 1.0, 1e-300, np.inf, -np.inf, np.nan, 3.0]))


@settings(max_examples=400, deadline=None)
# Two slope columns and a ones column: the actor's and critic's fits; values include exact
# repeats (collinear or constant columns: the SVD path) and non-finite entries.
@given(data=st.integers(3, 30).flatmap(lambda k: st.tuples(
    st.lists(st.tuples(_REGRESSOR, _REGRESSOR, _REGRESSOR), min_size=k, max_size=k),
    st.booleans())))
def test_fit_of_two_slopes_and_one_output_is_the_general_fit_bit_for_bit(data):
    rows, repeat = data
    a = np.array(rows, dtype=float)
    if repeat:                                     # many equal rows: rank-deficient fits
        a[1::2] = a[0]
    A = np.column_stack([a[:, :2], np.ones(len(a))])
    special, general = _fit_both(A, a[:, 2:3])
    np.testing.assert_array_equal(special.view(np.int64), general.view(np.int64))


@settings(max_examples=300, deadline=None)
# Query steps 4–6 for two inputs and one output (the actor's and critic's memories): the
# written-out kernel against the general one, on every path (fallback, too few neighbours,
# a fit, the reuse of the last fit's β on a repeated call), outputs compared bit for bit.
@given(seed=st.integers(0, 2**32 - 1), kk=st.integers(1, 30), wrap=st.tuples(
    st.booleans(), st.booleans()), robust=st.booleans(), misfit=st.booleans(),
    degenerate=st.sampled_from(["none", "equal", "constant"]))
def test_fit_row_of_two_inputs_and_one_output_is_the_general_kernel_bit_for_bit(
        seed, kk, wrap, robust, misfit, degenerate):
    rng = np.random.default_rng(seed)
    N = 40
    XT = np.vstack([rng.uniform(-np.pi, np.pi, N), rng.uniform(-8, 8, N)])
    if degenerate == "equal":                     # rank-deficient fits: the SVD path
        XT[:] = XT[:, :1]
    elif degenerate == "constant":
        XT[1] = 2.0
    Y = rng.normal(size=(N, 1))
    nb = rng.permutation(N)[:kk].astype(np.int64)
    q = XT[:, nb[0]] + rng.normal(0, 0.3, 2) + (2 * np.pi if seed % 5 == 0 else 0.0)
    wrap = np.array(wrap, dtype=np.bool_)
    meas = rng.uniform(0, 1, 30)                  # the selection's distances, kept unless misfit
    results = []
    for fit_row in (_fit_row_21, _fit_row_any):
        sc = _new_scratch(N, 30, 2, 1)
        calls = []
        for _ in range(2):                        # the second call may reuse β
            out = (np.zeros(1), np.zeros((2, 1)), nb.copy(), np.zeros((30, 1)),
                   meas.copy())
            cnt, status = fit_row(XT, Y, kk, q, wrap, robust, misfit, *out, sc)
            calls.append((cnt, status, *out))
        results.append(calls)
    for a, b in zip(*results):
        assert a[:2] == b[:2]
        for x, y in zip(a[2:], b[2:]):
            np.testing.assert_array_equal(x.view(np.int64), y.view(np.int64))


def _first_lowest(s):
    """Insert step 4's slot, by definition: the first index of the smallest score by ``<``
    from slot 0 (so NaN never wins, and a NaN in slot 0 keeps slot 0), ties (−0.0 == +0.0)
    to the lower slot."""
    slot = 0
    for i in range(1, len(s)):
        if s[i] < s[slot]:
            slot = i
    lowest = s[slot]
    return next((i for i in range(len(s)) if s[i] == lowest), slot)


_ANY_SIGN = [0.0, -0.0, 1.0, -1.0, 2.5, np.nan, -np.nan, np.inf, -np.inf, 1e-300]
_NO_SIGN_BIT = [0.0, 1.0, 2.5, 1.0 + 2**-52, np.nan, np.inf, 1e-300, 5e-324]
"""Values like the scores' (no sign bit: ``_argmin``'s integer path; ``-np.nan`` has it)."""


@settings(max_examples=400, deadline=None)
@given(st.sampled_from([_ANY_SIGN, _NO_SIGN_BIT]).flatmap(
           lambda pool: st.lists(st.sampled_from(pool), min_size=1, max_size=40)),
       st.integers(0, 2100), st.integers(0, 2**32 - 1))
def test_lowest_score_slot_is_the_first_smallest(values, n, seed):
    rng = np.random.default_rng(seed)
    s = np.array(values) if n < len(values) else np.concatenate(
        [rng.choice(values, n - len(values)), values])
    rng.shuffle(s)
    assert _argmin(s, len(s)) == _first_lowest(s)
    assert _argmin_scan(s, len(s)) == _first_lowest(s)


# --------------------------------------------------------------------------------------------
# Query
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kk", [1, 3, 10, 25])
def test_selection_prefilter_equals_a_full_sort(kk):
    """The blocked prefilter of query step 3 (used when N ≫ K) against sorted((d, i))."""
    rng = np.random.default_rng(kk)
    for trial in range(300):
        n = int(rng.integers(kk, 2100))
        kind = trial % 4
        if kind == 0:
            dist = rng.uniform(0, 5, n)
        elif kind == 1:                      # heavy ties
            dist = rng.integers(0, 4, n).astype(float)
        elif kind == 2:                      # all equal
            dist = np.full(n, 0.5)
        else:                                # many exact duplicates of a few values
            dist = rng.choice(rng.uniform(0, 1, 7), n)
        meas = np.zeros(kk)
        nb = np.zeros(kk, dtype=np.int64)
        got = _select(dist, n, kk, meas, nb, np.zeros(n))
        want = sorted(range(n), key=lambda i: (dist[i], i))[:kk]
        assert got == kk
        assert list(nb) == want
        np.testing.assert_array_equal(meas, dist[want])


def test_query_large_memory_with_duplicates_matches_reference():
    """N ≫ K (the prefilter path) with many identical samples, e.g. every trial's x_0."""
    rng = np.random.default_rng(21)
    spec = make_spec("actor", 600, 25)
    llr = random_llr(rng, spec, 6, [600] * 6)
    llr.X[:3, ::3] = [np.pi, 0.0]                       # a third of the samples at x_0
    llr.X[3:, ::2, 1] = 0.0                             # half of them on the line ω = 0
    for rep in range(20):
        q = random_inputs(rng, (6,), 2, spec.wrap)
        q[0] = [np.pi, 0.0]
        q[1] = [np.pi - 0.05, 0.3]
        q[3, 1] = 0.0
        res = llr.query(q)
        for b in range(6):
            assert_query_matches(res, b, Ref.from_row(llr, b).query(q[b]))


def test_query_many_equals_single_queries():
    rng = np.random.default_rng(22)
    spec = make_spec("critic", 300, 15)
    llr = random_llr(rng, spec, 7)
    pts = [random_inputs(rng, (7,), 2, spec.wrap) for _ in range(3)]
    block = llr.query_many(pts)
    for s, p in enumerate(pts):
        one = llr.query(p)
        for name in L.LLRQuery._FIELDS:
            np.testing.assert_array_equal(getattr(block[s], name), getattr(one, name))



@pytest.mark.parametrize("kind", ["actor", "critic", "model"])
@pytest.mark.parametrize("robust", [True, False])
def test_query_matches_reference_on_random_memories(kind, robust):
    rng = np.random.default_rng([len(kind), ord(kind[0]), robust])
    N, K = 40, 7
    spec = make_spec(kind, N, K, robust=robust)
    d = spec.in_dim
    fills = [0, 1, 2, 3, d, d + 1, K - 1, K, K + 1, N, N, N] + list(rng.integers(0, N + 1, 8))
    B = len(fills)
    llr = random_llr(rng, spec, B, fills)
    statuses = set()
    for rep in range(10):
        q = random_inputs(rng, (B,), d, spec.wrap)
        # some queries right on memory samples, some inside the cloud, some far outside
        q[0] = llr.X[0, 0]
        q[-1] = llr.X[-1, 0]
        q[-2] = q[-2] * 3.0
        res = llr.query(q)
        for b in range(B):
            ref = Ref.from_row(llr, b)
            assert_query_matches(res, b, ref.query(q[b]))
        statuses.update(res.status.tolist())
    expected = {L.EMPTY, L.FIT} | ({L.FALLBACK} if robust else {L.UNDERDETERMINED})
    assert expected <= statuses


def test_query_ties_go_to_lower_slot():
    spec = make_spec("critic", 20, 3, robust=False)
    llr = LLR(spec, 1)
    # Distances from q = (0.5, 0): exactly 0.25 for every sample at φ = 0.25 or 0.75.
    pts = [(0.25, 0.0), (2.0, 0.0), (0.75, 0.0), (0.25, 0.0), (0.75, 0.0), (-0.5, 0.0),
           (0.5, 2.5), (0.5, -2.5)]      # the last two: 0.1 · 2.5 = 0.25 as well
    for i, p in enumerate(pts):
        llr.X[0, i] = p
        llr.Y[0, i] = i
    llr.fill[0] = len(pts)
    res = llr.query(np.array([[0.5, 0.0]]))
    assert list(res.neighbours[0, :3]) == [0, 2, 3]
    assert_query_matches(res, 0, Ref.from_row(llr, 0).query([0.5, 0.0]))
    # K larger than the number of tied samples + 1: order is (distance, slot).
    spec = make_spec("critic", 20, 7, robust=False)
    llr2 = LLR(spec, 1)
    llr2.XT[0] = llr.XT[0]
    llr2.Y[0] = llr.Y[0]
    llr2.fill[0] = len(pts)
    res = llr2.query(np.array([[0.5, 0.0]]))
    assert list(res.neighbours[0, :7]) == [0, 2, 3, 4, 6, 7, 5]
    assert_query_matches(res, 0, Ref.from_row(llr2, 0).query([0.5, 0.0]))


def test_query_across_the_seam_fits_the_wrapped_function():
    """Samples on both sides of ±π around q_φ = 3.0: the centred fit recovers
    y = 2·wrap(φ − q_φ) + 3 ω + 1 exactly, so V̂(q) = 3 q_ω + 1 and ∇ = (2, 3)."""
    rng = np.random.default_rng(3)
    spec = make_spec("critic", 60, 15)
    llr = LLR(spec, 2)
    qphi = np.array([3.1, -3.12])
    for b in range(2):
        phi = wrap_angle(qphi[b] + rng.uniform(-0.2, 0.2, 60))
        om = rng.uniform(-1, 1, 60)
        llr.X[b, :, 0] = phi
        llr.X[b, :, 1] = om
        llr.Y[b, :, 0] = 2 * wrap_angle(phi - qphi[b]) + 3 * om + 1
    llr.fill[:] = 60
    q = np.column_stack([qphi, [0.2, -0.3]])
    res = llr.query(q)
    assert np.all(res.status == L.FIT)
    for b in range(2):
        nbphi = llr.X[b, res.neighbours[b, :15], 0]
        assert (nbphi > 0).any() and (nbphi < 0).any()       # neighbours on both sides
        np.testing.assert_allclose(res.output[b], 3 * q[b, 1] + 1, atol=1e-12)
        np.testing.assert_allclose(res.gradient[b, :, 0], [2.0, 3.0], atol=1e-10)
        assert_query_matches(res, b, Ref.from_row(llr, b).query(q[b]))


def test_query_seam_wraps_queries_outside_the_range():
    """The critic is queried at the model's unwrapped prediction, e.g. φ = π + 0.1."""
    rng = np.random.default_rng(4)
    spec = make_spec("critic", 50, 15)
    llr = random_llr(rng, spec, 3, [50, 50, 50])
    q = np.array([[PI + 0.1, 0.0], [-PI - 0.2, 1.0], [4 * PI + 0.3, -2.0]])
    res = llr.query(q)
    for b in range(3):
        assert_query_matches(res, b, Ref.from_row(llr, b).query(q[b]))
    res2 = llr.query(wrap_angle(q[:, :1]).repeat(2, axis=1) * [1, 0] + q * [0, 1])
    np.testing.assert_allclose(res2.output, res.output, atol=1e-12)
    np.testing.assert_array_equal(res2.neighbours, res.neighbours)


def test_empty_and_nearly_empty_memories():
    for kind in ("actor", "model"):
        spec = make_spec(kind, 10, 5)
        d = spec.in_dim
        llr = LLR(spec, d + 2)
        rng = np.random.default_rng(5)
        llr.X[:] = random_inputs(rng, (d + 2, 10), d, spec.wrap)
        llr.Y[:] = rng.uniform(-1, 1, llr.Y.shape)
        llr.fill[:] = np.arange(d + 2)          # 0 … d + 1 samples
        q = llr.X[:, 0] + 0.01
        res = llr.query(q)
        assert res.status[0] == L.EMPTY and res.count[0] == 0
        np.testing.assert_array_equal(res.output[0], 0.0)
        for b in range(d + 2):
            assert_query_matches(res, b, Ref.from_row(llr, b).query(q[b]))
        if kind == "actor":                      # robust: one sample is always the fallback
            assert res.status[1] == L.FALLBACK
            np.testing.assert_array_equal(res.output[1], llr.Y[1, 0])
        else:                                    # fewer than d + 1: output 0, fits 0
            for b in range(1, d + 1):
                assert res.status[b] == L.UNDERDETERMINED and res.count[b] == b
                np.testing.assert_array_equal(res.output[b], 0.0)
                np.testing.assert_array_equal(res.gradient[b], 0.0)
            assert res.status[d + 1] == L.FIT


def test_robust_with_too_few_neighbours_gives_zero_and_smooths_to_zero():
    """Query step 5 comes before step 6 (as in libacrl): two samples that straddle q in every
    coordinate pass the box test, then K' = 2 < d + 1 gives output 0, and an insertion sets
    both neighbours' outputs to their (zero) local fit."""
    spec = make_spec("actor", 10, 5)
    llr = LLR(spec, 1)
    llr.X[0, :2] = [[-0.1, -1.0], [0.1, 1.0]]
    llr.Y[0, :2, 0] = [3.0, 4.0]
    llr.fill[0] = 2
    q = np.array([[0.0, 0.0]])
    res = llr.query(q)
    assert res.status[0] == L.UNDERDETERMINED and res.count[0] == 2
    np.testing.assert_array_equal(res.output[0], 0.0)
    ref = Ref.from_row(llr, 0)
    llr.insert(q, np.array([[1.0]]))
    ref.insert(q[0], [1.0])
    assert_row_matches(llr, 0, ref)
    np.testing.assert_array_equal(llr.Y[0, :3, 0], [0.0, 0.0, 1.0])


def test_robust_fallback_outside_the_bounding_box():
    spec = make_spec("actor", 30, 6)
    llr = LLR(spec, 1)
    rng = np.random.default_rng(6)
    llr.X[0, :, 0] = rng.uniform(-0.5, 0.5, 30)
    llr.X[0, :, 1] = rng.uniform(-5, 5, 30)
    llr.Y[0, :, 0] = rng.uniform(-3, 3, 30)
    llr.fill[0] = 30
    for q in ([0.9, 0.0], [0.0, 9.0], [-0.9, -9.0], [0.52, 5.1]):
        res = llr.query(np.array([q]))
        ref = Ref.from_row(llr, 0).query(q)
        assert res.status[0] == L.FALLBACK and res.count[0] == 1
        nn = res.neighbours[0, 0]
        np.testing.assert_array_equal(res.output[0], llr.Y[0, nn])
        np.testing.assert_array_equal(res.gradient[0], 0.0)
        assert_query_matches(res, 0, ref)
    # strictly inside: a fit
    res = llr.query(np.array([[0.0, 0.0]]))
    assert res.status[0] == L.FIT


# --------------------------------------------------------------------------------------------
# Insert and update
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["actor", "critic", "model"])
def test_insert_matches_reference(kind):
    rng = np.random.default_rng(7)
    N, K = 25, 6
    spec = make_spec(kind, N, K)
    fills = [0, 1, 2, 3, 5, 6, 7, 24, 25, 25, 25, 25]
    B = len(fills)
    llr = random_llr(rng, spec, B, fills)
    for rep in range(6):
        x = random_inputs(rng, (B,), spec.in_dim, spec.wrap)
        x[1] = llr.X[1, 0]                        # a duplicate input
        y = rng.uniform(-5, 5, (B, spec.out_dim))
        refs = [Ref.from_row(llr, b) for b in range(B)]
        slots = llr.insert(x, y)
        for b in range(B):
            assert slots[b] == refs[b].insert(x[b], y[b])
            assert_row_matches(llr, b, refs[b])


def test_full_memory_replaces_lowest_score_lowest_slot_on_ties():
    spec = make_spec("critic", 8, 3)
    llr = LLR(spec, 1)
    llr.X[0, :, 0] = 0.3 * np.arange(8) - 1.0
    llr.X[0, :, 1] = 0.0
    llr.score[0] = [0.5, 0.2, 0.9, 0.2, 0.7, 0.3, 0.8, 0.6]
    llr.fill[0] = 8
    x = np.array([[llr.X[0, 6, 0] + 0.01, 0.05]])     # neighbours: slots 6, 5, 7
    ref = Ref.from_row(llr, 0)
    q = llr.query(x)
    assert sorted(q.neighbours[0, :3]) == [5, 6, 7]
    slot = llr.insert(x, np.array([[1.0]]))[0]
    assert slot == 1                                   # lowest score 0.2, tied with slot 3
    assert slot == ref.insert(x[0], [1.0])
    assert_row_matches(llr, 0, ref)
    assert llr.score[0, 3] == 0.2
    np.testing.assert_array_equal(llr.X[0, 1], x[0])


@pytest.mark.parametrize("kind", ["actor", "critic", "model"])
def test_update_matches_reference_step_by_step(kind):
    """Each update from identical states: slots, traces, outputs, scores agree."""
    rng = np.random.default_rng(9)
    N, K = 30, 6
    spec = make_spec(kind, N, K)
    B = 6
    llr = random_llr(rng, spec, B, [0, 2, 10, 30, 30, 30])
    llr.trace[:] = 0.0
    for step in range(80):
        x = random_inputs(rng, (B,), spec.in_dim, spec.wrap)
        if step % 7 == 0:
            x[3] = llr.X[3, int(llr.last[3])] if llr.last[3] >= 0 else x[3]
        y = rng.uniform(-12, 12, (B, spec.out_dim))     # beyond the actor's bounds, too
        err = rng.normal(0, 3, (B, spec.out_dim))
        refs = [Ref.from_row(llr, b) for b in range(B)]
        slots = llr.update(err, x, y)
        for b in range(B):
            assert slots[b] == refs[b].update(err[b], x[b], y[b])
            assert_row_matches(llr, b, refs[b])
    assert np.all(llr.fill == N)
    if kind == "actor":
        assert llr.Y.max() <= 10.0 and llr.Y.min() >= -10.0


def test_critic_traces_free_running():
    """A long run with γλ traces and replacement, kernel and reference side by side."""
    rng = np.random.default_rng(10)
    spec = make_spec("critic", 40, 8)
    llr = LLR(spec, 1)
    ref = Ref(spec)
    phi, om = PI, 0.0
    for step in range(300):
        if step % 50 == 0:                       # a new "trial": traces reset
            llr.reset_traces()
            ref.trace[:] = 0.0
            phi, om = PI, 0.0
        x = np.array([phi, om])
        v = llr.query(x[None]).output[0]
        np.testing.assert_allclose(v, ref.query(x)["out"], rtol=1e-9, atol=1e-9)
        err = rng.normal()
        llr.update(np.array([[err]]), x[None], v[None])
        ref.update([err], x, v)
        assert_row_matches(llr, 0, ref, tol=1e-8)
        om = 0.9 * om + rng.normal(0, 2)
        phi = ref_wrap(phi + 0.05 * om)
    assert np.count_nonzero(llr.trace[0]) > 1
    assert llr.trace[0].max() == 1.0


def test_inactive_rows_are_untouched():
    rng = np.random.default_rng(11)
    spec = make_spec("critic", 20, 5)
    llr = random_llr(rng, spec, 6, [0, 3, 20, 20, 10, 20])
    active = np.array([True, False, True, False, True, False])
    before = [row_state(llr, b) for b in range(6)]
    x = random_inputs(rng, (6,), 2, spec.wrap)
    llr.update(rng.normal(size=(6, 1)), x, rng.normal(size=(6, 1)), active)
    llr.insert(x, rng.normal(size=(6, 1)), active)
    llr.reset_traces(active)
    for b in np.flatnonzero(~active):
        for a, c in zip(row_state(llr, b), before[b]):
            np.testing.assert_array_equal(a, c)
    for b in np.flatnonzero(active):
        assert llr.fill[b] == min(20, before[b][4] + 2)


def test_stale_query_is_not_reused():
    rng = np.random.default_rng(12)
    spec = make_spec("critic", 20, 5)
    llr = random_llr(rng, spec, 2, [20, 20])
    x = random_inputs(rng, (2,), 2, spec.wrap)
    q = llr.query(x)
    llr.insert(random_inputs(rng, (2,), 2, spec.wrap), np.ones((2, 1)))   # memory changed
    refs = [Ref.from_row(llr, b) for b in range(2)]
    llr.update(np.ones((2, 1)), x, np.zeros((2, 1)), query=q)
    for b in range(2):
        refs[b].update([1.0], x[b], [0.0])
        assert_row_matches(llr, b, refs[b])
    # a query at other points is not reused either
    q = llr.query(x + 0.1)
    refs = [Ref.from_row(llr, b) for b in range(2)]
    llr.update(np.ones((2, 1)), x, np.zeros((2, 1)), query=q)
    for b in range(2):
        refs[b].update([1.0], x[b], [0.0])
        assert_row_matches(llr, b, refs[b])


# --------------------------------------------------------------------------------------------
# Batch invariance
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["actor", "critic", "model"])
def test_batch_of_50_equals_single_rows_bit_for_bit(kind):
    rng = np.random.default_rng(13)
    N, K = 400, 10                                # N ≫ K: the selection prefilter is used
    spec = make_spec(kind, N, K)
    B = 50
    llr = random_llr(rng, spec, B)
    singles = [single_row(llr, b) for b in range(B)]
    for step in range(30):
        x = random_inputs(rng, (B,), spec.in_dim, spec.wrap)
        y = rng.uniform(-5, 5, (B, spec.out_dim))
        err = rng.normal(size=(B, spec.out_dim))
        active = rng.uniform(size=B) < 0.9
        res = llr.query(x)
        llr.update(err, x, y, active, query=res)
        for b in range(B):
            one = singles[b]
            r1 = one.query(x[b:b + 1])
            for name in ("output", "gradient", "count", "status"):
                np.testing.assert_array_equal(getattr(r1, name)[0], getattr(res, name)[b])
            c = int(r1.count[0])
            np.testing.assert_array_equal(r1.neighbours[0, :c], res.neighbours[b, :c])
            np.testing.assert_array_equal(r1.fitted[0, :c], res.fitted[b, :c])
            one.update(err[b:b + 1], x[b:b + 1], y[b:b + 1], active[b:b + 1], query=r1)
            for a, c2 in zip(row_state(one, 0), row_state(llr, b)):
                np.testing.assert_array_equal(a, c2)
