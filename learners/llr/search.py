"""The LLR's neighbour search by scan: weighted L1 distances (query step 2) and the K'
nearest by (distance, slot) (query step 3)."""

from __future__ import annotations

import numpy as np

from bench import kernels
from learners.llr.angles import TWO_PI, _wrap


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


@kernels.inline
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


@kernels.jit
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


@kernels.inline
def _distance_one(q, XT, i, W, wrap):
    """Sample i's distance to q, as ``_distances`` stores it (its recomputation formula;
    every path of ``_distances`` gives this value for every sample)."""
    s = 0.0
    for j in range(XT.shape[0]):
        a = q[j] - XT[j, i]
        s += abs(W[j] * (_wrap(a) if wrap[j] else a))
    return s
