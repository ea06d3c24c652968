"""Insert and update of one LLR memory per row (the "Insert" and "Update" steps of
``docs/design.md``), and the batched forms over all rows."""

from __future__ import annotations

import numpy as np

from bench import kernels
from learners.llr.index import _index_insert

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
    # 0 only where x = low; a minimum of those vectorises where a search for equality does
    # not.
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
def _insert_row(XT, ix, W, Y, score, trace, n, x, y, misfit, keep, gain,
                q_y, q_nb, q_cnt, q_fit, q_meas):
    """Insert (x, y) into one memory (XT (d, N), its index ``ix`` for weights W, Y (N, m),
    score, trace (N,), n samples) given the query at x ("Insert" steps 1–5 of
    ``docs/design.md``); returns (slot, new sample count)."""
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
    """The "Update (err, x, y)" steps 1–4 on one memory (n samples, ``prev`` the slot of the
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


@kernels.jit
def _insert_batch(XT, IX, W, Y, score, trace, fill, last, x, y, active, misfit, keep, gain,
                  q_y, q_nb, q_cnt, q_fit, q_meas, slots):
    """The "Insert (x, y)" steps for every active row, given the query at x."""
    for b in range(XT.shape[0]):
        if not active[b]:
            slots[b] = -1
            continue
        slot, fill[b] = _insert_row(XT[b], IX[b], W, Y[b], score[b], trace[b], fill[b], x[b],
                                    y[b], misfit, keep, gain, q_y[b], q_nb[b], q_cnt[b],
                                    q_fit[b], q_meas[b])
        last[b] = slot
        slots[b] = slot


@kernels.jit
def _update_batch(XT, IX, W, Y, score, trace, fill, last, err, x, y, active, misfit, keep,
                  gain, trace_decay, alpha, low, high, q_y, q_nb, q_cnt, q_fit, q_meas, slots):
    """The "Update (err, x, y)" steps 1–4 for every active row, given the query at x."""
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
