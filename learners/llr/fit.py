"""The LLR's local linear fit (query steps 4–6): regressors, the robust fallback, and β by
Cholesky on the centred normal equations or by minimum-norm least squares."""

from __future__ import annotations

import numpy as np

from bench import kernels
from learners.llr.angles import _wrap
from learners.llr.scratch import _HAVE_FIT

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


@kernels.inline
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
