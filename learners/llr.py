"""Batched local linear regression (LLR), the approximator of MLAC and SAC (spec ``mlac.md``).

One memory per experiment, all of them in one set of arrays (batch axis first):

- ``X (B, N, d)`` sample inputs (a view of ``XT (B, d, N)``, the column-major layout the
  distance loops vectorise over), ``Y (B, N, m)`` sample outputs,
- ``score (B, N)`` redundancy scores, ``trace (B, N)`` eligibility traces,
- ``fill (B,)`` the number of samples held, ``last (B,)`` the slot of the last insertion
  (−1 before the first one).

Only the first ``fill[b]`` slots of row b are ever read. Every batched operation loops over the
rows inside one compiled (numba) function; row b reads and writes row b alone, and no result
depends on how many rows there are, so a B = 50 call equals fifty B = 1 calls bit for bit.

Semantics (spec, "LLR approximator"), with the choices the spec leaves open:

Query at q (``LLR.query``):
  1. Empty memory: output 0, gradient 0, no neighbours.
  2. Distance Σ_j |W_j (q_j − x_ij)| (summed over j in order), the difference of every
     wrapping column wrapped to (−π, π] first: one ±2π shift (exact) when that lands in
     (−π, π], else a − 2π·ceil((a − π) / 2π). The map of ``bench.types.wrap_angle`` up to the
     last bit, and valid for queries outside (−π, π] (the critic is queried at the model's
     unwrapped prediction).
  3. The K' = min(fill, K) nearest samples, ordered by (distance, slot): ties go to the lower
     slot. (Found by a scan of the memory or, for large memories of an angle and a second
     input, through a spatial index with the same result: "Spatial index" below.)
  4. Regressors [x_i, 1]; a wrapping column becomes wrap(x_ij − q_j) and the query's coordinate
     0 there (the fit is centred on the query). Non-wrapping columns stay raw. The fit is the
     least-squares solution: when every column varies and none is nearly collinear with the
     others (``_fit_beta``), from the centred normal equations by Cholesky (the unique
     solution, to rounding); otherwise the minimum-norm solution with the semantics of
     ``np.linalg.lstsq`` (singular values ≤ eps·max(K', d+1)·σ_max count as zero), computed by
     Householder QR and a one-sided Jacobi SVD of R written out here (``_lstsq_rows``; LAPACK
     through numba costs more than the whole fit). The process model's saturated actions (a
     constant column) take the second path.
  5. Robust fallback (``robust=True``): q must lie *strictly* inside the axis-aligned bounding
     box of its neighbours' inputs, in the local coordinates of step 4 (wrapping columns as
     wrapped differences to the query, which sits at 0). Otherwise the output is the nearest
     neighbour's output, the gradient 0, and that one sample is the neighbour set. The test
     runs before step 6 (as in libacrl), so one or two samples give the fallback as well.
  6. If K' < d + 1: output 0, gradient 0 (β = 0, as libacrl). Otherwise output [q', 1] β and
     gradient β without the bias row. Centring shifts the angle coordinate only, so the
     gradient is the slope of the local model in the original inputs: ∂ŷ/∂x_j = β_j.

  Besides output and gradient a query returns the neighbour set, each neighbour's local-fit
  value (row i of A β; its own output under the fallback; 0 if K' < d + 1) and its redundancy
  measure s_i: the distance (``score="distance"``) or ‖y_i − ŷ_i‖² (``score="misfit"``; 0 under
  the fallback, where the fit is the sample itself).

Insert (x, y) (``LLR.insert``):
  1. Query at x; every neighbour's output becomes its local-fit value (smoothing). With
     K' < d + 1 the fit is 0, so those neighbours are set to 0, as in libacrl.
  2. Neighbour scores m_i ← c m_i + (1 − c) s_i, c = ``score_decay`` (0.95).
  3. New score: the mean neighbour distance (‖x‖₂ if the memory is empty), or ‖ŷ(x) − y‖².
  4. Slot: the next free one while not full, else the lowest score (lowest slot on ties),
     taken after step 2.
  5. Write x, y, the score, trace 0; ``last`` = slot.

Update (err, x, y) (``LLR.update``), spec steps 1–4:
  1. e ← γλ e (``trace_decay``) on every sample.
  2. Query at x; e_i ← 1 on its neighbours, except slot ``last`` (the previous insertion).
  3. Insert (x, y); the new slot's trace ← 1.
  4. Every sample: y_i ← clip(y_i + (e_i err) α, low, high).

The query at x of steps 2 and 3 is one query (the memory does not change in between). A caller
that already holds the query at x on the current memory may pass it (``query=``): it is reused
only if the memory has not changed since and the points are the same, else it is recomputed.
``query_many`` answers several point sets in one pass over the rows.

Numerics: no BLAS or LAPACK and no reduction over rows, so nothing depends on B; the kernels
are compiled with ``cache=True`` (the first process compiles, later ones load the cache).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numba import njit

from bench import kernels

TWO_PI = 2.0 * np.pi
EPS = float(np.finfo(np.float64).eps)

# Query status per row.
EMPTY = 0
"""No samples in memory: output 0, gradient 0."""
UNDERDETERMINED = 1
"""K' < d + 1 neighbours (and no fallback): output 0, gradient 0."""
FALLBACK = 2
"""Robust fallback: the nearest neighbour's output, gradient 0."""
FIT = 3
"""A local linear fit through K' ≥ d + 1 neighbours."""


# --------------------------------------------------------------------------------------------
# Compiled kernels
# --------------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _wrap(a):
    """Wrap an angle difference to (−π, π]: one ±2π shift (a single rounding) when that lands
    in (−π, π], else a − 2π·ceil((a − π) / 2π). ``bench.types.wrap_angle`` up to rounding."""
    if a > np.pi:
        b = a - TWO_PI
    elif a <= -np.pi:
        b = a + TWO_PI
    else:
        return a
    if -np.pi < b <= np.pi:
        return b
    return a - TWO_PI * np.ceil((a - np.pi) / TWO_PI)


@kernels.row_kernel
def _distances(q, XT, n, W, wrap, dist):
    """dist[i] = Σ_j |W_j (q_j − x_ij)| for i < n, wrapping columns wrapped (query step 2).

    ``XT (d, N)`` holds the inputs column by column, so that the loops vectorise. The fast
    loop shifts a wrapped difference by 2π once (``_wrap``'s first case); if that is not
    enough anywhere (a query far outside (−π, π]) the distances are recomputed with ``_wrap``.
    Two inputs with the second not wrapped (actor and critic: (φ, ω)) take one fused pass
    over the samples; its sum |w_0 a_0| + |w_1 a_1| is the column loop's, term for term, so
    every distance is the same bit for bit (a distance depends on q and x_i alone).
    """
    d = XT.shape[0]
    far = False
    if d == 2 and not wrap[1]:
        q0 = q[0]
        q1 = q[1]
        w0 = W[0]
        w1 = W[1]
        if wrap[0]:
            for i in range(n):
                a = q0 - XT[0, i]
                a = a - TWO_PI if a > np.pi else a
                a = a + TWO_PI if a <= -np.pi else a
                far |= (a > np.pi) | (a <= -np.pi)
                dist[i] = abs(w0 * a) + abs(w1 * (q1 - XT[1, i]))
        else:
            for i in range(n):
                dist[i] = abs(w0 * (q0 - XT[0, i])) + abs(w1 * (q1 - XT[1, i]))
    else:
        for j in range(d):
            qj = q[j]
            wj = W[j]
            if wrap[j]:
                for i in range(n):
                    a = qj - XT[j, i]
                    a = a - TWO_PI if a > np.pi else a
                    a = a + TWO_PI if a <= -np.pi else a
                    far |= (a > np.pi) | (a <= -np.pi)
                    v = abs(wj * a)
                    dist[i] = v if j == 0 else dist[i] + v
            else:
                for i in range(n):
                    v = abs(wj * (qj - XT[j, i]))
                    dist[i] = v if j == 0 else dist[i] + v
    if far:
        for i in range(n):
            s = 0.0
            for j in range(d):
                a = q[j] - XT[j, i]
                s += abs(W[j] * (_wrap(a) if wrap[j] else a))
            dist[i] = s


