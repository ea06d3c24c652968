"""The LLR's spatial index: a grid of cells over (angle, coordinate), kept up to date by every
insertion, that gives the full scan's K nearest without visiting every sample."""

from __future__ import annotations

import numpy as np

from bench import kernels
from learners.llr.angles import TWO_PI, _wrap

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


@kernels.inline
def _position(x0, x1, W, GU, GV):
    """Input (x0, x1) in cell units: (column, row) coordinates, the column in [0, G_U]
    (x0 wrapped), the row not clamped. Both inputs finite."""
    pu = (_wrap(x0) + np.pi) * (GU / TWO_PI)
    pv = W[1] * x1 / (W[0] * TWO_PI / GU) + (GV // 2)
    return pu, pv


@kernels.inline
def _clamp_cell(p, G):
    c = np.floor(p)
    return int(0.0 if c < 0.0 else (G - 1.0 if c > G - 1.0 else c))


@kernels.inline
def _cell(x0, x1, W, GU, GV):
    """The flat cell (column·G_V + row) of input (x0, x1); both finite. The outermost rows
    hold everything beyond them."""
    pu, pv = _position(x0, x1, W, GU, GV)
    return _clamp_cell(pu, GU) * GV + _clamp_cell(pv, GV)


@kernels.inline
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


@kernels.inline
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


@kernels.inline
def _index_usable(ix, XT, n, K, q, W):
    """Whether this query takes the index (building it first if it is due)."""
    if ix.shape[0] <= _IX_HEAD or ix[0] == _IX_OFF or n < _INDEX_MIN_N or n < 4 * K:
        return False
    if not (np.isfinite(q[0]) and np.isfinite(q[1])):
        return False
    if ix[0] == _IX_BUILD:
        _index_build(ix, XT, n, W)
    return ix[0] == _IX_ON


@kernels.inline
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
