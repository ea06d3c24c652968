"""One LLR query per row (steps 1–6 of ``docs/design.md``): the search (scan or index), then
the fit; and the batched query over all rows."""

from __future__ import annotations

from bench import kernels
from learners.llr.fit import EMPTY, _fit_row
from learners.llr.index import _index_select, _index_usable
from learners.llr.scratch import _HAVE_DIST, _scratch
from learners.llr.search import _distance_one, _distances, _select_into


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


@kernels.jit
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