_BLOCK = 8


@njit(cache=True, inline="always")
def _insert_sorted(meas, nb, pos, di, i):
    """Put (di, i) at position ``pos`` or lower of the ascending list meas/nb, after equals."""
    while pos > 0 and meas[pos - 1] > di:
        meas[pos] = meas[pos - 1]
        nb[pos] = nb[pos - 1]
        pos -= 1
    meas[pos] = di
    nb[pos] = i


@kernels.row_kernel
def _smallest(values, n, kk, meas, nb, bound, first, stride):
    """Insertion-select the kk smallest of the candidates ``values[i] <= bound`` (i < n) in
    index order, by (value, index), into meas/nb; blocks of ``stride`` whose ``first`` entry
    (a lower bound of the block) exceeds ``bound`` are skipped. Returns how many were kept."""
    cnt = 0
    thr = np.inf
    for blk in range(0, n, stride):
        if stride > 1 and not first[blk // stride] <= bound:
            continue
        for i in range(blk, min(n, blk + stride)):
            di = values[i]
            if not di <= bound:
                continue
            if cnt < kk:
                _insert_sorted(meas, nb, cnt, di, i)
                cnt += 1
                if cnt == kk:
                    thr = meas[kk - 1]
            elif di < thr:
                _insert_sorted(meas, nb, kk - 1, di, i)
                thr = meas[kk - 1]
    return cnt


@njit(cache=True)
def _select(dist, n, kk, meas, nb, bmin):
    """``_select_into`` with its own integer scratch."""
    return _select_into(dist, n, kk, meas, nb, bmin,
                        np.empty(n + (n + _BLOCK - 1) // _BLOCK + 1, dtype=np.int64))


@kernels.row_kernel
def _select_into(dist, n, kk, meas, nb, bmin, iwork):
    """The kk nearest (query step 3): the kk smallest of dist[:n] by (distance, index) into
    meas[:kk] / nb[:kk], ascending; returns kk (fewer only if distances are NaN).

    Ties go to the lower index. Prefilter (same result as a full scan): split the samples
    into C = ⌈n/8⌉ strided blocks {c, c + C, …, c + 7C} (their minima are one vectorised
    elementwise pass over 8 contiguous runs), take a bound T with at least kk block minima
    ≤ T (so at least kk distances are ≤ T, and no distance > T can be among the kk nearest),
    narrowed by bisection until at most 1.5·kk blocks qualify. The candidates ≤ T of those
    blocks are gathered without branches, run by run (so in index order), and insertion-
    selected in that order, as the full scan would. ``bmin``: float scratch of C entries;
    ``iwork``: integer scratch of C + n entries.
    """
    C = (n + _BLOCK - 1) // _BLOCK
    if C <= 2 * kk:
        return _smallest(dist, n, kk, meas, nb, np.inf, bmin, 1)
    R = n // C                                 # full runs of C samples (7 or 8)
    for c in range(C):
        bmin[c] = dist[c]
    for r in range(1, R):
        base = r * C
        for c in range(C):
            w = dist[base + c]
            v = bmin[c]
            bmin[c] = w if w < v else v
    rem = n - R * C
    base = R * C
    for c in range(rem):
        w = dist[base + c]
        v = bmin[c]
        bmin[c] = w if w < v else v
    lo = bmin[0]
    hi = bmin[0]
    for i in range(kk):                      # the largest of kk block minima: a valid bound
        hi = bmin[i] if bmin[i] > hi else hi
    for i in range(C):
        lo = bmin[i] if bmin[i] < lo else lo
    c = 0
    for i in range(C):
        c += bmin[i] <= hi
    if c < kk:                               # NaN distances
        return _smallest(dist, n, kk, meas, nb, np.inf, bmin, 1)
    for _ in range(60):
        if c <= kk + kk // 2:
            break
        mid = 0.5 * (lo + hi)
        if not (lo < mid and mid < hi):      # no progress (many equal block minima)
            break
        cm = 0
        for i in range(C):
            cm += bmin[i] <= mid
        if cm >= kk:
            hi = mid
            c = cm
        else:
            lo = mid
    nq = 0                                   # the qualifying blocks, ascending
    for c in range(C):
        iwork[nq] = c
        nq += bmin[c] <= hi
    nc = 0                                   # their candidates, in index order
    for r in range(R + 1):
        base = r * C
        lim = C if r < R else rem
        for t in range(nq):
            c = iwork[t]
            if c >= lim:
                break
            i = base + c
            iwork[C + nc] = i
            nc += dist[i] <= hi
    cnt = 0
    thr = np.inf
    for t in range(nc):
        i = iwork[C + t]
        di = dist[i]
        if cnt < kk:
            _insert_sorted(meas, nb, cnt, di, i)
            cnt += 1
            if cnt == kk:
                thr = meas[kk - 1]
        elif di < thr:
            _insert_sorted(meas, nb, kk - 1, di, i)
            thr = meas[kk - 1]
    return cnt


_ARGMIN_BLOCK = 64
_INT64_MAX = np.int64(0x7FFFFFFFFFFFFFFF)


@kernels.row_kernel
def _argmin(s, n):
    """The first index of the smallest of s[:n] (insert step 4): the first i with s[i] equal
    to the smallest value by ``<`` from s[0] (−0.0 and +0.0 tie; NaN never wins; a NaN in
    s[0] gives 0, what a plain ``<`` scan from slot 0 gives).

    Scores are distances or squared errors, so s[:n] has no sign bit set (no negative value,
    no −0.0, no negative NaN) in practice; then the IEEE bit patterns as int64 are in the
    floats' order with positive NaNs above +inf, and a vectorised integer minimum and search
    give the same slot (s[0] not NaN: the smallest pattern is a number, and only its own
    pattern equals it). Otherwise, ``_argmin_scan``."""
    bits = s.view(np.int64)
    low = bits[0]
    for i in range(n):
        v = bits[i]
        low = v if v < low else low
    if low < 0 or s[0] != s[0]:
        return _argmin_scan(s, n)
    # The first block holding low: every pattern is ≥ low ≥ 0, so each x ^ low is ≥ 0 and is
    # 0 only where x = low; a minimum of those vectorises where a search for equality does not
    # (about twice as fast over 2,000 scores).
    full = n // _ARGMIN_BLOCK
    for blk in range(full):
        i = blk * _ARGMIN_BLOCK
        acc = _INT64_MAX
        for j in range(i, i + _ARGMIN_BLOCK):
            x = bits[j] ^ low
            acc = x if x < acc else acc
        if acc == 0:
            for j in range(i, i + _ARGMIN_BLOCK):
                if bits[j] == low:
                    return j
    for i in range(full * _ARGMIN_BLOCK, n):
        if bits[i] == low:
            return i
    return 0    # not reached: bits[:n] holds low


@kernels.row_kernel
def _argmin_scan(s, n):
    """``_argmin`` by float comparisons, for any s.

    Two passes with four lanes in scalar variables (lanes in an array would be reloaded every
    step, as the array may alias s): the lanes' minima, then the first block holding one."""
    full = n // 4
    f = s[0]
    m0 = f
    m1 = f
    m2 = f
    m3 = f
    for blk in range(full):
        i = blk * 4
        v0 = s[i]
        v1 = s[i + 1]
        v2 = s[i + 2]
        v3 = s[i + 3]
        m0 = v0 if v0 < m0 else m0
        m1 = v1 if v1 < m1 else m1
        m2 = v2 if v2 < m2 else m2
        m3 = v3 if v3 < m3 else m3
    lowest = m0
    lowest = m1 if m1 < lowest else lowest
    lowest = m2 if m2 < lowest else lowest
    lowest = m3 if m3 < lowest else lowest
    for i in range(full * 4, n):
        lowest = s[i] if s[i] < lowest else lowest
    for blk in range(full):
        i = blk * 4
        if (s[i] == lowest) | (s[i + 1] == lowest) | (s[i + 2] == lowest) | (s[i + 3] == lowest):
            for j in range(i, i + 4):
                if s[j] == lowest:
                    return j
    for i in range(full * 4, n):
        if s[i] == lowest:
            return i
    return 0    # lowest is NaN: s[0] is


@kernels.row_kernel
def _lstsq_rows(A, Yk, k, p, m, Aw, Rw, Vw, beta):
    """Minimum-norm least squares β (p, m) of A[:k, :p] β ≈ Yk[:k, :m], like ``np.linalg.lstsq``.

    Householder QR of A (a copy in ``Aw``; Yk is transformed in place), then a one-sided Jacobi
    SVD R V = U Σ of the p × p factor R; singular values σ ≤ eps·max(k, p)·σ_max are dropped
    (numpy's default ``rcond``), β = Σ_{σ_j kept} v_j (R v_j)ᵀ(Qᵀy)_{:p} / σ_j².
    Needs k ≥ p. Writes only the scratch arrays and ``beta``.
    """
    for i in range(k):
        for j in range(p):
            Aw[i, j] = A[i, j]
    # Householder QR: A = Q R, Yk ← Qᵀ Yk.
    for j in range(p):
        s = 0.0
        for i in range(j, k):
            s += Aw[i, j] * Aw[i, j]
        if s == 0.0:
            continue
        nrm = np.sqrt(s)
        a0 = Aw[j, j]
        alpha = -nrm if a0 >= 0.0 else nrm
        Aw[j, j] = a0 - alpha                   # v = x − α e1, stored in column j
        vtv = 2.0 * nrm * (nrm + abs(a0))       # vᵀv
        for c in range(j + 1, p):
            t = 0.0
            for i in range(j, k):
                t += Aw[i, j] * Aw[i, c]
            f = 2.0 * t / vtv
            for i in range(j, k):
                Aw[i, c] -= f * Aw[i, j]
        for o in range(m):
            t = 0.0
            for i in range(j, k):
                t += Aw[i, j] * Yk[i, o]
            f = 2.0 * t / vtv
            for i in range(j, k):
                Yk[i, o] -= f * Aw[i, j]
        Aw[j, j] = alpha
    for r in range(p):
        for c in range(p):
            Rw[r, c] = Aw[r, c] if c >= r else 0.0
            Vw[r, c] = 1.0 if r == c else 0.0
    # One-sided Jacobi (Hestenes): rotate column pairs of R until they are orthogonal.
    for _sweep in range(60):
        rotated = False
        for a in range(p - 1):
            for b in range(a + 1, p):
                saa = 0.0
                sbb = 0.0
                sab = 0.0
                for i in range(p):
                    saa += Rw[i, a] * Rw[i, a]
                    sbb += Rw[i, b] * Rw[i, b]
                    sab += Rw[i, a] * Rw[i, b]
                if sab == 0.0 or abs(sab) <= EPS * np.sqrt(saa * sbb):
                    continue
                rotated = True
                zeta = (sbb - saa) / (2.0 * sab)
                if abs(zeta) > 1e150:
                    t = 0.5 / zeta
                else:
                    t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / np.sqrt(1.0 + t * t)
                sn = cs * t
                for i in range(p):
                    ra = Rw[i, a]
                    rb = Rw[i, b]
                    Rw[i, a] = cs * ra - sn * rb
                    Rw[i, b] = sn * ra + cs * rb
                    va = Vw[i, a]
                    vb = Vw[i, b]
                    Vw[i, a] = cs * va - sn * vb
                    Vw[i, b] = sn * va + cs * vb
        if not rotated:
            break
    smax = 0.0
    for j in range(p):
        s2 = 0.0
        for i in range(p):
            s2 += Rw[i, j] * Rw[i, j]
        smax = max(smax, np.sqrt(s2))
    tol = EPS * max(k, p) * smax
    for r in range(p):
        for o in range(m):
            beta[r, o] = 0.0
    for j in range(p):
        s2 = 0.0
        for i in range(p):
            s2 += Rw[i, j] * Rw[i, j]
        if not np.sqrt(s2) > tol:
            continue
        for o in range(m):
            t = 0.0
            for i in range(p):
                t += Rw[i, j] * Yk[i, o]
            f = t / s2
            for r in range(p):
                beta[r, o] += f * Vw[r, j]


_SPREAD = 1e-12
"""The normal-equation fit needs every regressor column to vary: its centred sum of squares
above this fraction of its raw one (a spread above 1e-6 of its root mean square)."""
_PIVOT = 1e-6
"""… and no column nearly a combination of the earlier ones: each Cholesky pivot of the
centred Gram matrix above this fraction of its diagonal entry (the share of the column's
variance the earlier columns leave unexplained). The correlation matrix's condition number is
then below about d/_PIVOT, so β's rounding error stays far below 1e-9 of its size."""


@kernels.row_kernel
def _fit_beta_21(A, Yk, k, p, m, Aw, Rw, Vw, beta):
    """``_fit_beta`` for two slope columns and one output (the actor and critic), its sums
    in two passes over the rows instead of nine: each sum takes the same terms in the same
    order, and the Cholesky steps are the general loops' written out, so β is the same bit
    for bit (``tests/learners/test_llr.py``)."""
    inv_k = 1.0 / k
    s0 = 0.0
    s1 = 0.0
    sy = 0.0
    for t in range(k):
        s0 += A[t, 0]
        s1 += A[t, 1]
        sy += Yk[t, 0]
    c0 = s0 * inv_k
    c1 = s1 * inv_k
    cy = sy * inv_k
    g00 = 0.0
    g10 = 0.0
    g11 = 0.0
    raw0 = 0.0
    raw1 = 0.0
    b0 = 0.0
    b1 = 0.0
    for t in range(k):
        a0 = A[t, 0]
        a1 = A[t, 1]
        e0 = a0 - c0
        e1 = a1 - c1
        ey = Yk[t, 0] - cy
        g00 += e0 * e0
        g10 += e1 * e0
        g11 += e1 * e1
        raw0 += a0 * a0
        raw1 += a1 * a1
        b0 += e0 * ey
        b1 += e1 * ey
    ok = (g00 > _SPREAD * raw0 and raw0 < np.inf and g11 > _SPREAD * raw1 and raw1 < np.inf
          and np.isfinite(b0) and np.isfinite(b1))
    if ok:
        ok = g00 > _PIVOT * g00
    if ok:
        l00 = np.sqrt(g00)
        l10 = g10 / l00
        v = g11
        v -= l10 * l10
        ok = v > _PIVOT * g11
    if not ok:
        _lstsq_rows(A, Yk, k, p, m, Aw, Rw, Vw, beta)
        return
    l11 = np.sqrt(v)
    z0 = b0 / l00
    w = b1
    w -= l10 * z0
    z1 = w / l11
    beta1 = z1 / l11
    w = z0
    w -= l10 * beta1
    beta0 = w / l00
    beta[0, 0] = beta0
    beta[1, 0] = beta1
    w = cy
    w -= c0 * beta0
    w -= c1 * beta1
    beta[2, 0] = w


@kernels.row_kernel
def _fit_beta(A, Yk, k, p, m, Aw, Rw, Vw, beta, cen):
    """β (p, m) of the least-squares fit A[:k, :p] β ≈ Yk[:k, :m], A's last column all ones.

    Well-conditioned fits: centred normal equations, G β_s = c with G = Σ (a_t − ā)(a_t − ā)ᵀ
    and c = Σ (a_t − ā)(y_t − ȳ) over the d = p − 1 slope columns, solved by Cholesky; the
    intercept β_d = ȳ − āᵀβ_s (the unique least-squares solution, to rounding). Any column
    with (almost) no spread (``_SPREAD``), any collinearity (``_PIVOT``) or a non-finite value
    takes ``_lstsq_rows`` (QR + SVD, the minimum-norm solution of ``np.linalg.lstsq``), so
    rank-deficient fits are those of numpy's rule exactly. ``cen`` (p − 1 + m,): the means.
    """
    if p == 3 and m == 1:
        _fit_beta_21(A, Yk, k, p, m, Aw, Rw, Vw, beta)
    else:
        _fit_beta_any(A, Yk, k, p, m, Aw, Rw, Vw, beta, cen)


@kernels.row_kernel
def _fit_beta_any(A, Yk, k, p, m, Aw, Rw, Vw, beta, cen):
    """``_fit_beta`` for any shape: the sums column by column."""
    d = p - 1
    inv_k = 1.0 / k
    for j in range(d):
        s = 0.0
        for t in range(k):
            s += A[t, j]
        cen[j] = s * inv_k
    for o in range(m):
        s = 0.0
        for t in range(k):
            s += Yk[t, o]
        cen[d + o] = s * inv_k
    ok = True
    for a in range(d):
        ca = cen[a]
        for b in range(a + 1):
            cb = cen[b]
            s = 0.0
            for t in range(k):
                s += (A[t, a] - ca) * (A[t, b] - cb)
            Rw[a, b] = s
        raw = 0.0
        for t in range(k):
            raw += A[t, a] * A[t, a]
        if not (Rw[a, a] > _SPREAD * raw and raw < np.inf):
            ok = False
            break
        for o in range(m):
            co = cen[d + o]
            s = 0.0
            for t in range(k):
                s += (A[t, a] - ca) * (Yk[t, o] - co)
            if not np.isfinite(s):
                ok = False
            beta[a, o] = s
    if ok:
        # Cholesky G = L Lᵀ (L in Vw's lower triangle).
        for j in range(d):
            v = Rw[j, j]
            for i in range(j):
                v -= Vw[j, i] * Vw[j, i]
            if not v > _PIVOT * Rw[j, j]:
                ok = False
                break
            ljj = np.sqrt(v)
            Vw[j, j] = ljj
            for r in range(j + 1, d):
                w = Rw[r, j]
                for i in range(j):
                    w -= Vw[r, i] * Vw[j, i]
                Vw[r, j] = w / ljj
    if not ok:
        _lstsq_rows(A, Yk, k, p, m, Aw, Rw, Vw, beta)
        return
    for o in range(m):
        for j in range(d):                      # L z = c
            w = beta[j, o]
            for i in range(j):
                w -= Vw[j, i] * beta[i, o]
            beta[j, o] = w / Vw[j, j]
        for j in range(d - 1, -1, -1):          # Lᵀ β_s = z
            w = beta[j, o]
            for i in range(j + 1, d):
                w -= Vw[i, j] * beta[i, o]
            beta[j, o] = w / Vw[j, j]
        w = cen[d + o]
        for j in range(d):
            w -= cen[j] * beta[j, o]
        beta[d, o] = w


@njit(cache=True, inline="always")
def _scratch(work, iwork, N, K, d, m):
    """The scratch tuple of one row's query: views into the flat float scratch ``work``
    (``_scratch_size`` long): distances (N,), block minima, regressors A and Yk, the QR/SVD
    work arrays, β, q'; the integer scratch ``iwork`` (``_iscratch_size`` long: the
    selection's, then two flags, ``_HAVE_DIST`` and ``_HAVE_FIT``); and the neighbours' outputs
    of the last fit (``_fit_row``'s reuse of β)."""
    p = d + 1
    kk = max(K, p)
    o1 = N
    o2 = o1 + (N + _BLOCK - 1) // _BLOCK
    o3 = o2 + kk * p
    o4 = o3 + kk * m
    o5 = o4 + kk * p
    o6 = o5 + p * p
    o7 = o6 + p * p
    o8 = o7 + p * m
    return (work[:o1], work[o1:o2], work[o2:o3].reshape((kk, p)),
            work[o3:o4].reshape((kk, m)), work[o4:o5].reshape((kk, p)),
            work[o5:o6].reshape((p, p)), work[o6:o7].reshape((p, p)),
            work[o7:o8].reshape((p, m)), work[o8:o8 + d], iwork,
            work[o8 + d:o8 + d + kk * m].reshape((kk, m)),
            work[o8 + d + kk * m:o8 + d + kk * m + d + m])


def _scratch_size(N: int, K: int, d: int, m: int) -> int:
    p = d + 1
    kk = max(K, p)
    return (N + (N + _BLOCK - 1) // _BLOCK + 2 * kk * p + 2 * kk * m + 2 * p * p + p * m + 2 * d
            + m)


def _iscratch_size(N: int) -> int:
    return N + (N + _BLOCK - 1) // _BLOCK + 2


_HAVE_DIST = 1
"""iwork[len − 1]: 1 if the scratch's distances are those of its last query (a scan)."""
_HAVE_FIT = 2
"""iwork[len − 2]: 1 if A, the neighbours' outputs and β in the scratch are one fit's."""


@njit(cache=True)
def _new_scratch(N, K, d, m):
    """A fresh scratch tuple (``_scratch`` of zeroed arrays of the sizes above)."""
    p = d + 1
    kk = max(K, p)
    size = (N + (N + _BLOCK - 1) // _BLOCK + 2 * kk * p + 2 * kk * m + 2 * p * p + p * m
            + 2 * d + m)
    return _scratch(np.zeros(size), np.zeros(N + (N + _BLOCK - 1) // _BLOCK + 2,
                                             dtype=np.int64), N, K, d, m)


@njit(cache=True, inline="always")
def _distance_one(q, XT, i, W, wrap):
    """Sample i's distance to q, as ``_distances`` stores it (its recomputation formula;
    every path of ``_distances`` gives this value for every sample)."""
    s = 0.0
    for j in range(XT.shape[0]):
        a = q[j] - XT[j, i]
        s += abs(W[j] * (_wrap(a) if wrap[j] else a))
    return s


# --------------------------------------------------------------------------------------------
# Spatial index: a grid of cells over (angle, coordinate), kept up to date by every insertion
# --------------------------------------------------------------------------------------------
#
# For the actor's and critic's inputs (φ wrapped, ω not) a query need not scan all N samples.
# The weighted inputs (W_0 φ, W_1 ω) are binned into square cells of side h = 2π W_0 / G_U: G_U
# columns around the circle, G_V rows of ω (the outermost rows also hold everything beyond
# them). Each cell is a doubly linked list of slots. A query visits the cells ring by ring
# around its own (ring r: Chebyshev cell distance r, columns circular), skips a cell whose box
# lies further from q than the K-th distance found so far, and keeps the K smallest (distance,
# slot) pairs it meets; after ring r every sample not yet met lies at least r·h away (r whole
# cells in between), so once the K-th distance is below that (bounds taken with a margin far
# above rounding) no other sample can be among the K nearest or tie with the K-th: the result
# is exactly the full scan's, distance for distance (``_distance_one``, the value the scan
# stores) and slot for slot (``tests/learners/test_llr_index.py``). Rows with a non-finite
# input, non-finite queries, small memories and queries whose neighbours lie beyond
# ``_MAX_RING`` rings (sparse regions) take the full scan.
#
# ``ix (L,)`` int64 per row: [state, G_U, G_V, the largest ring], then the cells' first slots
# (−1: empty), then per slot the next and previous slot of its cell's list and its cell.

_IX_OFF = 0
"""No index: every query scans (inputs not (angle, coordinate), a small memory, or a
non-finite sample)."""
_IX_ON = 1
"""The index holds every one of the n samples."""
_IX_BUILD = 2
"""To be built from the n samples at the next query (a new or emptied memory, or one whose
arrays were written directly: ``LLR.reindex``)."""
_IX_HEAD = 4
_GRID_U = 64
"""Columns around the circle."""
_GRID_V = 64
"""Rows of the second input (its weighted range ±(G_V / 2)·h, beyond that the outer rows)."""
_MAX_RING = 16
"""A query whose neighbours lie further out (a sparse region) scans instead: the rings'
cells would cost more than the scan."""
_INDEX_MIN_N = 512
"""Memories of fewer samples are scanned (the scan is then as fast)."""
_RING_MARGIN = 1.0 - 1e-9
_LB_SLACK = 1e-12
"""A lower bound b (a cell's, or a ring's r·h) is used as b·_RING_MARGIN − _LB_SLACK: far
more than the rounding of the inputs' cell coordinates and of the distances."""


def index_size(N: int, d: int, wrap: tuple[bool, ...], weights: tuple[float, ...]) -> int:
    """Length of one row's index (``_IX_HEAD`` only if the memory is not indexed)."""
    if indexable(N, d, wrap, weights):
        return _IX_HEAD + _GRID_U * _GRID_V + 3 * N
    return _IX_HEAD


def indexable(N: int, d: int, wrap: tuple[bool, ...], weights: tuple[float, ...]) -> bool:
    """Whether a memory gets the spatial index: two inputs, the first an angle and the second
    not, both weights finite and positive, and N ≥ ``_INDEX_MIN_N``."""
    return (d == 2 and tuple(bool(w) for w in wrap) == (True, False) and N >= _INDEX_MIN_N
            and all(np.isfinite(w) and w > 0 for w in weights))


@njit(cache=True, inline="always")
def _position(x0, x1, W, GU, GV):
    """Input (x0, x1) in cell units: (column, row) coordinates, the column in [0, G_U]
    (x0 wrapped), the row not clamped. Both inputs finite."""
    pu = (_wrap(x0) + np.pi) * (GU / TWO_PI)
    pv = W[1] * x1 / (W[0] * TWO_PI / GU) + (GV // 2)
    return pu, pv


@njit(cache=True, inline="always")
def _clamp_cell(p, G):
    c = np.floor(p)
    return int(0.0 if c < 0.0 else (G - 1.0 if c > G - 1.0 else c))


@njit(cache=True, inline="always")
def _cell(x0, x1, W, GU, GV):
    """The flat cell (column·G_V + row) of input (x0, x1); both finite. The outermost rows
    hold everything beyond them."""
    pu, pv = _position(x0, x1, W, GU, GV)
    return _clamp_cell(pu, GU) * GV + _clamp_cell(pv, GV)


@njit(cache=True, inline="always")
def _unlink(ix, N, C, slot):
    H = _IX_HEAD
    c = ix[H + C + 2 * N + slot]
    nx = ix[H + C + slot]
    pv = ix[H + C + N + slot]
    if pv >= 0:
        ix[H + C + pv] = nx
    else:
        ix[H + c] = nx
    if nx >= 0:
        ix[H + C + N + nx] = pv


@njit(cache=True, inline="always")
def _link(ix, N, C, slot, c):
    H = _IX_HEAD
    nx = ix[H + c]
    ix[H + C + slot] = nx
    ix[H + C + N + slot] = -1
    if nx >= 0:
        ix[H + C + N + nx] = slot
    ix[H + c] = slot
    ix[H + C + 2 * N + slot] = c


@kernels.row_kernel
def _index_build(ix, XT, n, W):
    """Index the n samples (state ``_IX_ON``), or switch the index off if one is not finite."""
    N = XT.shape[1]
    GU, GV = ix[1], ix[2]
    C = GU * GV
    for c in range(C):
        ix[_IX_HEAD + c] = -1
    for i in range(n):
        if not (np.isfinite(XT[0, i]) and np.isfinite(XT[1, i])):
            ix[0] = _IX_OFF
            return
        _link(ix, N, C, i, _cell(XT[0, i], XT[1, i], W, GU, GV))
    ix[0] = _IX_ON


@kernels.row_kernel
def _index_insert(ix, XT, slot, replaced, W):
    """Keep the index up to date after ``XT[:, slot]`` was written (``replaced``: the slot held
    a sample before)."""
    if ix[0] != _IX_ON:
        return
    N = XT.shape[1]
    GU, GV = ix[1], ix[2]
    C = GU * GV
    if replaced:
        _unlink(ix, N, C, slot)
    if not (np.isfinite(XT[0, slot]) and np.isfinite(XT[1, slot])):
        ix[0] = _IX_OFF
        return
    _link(ix, N, C, slot, _cell(XT[0, slot], XT[1, slot], W, GU, GV))


@njit(cache=True, inline="always")
def _index_usable(ix, XT, n, K, q, W):
    """Whether this query takes the index (building it first if it is due)."""
    if ix.shape[0] <= _IX_HEAD or ix[0] == _IX_OFF or n < _INDEX_MIN_N or n < 4 * K:
        return False
    if not (np.isfinite(q[0]) and np.isfinite(q[1])):
        return False
    if ix[0] == _IX_BUILD:
        _index_build(ix, XT, n, W)
    return ix[0] == _IX_ON


@njit(cache=True, inline="always")
def _gap(p, c, lo_open, hi_open):
    """Distance in cell units from coordinate p to cell c's interval [c, c + 1) (extended to
    −∞ / +∞ when ``lo_open`` / ``hi_open``: the outermost rows)."""
    below = 0.0 if lo_open else c - p
    above = 0.0 if hi_open else p - (c + 1.0)
    g = below if below > above else above
    return g if g > 0.0 else 0.0


@kernels.row_kernel
def _index_select(ix, XT, q, W, wrap, kk, meas, nb):
    """The kk nearest by (distance, slot) through the index (see above); returns kk, or −1 if
    the rings would wrap around the circle (the caller then scans).

    Ring by ring around q's cell; within a ring, a cell whose lower bound (the distance from
    q to the cell's box, in the metric) exceeds the K-th distance found so far is skipped."""
    GU, GV = ix[1], ix[2]
    C = GU * GV
    H = _IX_HEAD
    h = W[0] * TWO_PI / GU
    pu, pv = _position(q[0], q[1], W, GU, GV)
    u0 = _clamp_cell(pu, GU)
    v0 = _clamp_cell(pv, GV)
    q0 = q[0]
    q1 = q[1]
    w0 = W[0]
    w1 = W[1]
    cnt = 0
    r = 0
    while True:
        if r > ix[3] or 2 * r + 1 > GU:
            return -1
        for du in range(-r, r + 1):
            gu = _gap(pu, u0 + du, False, False)      # the short way round: |du| < G_U / 2
            u = u0 + du
            u = u + GU if u < 0 else (u - GU if u >= GU else u)
            full = du == -r or du == r
            dv = -r
            while dv <= r:
                v = v0 + dv
                if 0 <= v < GV:
                    lb = (gu + _gap(pv, v, v == 0, v == GV - 1)) * h
                    if cnt < kk or lb * _RING_MARGIN - _LB_SLACK <= meas[kk - 1]:
                        i = ix[H + u * GV + v]
                        while i >= 0:
                            # _distance_one for (φ wrapped, ω): 0 + a = a, so the same bits
                            di = abs(w0 * _wrap(q0 - XT[0, i])) + abs(w1 * (q1 - XT[1, i]))
                            if cnt < kk:
                                pos = cnt
                                cnt += 1
                            elif di < meas[kk - 1] or (di == meas[kk - 1] and i < nb[kk - 1]):
                                pos = kk - 1
                            else:
                                i = ix[H + C + i]
                                continue
                            while pos > 0 and (meas[pos - 1] > di
                                               or (meas[pos - 1] == di and nb[pos - 1] > i)):
                                meas[pos] = meas[pos - 1]
                                nb[pos] = nb[pos - 1]
                                pos -= 1
                            meas[pos] = di
                            nb[pos] = i
                            i = ix[H + C + i]
                dv = dv + 1 if full or dv == r else r
        # Every sample not met lies in ring r + 1 or beyond: at least r·h away.
        if cnt == kk and r * h * _RING_MARGIN - _LB_SLACK > meas[kk - 1]:
            return cnt
        r += 1


@kernels.row_kernel
def _query_row(XT, ix, Y, n, q, W, wrap, robust, misfit, K, out_y, out_grad, nb, fit, meas,
               sc):
    """Query one memory (inputs XT (d, N), its index ``ix``, outputs Y (N, m), n samples) at
    q (d,); returns (count, status).

    Writes output ``out_y (m,)``, gradient ``out_grad (d, m)``, and for the ``count`` neighbours
    their slots ``nb``, local-fit values ``fit (K, m)`` and measures ``meas``; ``sc`` is the
    scratch tuple of ``_scratch`` (made once per batch or per row run, not per query).
    """
    cnt, status, _sel = _query_row_spare(XT, ix, Y, n, q, W, wrap, robust, misfit, K, 0,
                                         out_y, out_grad, nb, fit, meas, sc)
    return cnt, status


@kernels.row_kernel
def _query_row_spare(XT, ix, Y, n, q, W, wrap, robust, misfit, K, spare, out_y, out_grad, nb,
                     fit, meas, sc):
    """``_query_row`` that also selects the ``spare`` next nearest: ``nb``/``meas`` (K + spare
    long) hold the sel = min(n, K + spare) nearest by (distance, slot) on return (their
    distances, beyond the first K if ``misfit``), and the fit is that of the first K, the K
    nearest. Returns (count, status, sel); ``_requery_row`` takes the list."""
    d = XT.shape[0]
    m = Y.shape[1]
    dist, bmin, iwork = sc[0], sc[1], sc[9]
    for o in range(m):
        out_y[o] = 0.0
        for j in range(d):
            out_grad[j, o] = 0.0
    if n == 0:                                            # step 1
        return 0, EMPTY, 0
    kk = min(n, K)
    ks = min(n, K + spare)
    if _index_usable(ix, XT, n, K, q, W):                 # steps 2–3 through the index
        c = _index_select(ix, XT, q, W, wrap, ks, meas, nb)
        if c >= 0:
            iwork[iwork.shape[0] - _HAVE_DIST] = 0                 # ``dist`` is not this query's
            cnt, status = _fit_row(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb,
                                   fit, meas, sc)
            return cnt, status, c
    # Step 2: weighted L1 distances.
    _distances(q, XT, n, W, wrap, dist)
    # Step 3: the K' nearest by (distance, slot) (fewer only for NaN distances).
    ks = _select_into(dist, n, ks, meas, nb, bmin, iwork)
    iwork[iwork.shape[0] - _HAVE_DIST] = 1
    cnt, status = _fit_row(XT, Y, min(ks, kk), q, wrap, robust, misfit, out_y, out_grad, nb,
                           fit, meas, sc)
    return cnt, status, ks


@kernels.row_kernel
def _requery_row(XT, ix, Y, n, q, W, wrap, robust, misfit, K, out_y, out_grad, nb, fit, meas,
                 sc, prev_n, slot, prev_sel):
    """``_query_row`` at the point of the previous query on this scratch, after one insertion
    (into ``slot``; the memory held ``prev_n`` samples then, n now): the same results, with
    the previous neighbour list (``nb``/``meas`` on entry: that query's ``prev_sel`` nearest
    and their distances, a distance-scored memory) and distances (``sc``) brought up to date
    instead of recomputed.

    Only sample ``slot`` moved, so its distance is recomputed. If the previous query kept a
    spare (prev_sel = K + 1 ≤ prev_n, ``_query_row_spare``), the K nearest of the samples
    that did not move are its list without ``slot`` (the spare fills the gap, or is dropped),
    and (d_slot, slot) is merged in by (distance, slot). Without a spare: if ``slot`` was not
    among the K' = K nearest, the same merge into the K nearest; otherwise (or while K'
    grows, prev_n < K) the neighbours are selected afresh: from the distances, or by a fresh
    ``_query_row`` if the query takes the index or the scratch holds no distances (the
    previous query took the index)."""
    d = XT.shape[0]
    m = Y.shape[1]
    dist, bmin = sc[0], sc[1]
    iwork = sc[9]
    have_dist = iwork[iwork.shape[0] - _HAVE_DIST] == 1
    ds = _distance_one(q, XT, slot, W, wrap)
    kk = min(n, K)
    merge = True                     # (d_slot, slot) into the K nearest of the unmoved samples
    if prev_sel > K and prev_n > K:
        last = K
        for t in range(K + 1):
            if nb[t] == slot:
                last = t
        for t in range(last, K):
            nb[t] = nb[t + 1]
            meas[t] = meas[t + 1]
    else:
        listed = False
        if prev_n >= K:
            for t in range(kk):
                listed |= nb[t] == slot
        if prev_n < K or listed:
            if not have_dist or _index_usable(ix, XT, n, K, q, W):
                return _query_row(XT, ix, Y, n, q, W, wrap, robust, misfit, K, out_y, out_grad,
                                  nb, fit, meas, sc)
            dist[slot] = ds
            kk = _select_into(dist, n, kk, meas, nb, bmin, iwork)
            merge = False
    if merge:
        if have_dist:
            dist[slot] = ds
        if ds < meas[kk - 1] or (ds == meas[kk - 1] and slot < nb[kk - 1]):
            pos = kk - 1
            while pos > 0 and (meas[pos - 1] > ds or (meas[pos - 1] == ds and nb[pos - 1] > slot)):
                meas[pos] = meas[pos - 1]
                nb[pos] = nb[pos - 1]
                pos -= 1
            meas[pos] = ds
            nb[pos] = slot
    for o in range(m):
        out_y[o] = 0.0
        for j in range(d):
            out_grad[j, o] = 0.0
    return _fit_row(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit, meas, sc)


@njit(cache=True, inline="always")
def _same_bits(a, b):
    """a and b are the same float, bit for bit (NaN never: a fit through NaN is redone)."""
    return a == b and (a != 0.0 or np.copysign(1.0, a) == np.copysign(1.0, b))


@kernels.row_kernel
def _fit_row(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit, meas, sc):
    """Query steps 4–6 given the kk nearest (``nb``, ``meas``); returns (count, status).
    ``out_y``/``out_grad`` are zero on entry.

    β depends on the regressors A and the neighbours' outputs alone; if both equal those of
    the last fit on this scratch bit for bit (the process model's two queries at (x, u_pol)
    and (x, u) with the same neighbours: the centring moves the angle only), that fit's β is
    used as it is rather than computed again (the same inputs give the same bits)."""
    if XT.shape[0] == 2 and Y.shape[1] == 1:
        return _fit_row_21(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit,
                           meas, sc)
    return _fit_row_any(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit, meas,
                        sc)


@kernels.row_kernel
def _fit_row_21(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit, meas, sc):
    """``_fit_row`` for two inputs and one output (the actor and critic): the general loops
    written out, the regressors and their bounding box in one pass; the same operations in
    the same order, so the same bits (``tests/learners/test_llr.py``)."""
    A, Yk, Aw, Rw, Vw, beta, qloc, iwork, Y0 = (sc[2], sc[3], sc[4], sc[5], sc[6], sc[7],
                                                sc[8], sc[9], sc[10])
    flag = iwork.shape[0] - _HAVE_FIT
    same = iwork[flag] == kk + 1
    iwork[flag] = 0
    wrap0 = wrap[0]
    wrap1 = wrap[1]
    q0 = q[0]
    q1 = q[1]
    ql0 = 0.0 if wrap0 else q0
    ql1 = 0.0 if wrap1 else q1
    qloc[0] = ql0
    qloc[1] = ql1
    lo0 = 0.0
    hi0 = 0.0
    lo1 = 0.0
    hi1 = 0.0
    for t in range(kk):                                   # step 4
        i = nb[t]
        v0 = _wrap(XT[0, i] - q0) if wrap0 else XT[0, i]
        v1 = _wrap(XT[1, i] - q1) if wrap1 else XT[1, i]
        same = same and _same_bits(A[t, 0], v0) and _same_bits(A[t, 1], v1)
        A[t, 0] = v0
        A[t, 1] = v1
        A[t, 2] = 1.0
        if t == 0:
            lo0 = v0
            hi0 = v0
            lo1 = v1
            hi1 = v1
        else:
            lo0 = min(lo0, v0)
            hi0 = max(hi0, v0)
            lo1 = min(lo1, v1)
            hi1 = max(hi1, v1)
    if robust and not (lo0 < ql0 and ql0 < hi0 and lo1 < ql1 and ql1 < hi1):   # step 5
        i = nb[0]
        out_y[0] = Y[i, 0]
        fit[0, 0] = Y[i, 0]
        if misfit:
            meas[0] = 0.0
        return 1, FALLBACK
    if kk < 3:                                            # step 6
        for t in range(kk):
            s = 0.0
            fit[t, 0] = 0.0
            s += Y[nb[t], 0] * Y[nb[t], 0]
            if misfit:
                meas[t] = s
        return kk, UNDERDETERMINED
    for t in range(kk):
        v = Y[nb[t], 0]
        same = same and _same_bits(Y0[t, 0], v)
        Y0[t, 0] = v
        Yk[t, 0] = v
    if not same:
        _fit_beta_21(A, Yk, kk, 3, 1, Aw, Rw, Vw, beta)
    iwork[flag] = kk + 1
    b0 = beta[0, 0]
    b1 = beta[1, 0]
    b2 = beta[2, 0]
    s = 0.0
    s += ql0 * b0
    s += ql1 * b1
    out_grad[0, 0] = b0
    out_grad[1, 0] = b1
    out_y[0] = s + b2
    for t in range(kk):
        s = 0.0
        s += A[t, 0] * b0
        s += A[t, 1] * b1
        s += b2
        fit[t, 0] = s
        r = Y0[t, 0] - s
        e = 0.0
        e += r * r
        if misfit:
            meas[t] = e
    return kk, FIT


@kernels.row_kernel
def _fit_row_any(XT, Y, kk, q, wrap, robust, misfit, out_y, out_grad, nb, fit, meas, sc):
    """``_fit_row`` for any shape."""
    d = XT.shape[0]
    m = Y.shape[1]
    p = d + 1
    A, Yk, Aw, Rw, Vw, beta, qloc, iwork, Y0, cen = (sc[2], sc[3], sc[4], sc[5], sc[6], sc[7],
                                                     sc[8], sc[9], sc[10], sc[11])
    flag = iwork.shape[0] - _HAVE_FIT
    same = iwork[flag] == kk + 1
    iwork[flag] = 0
    # Step 4: local (centred) regressors.
    for j in range(d):
        qloc[j] = 0.0 if wrap[j] else q[j]
    for t in range(kk):
        i = nb[t]
        for j in range(d):
            v = _wrap(XT[j, i] - q[j]) if wrap[j] else XT[j, i]
            same = same and _same_bits(A[t, j], v)
            A[t, j] = v
        A[t, d] = 1.0
    # Step 5: robust fallback unless q is strictly inside the neighbours' bounding box.
    if robust:
        inside = True
        for j in range(d):
            lo = A[0, j]
            hi = A[0, j]
            for t in range(1, kk):
                lo = min(lo, A[t, j])
                hi = max(hi, A[t, j])
            if not (lo < qloc[j] and qloc[j] < hi):
                inside = False
                break
        if not inside:
            i = nb[0]
            for o in range(m):
                out_y[o] = Y[i, o]
                fit[0, o] = Y[i, o]
            if misfit:
                meas[0] = 0.0
            return 1, FALLBACK
    # Step 6: too few neighbours for a fit.
    if kk < p:
        for t in range(kk):
            s = 0.0
            for o in range(m):
                fit[t, o] = 0.0
                s += Y[nb[t], o] * Y[nb[t], o]
            if misfit:
                meas[t] = s
        return kk, UNDERDETERMINED
    for t in range(kk):
        for o in range(m):
            v = Y[nb[t], o]
            same = same and _same_bits(Y0[t, o], v)
            Y0[t, o] = v
            Yk[t, o] = v
    if not same:
        _fit_beta(A, Yk, kk, p, m, Aw, Rw, Vw, beta, cen)
    iwork[flag] = kk + 1
    for o in range(m):
        s = 0.0
        for j in range(d):
            s += qloc[j] * beta[j, o]
            out_grad[j, o] = beta[j, o]
        out_y[o] = s + beta[d, o]
    for t in range(kk):
        e = 0.0
        for o in range(m):
            s = 0.0
            for j in range(d):
                s += A[t, j] * beta[j, o]
            s += beta[d, o]
            fit[t, o] = s
            r = Y[nb[t], o] - s
            e += r * r
        if misfit:
            meas[t] = e
    return kk, FIT


@njit(cache=True)
def _query_batch(XT, IX, Y, fill, P, W, wrap, robust, misfit, K,
                 out_y, out_grad, out_nb, out_cnt, out_fit, out_meas, out_status, work, iwork):
    """``_query_row`` for every row b and every point s of ``P (S, B, d)``; the outputs are
    stacked the same way (S, B, ...). A row's S queries run back to back, while its memory is
    in cache. Queries never change the memory."""
    sc = _scratch(work, iwork, XT.shape[2], K, XT.shape[1], Y.shape[2])
    for b in range(XT.shape[0]):
        for s in range(P.shape[0]):
            cnt, status = _query_row(XT[b], IX[b], Y[b], fill[b], P[s, b], W, wrap, robust,
                                     misfit, K,
                                     out_y[s, b], out_grad[s, b], out_nb[s, b], out_fit[s, b],
                                     out_meas[s, b], sc)
            out_cnt[s, b] = cnt
            out_status[s, b] = status


@kernels.row_kernel
def _insert_row(XT, ix, W, Y, score, trace, n, x, y, misfit, keep, gain,
                q_y, q_nb, q_cnt, q_fit, q_meas):
    """Insert (x, y) into one memory (XT (d, N), its index ``ix`` for weights W, Y (N, m),
    score, trace (N,), n samples) given the query at x (spec "Insert" steps 1–5); returns
    (slot, new sample count)."""
    d = XT.shape[0]
    N = XT.shape[1]
    m = Y.shape[1]
    cnt = q_cnt
    for t in range(cnt):                                  # steps 1–2
        i = q_nb[t]
        for o in range(m):
            Y[i, o] = q_fit[t, o]
        score[i] = keep * score[i] + gain * q_meas[t]
    if misfit:                                            # step 3
        s = 0.0
        for o in range(m):
            r = q_y[o] - y[o]
            s += r * r
    elif cnt == 0:
        s = 0.0
        for j in range(d):
            s += x[j] * x[j]
        s = np.sqrt(s)
    else:
        s = 0.0
        for t in range(cnt):
            s += q_meas[t]
        s = s / cnt
    replaced = n >= N
    if n < N:                                             # step 4
        slot = n
        n = n + 1
    else:
        slot = _argmin(score, N)
    for j in range(d):                                    # step 5
        XT[j, slot] = x[j]
    _index_insert(ix, XT, slot, replaced, W)
    for o in range(m):
        Y[slot, o] = y[o]
    score[slot] = s
    trace[slot] = 0.0
    return slot, n


@kernels.row_kernel
def _update_row(XT, ix, W, Y, score, trace, n, prev, err, x, y, misfit, keep, gain,
                trace_decay, alpha, low, high, q_y, q_nb, q_cnt, q_fit, q_meas):
    """Spec "Update (err, x, y)" steps 1–4 on one memory (n samples, ``prev`` the slot of the
    last insertion) given the query at x; returns (slot, new sample count)."""
    m = Y.shape[1]
    for i in range(n):                                    # step 1
        trace[i] *= trace_decay
    for t in range(q_cnt):                                # step 2
        i = q_nb[t]
        if i != prev:
            trace[i] = 1.0
    slot, n = _insert_row(XT, ix, W, Y, score, trace, n, x, y, misfit, keep, gain,
                          q_y, q_nb, q_cnt, q_fit, q_meas)  # step 3
    trace[slot] = 1.0
    for o in range(m):                                    # step 4
        eo = err[o]
        lo = low[o]
        hi = high[o]
        for i in range(n):
            v = Y[i, o] + (trace[i] * eo) * alpha
            Y[i, o] = min(max(v, lo), hi)
    return slot, n


@njit(cache=True)
def _insert_batch(XT, IX, W, Y, score, trace, fill, last, x, y, active, misfit, keep, gain,
                  q_y, q_nb, q_cnt, q_fit, q_meas, slots):
    """Spec "Insert (x, y)" for every active row, given the query at x."""
    for b in range(XT.shape[0]):
        if not active[b]:
            slots[b] = -1
            continue
        slot, fill[b] = _insert_row(XT[b], IX[b], W, Y[b], score[b], trace[b], fill[b], x[b],
                                    y[b], misfit, keep, gain, q_y[b], q_nb[b], q_cnt[b],
                                    q_fit[b], q_meas[b])
        last[b] = slot
        slots[b] = slot


@njit(cache=True)
def _update_batch(XT, IX, W, Y, score, trace, fill, last, err, x, y, active, misfit, keep,
                  gain, trace_decay, alpha, low, high, q_y, q_nb, q_cnt, q_fit, q_meas, slots):
    """Spec "Update (err, x, y)" steps 1–4 for every active row, given the query at x."""
    for b in range(XT.shape[0]):
        if not active[b]:
            slots[b] = -1
            continue
        slot, fill[b] = _update_row(XT[b], IX[b], W, Y[b], score[b], trace[b], fill[b],
                                    last[b], err[b], x[b], y[b], misfit, keep, gain,
                                    trace_decay, alpha, low, high, q_y[b], q_nb[b], q_cnt[b],
                                    q_fit[b], q_meas[b])
        last[b] = slot
        slots[b] = slot


# --------------------------------------------------------------------------------------------
# Python interface
# --------------------------------------------------------------------------------------------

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
    """The fixed parameters of one approximator (a row of the spec's parameter table)."""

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
        """Each row's spatial index (see "Spatial index"): a cache of X, built at the first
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
        """Query every row b at ``points[b]`` (B, d) (spec query steps 1–6)."""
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
        """Insert (x[b], y[b]) into every active row (spec insert steps 1–5); returns the
        slots (−1 for inactive rows)."""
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
        """Spec update steps 1–4 with error ``err (B, m)`` at x (B, d), inserting y (B, m);
        returns the inserted slots (−1 for inactive rows)."""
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


# --------------------------------------------------------------------------------------------
# One row of a memory, for the learners' row kernels
# --------------------------------------------------------------------------------------------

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


@njit(cache=True, inline="always")
def row_scratch(mem, b):  # pragma: no cover - jit
    """Row b's scratch tuple of ``mem`` (views, as :func:`_scratch` lays them out)."""
    s = mem.scratch
    return (s[0][b], s[1][b], s[2][b], s[3][b], s[4][b], s[5][b], s[6][b], s[7][b], s[8][b],
            s[9][b], s[10][b], s[11][b])


def _batch_scratch(B: int, N: int, K: int, d: int, m: int) -> tuple:
    """Zeroed scratch arrays for ``B`` rows: those of :func:`_scratch`, each with a batch axis
    first (a row's views then need no reshape)."""
    p = d + 1
    kk = max(K, p)
    return (np.zeros((B, N)), np.zeros((B, (N + _BLOCK - 1) // _BLOCK)), np.zeros((B, kk, p)),
            np.zeros((B, kk, m)), np.zeros((B, kk, p)), np.zeros((B, p, p)),
            np.zeros((B, p, p)), np.zeros((B, p, m)), np.zeros((B, d)),
            np.zeros((B, _iscratch_size(N)), dtype=np.int64), np.zeros((B, kk, m)),
            np.zeros((B, d + m)))


@njit(cache=True, inline="always")
def query_into(mem, b, q, out, sc):  # pragma: no cover - jit
    """Spec query steps 1–6 of row b at q into row b of ``out``; returns the count."""
    cnt, _status = _query_row(mem.XT[b], mem.IX[b], mem.Y[b], mem.fill[b], q, mem.W, mem.wrap,
                              mem.robust, mem.misfit, mem.K, out.y[b], out.g[b], out.nb[b],
                              out.fit[b], out.meas[b], sc)
    out.cnt[b] = cnt
    return cnt


@njit(cache=True, inline="always")
def update_from(mem, b, err, x, y, q):  # pragma: no cover - jit
    """Spec "Update (err, x, y)" of row b given its query at x (row b of ``q``)."""
    slot, n = _update_row(mem.XT[b], mem.IX[b], mem.W, mem.Y[b], mem.score[b], mem.trace[b],
                          mem.fill[b], mem.last[b], err, x, y, mem.misfit, mem.keep, mem.gain,
                          mem.trace_decay, mem.alpha, mem.low, mem.high, q.y[b], q.nb[b],
                          q.cnt[b], q.fit[b], q.meas[b])
    mem.last[b] = slot
    mem.fill[b] = n
