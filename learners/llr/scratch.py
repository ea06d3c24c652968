"""The scratch arrays of the LLR's queries: one flat float and one integer array per row, laid
out as views, so that a query allocates nothing."""

from __future__ import annotations

import numpy as np

from bench import kernels
from learners.llr.search import _BLOCK


@kernels.inline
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


@kernels.jit
def _new_scratch(N, K, d, m):
    """A fresh scratch tuple (``_scratch`` of zeroed arrays of the sizes above)."""
    p = d + 1
    kk = max(K, p)
    size = (N + (N + _BLOCK - 1) // _BLOCK + 2 * kk * p + 2 * kk * m + 2 * p * p + p * m
            + 2 * d + m)
    return _scratch(np.zeros(size), np.zeros(N + (N + _BLOCK - 1) // _BLOCK + 2,
                                             dtype=np.int64), N, K, d, m)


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
