"""The compiled trial loop of MLAC and SAC on the arm with a set-point reward (``bench.kernels``).

``ac_row`` runs one experiment (row b) through all its trials: per step the spec's "One MLAC
step" (or the SAC baseline), the arm's RK4 sample and the reward, with the runner's storage,
divergence check and diagnostic means. It calls the kernels the Python path calls
(``learners.llr``'s query/update rows, ``plants.arm._rk4_row``, ``rewards.arm._setpoint_row``)
and mirrors the numpy code of :mod:`learners.sac` / :mod:`learners.mlac` / :mod:`bench.runner`
operation for operation, so both paths give the same arrays bit for bit
(``tests/harness/test_fused.py``).

What the Python path does in numpy and this loop in scalar code (same operations, same order):

- act (MLAC step 1): u_pol = clip(π̂(x_k)); Δu = σ z on exploring steps (z the row's next
  normal, pre-drawn by ``GaussianStream.take`` with the stream's semantics), else 0;
  u_k = clip(u_pol + Δu); the runner clips u_k again (a no-op, kept).
- MLAC steps 3–9 as ``Mlac.update``; SAC as ``Sac.update``; queries are not repeated (the
  Python path reuses them too: same memory, same points).
- np.clip is NaN-preserving (numpy's clip: max then min, NaN first); ``_clip`` is that.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from bench import kernels
from learners.llr import _new_scratch, _query_row, _query_row_spare, _requery_row, _update_row
from plants.arm import _rk4_row
from rewards.arm import _setpoint_action_gradient, _setpoint_row, _wrap

_DEPS = kernels.source_digest("learners.llr", "plants.arm", "rewards.arm", "bench.types")
"""The sources this loop's compiled code comes from (see ``kernels.source_digest``)."""


@njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - jit
    """numpy's clip of one float: NaN stays NaN, else max(v, lo) then min(·, hi)."""
    if v != v:
        return v
    w = v if v > lo else lo
    return w if w < hi else hi


@njit(cache=True, inline="always")
def _critic_x(XT, ix, Y, fill, x, W, wrap, robust, misfit, K, y, g, nb, fit, meas, sc, reuse,
              prev, prev_n, slot, prev_nb, prev_meas, prev_sel):  # pragma: no cover - jit
    """The critic's query at x_k: ``_requery_row`` from the previous query at x_{k+1} (its
    ``prev_sel`` nearest in prev_nb/prev_meas, its distances in ``sc``) if x_k is that point
    and the memory had a sample then, else ``_query_row``. The same results either way.

    Inlined into the loop: compiled and cached on its own, it would keep a copy of the
    ``learners.llr`` kernels it calls, which numba's cache does not renew when llr.py
    changes (only the loop's closure digest does)."""
    same = reuse and prev_n > 0
    for i in range(x.shape[0]):
        same &= x[i] == prev[i]
    if same:
        for t in range(prev_sel):
            nb[t] = prev_nb[t]
            meas[t] = prev_meas[t]
        cnt, _st = _requery_row(XT, ix, Y, fill, x, W, wrap, robust, misfit, K, y, g, nb, fit,
                                meas, sc, prev_n, slot, prev_sel)
    else:
        cnt, _st = _query_row(XT, ix, Y, fill, x, W, wrap, robust, misfit, K, y, g, nb, fit,
                              meas, sc)
    return cnt


def _make_row_loop():
    deps = _DEPS  # in the closure: a change of a dependency's source is a new cache key

    @njit(cache=True)
    def ac_row(b, mlac, T, S, continuing, ee, sigma, gamma, low, high, guard_low, guard_high,
               angle, pp, rparams, rflags, A, C, M, aspec, cspec, mspec, noise, x0, explore,
               states, actions, rewards, comps, diag, diverged):  # pragma: no cover - jit
        """Row b through all trials; see the module docstring. A/C/M: (XT, Y, score, trace,
        fill, last, IX) of the actor, critic and model; *spec: (W, wrap, low, high, K, robust,
        misfit, keep, gain, trace_decay, alpha); ``angle`` the plant's wrapping state columns
        (MLAC step 6). Returns the number of normals used."""
        if deps == 0:
            return 0
        n = x0.shape[1]
        m = low.shape[0]
        substeps = int(pp[5])
        # Row b's memories.
        aXT, aY, aS, aT = A[0][b], A[1][b], A[2][b], A[3][b]
        cXT, cY, cS, cT = C[0][b], C[1][b], C[2][b], C[3][b]
        mXT, mY, mS, mT = M[0][b], M[1][b], M[2][b], M[3][b]
        aIX, cIX, mIX = A[6][b], C[6][b], M[6][b]
        afill, alast = A[4][b], A[5][b]
        cfill, clast = C[4][b], C[5][b]
        mfill, mlast = M[4][b], M[5][b]
        aK, cK, mK = aspec[4], cspec[4], mspec[4]
        asc = _new_scratch(aXT.shape[1], aK, n, m)
        csc = _new_scratch(cXT.shape[1], cK, n, 1)
        msc = _new_scratch(mXT.shape[1], mK, n + m, n)
        # Query results (separate arrays: views made in the step loop would cost reference
        # counting): actor at x_k; critic at p, x_k, x_{k+1}; model at (x_k, u_pol), (x_k, u_k).
        Ka, Kc, Km = max(aK, 1), max(cK, 1), max(mK, 1)
        qa_y, qa_g, qa_nb = np.zeros(m), np.zeros((n, m)), np.zeros(Ka, dtype=np.int64)
        qa_fit, qa_meas = np.zeros((Ka, m)), np.zeros(Ka)
        qp_y, qp_g, qp_nb = np.zeros(1), np.zeros((n, 1)), np.zeros(Kc, dtype=np.int64)
        qp_fit, qp_meas = np.zeros((Kc, 1)), np.zeros(Kc)
        # x_k and x_{k+1} with a spare neighbour: the requery at x_k takes the list at x_{k+1}.
        qx_y, qx_g, qx_nb = np.zeros(1), np.zeros((n, 1)), np.zeros(Kc + 1, dtype=np.int64)
        qx_fit, qx_meas = np.zeros((Kc, 1)), np.zeros(Kc + 1)
        qn_y, qn_g, qn_nb = np.zeros(1), np.zeros((n, 1)), np.zeros(Kc + 1, dtype=np.int64)
        qn_fit, qn_meas = np.zeros((Kc, 1)), np.zeros(Kc + 1)
        qo_y, qo_g, qo_nb = np.zeros(n), np.zeros((n + m, n)), np.zeros(Km, dtype=np.int64)
        qo_fit, qo_meas = np.zeros((Km, n)), np.zeros(Km)
        qk_y, qk_g, qk_nb = np.zeros(n), np.zeros((n + m, n)), np.zeros(Km, dtype=np.int64)
        qk_fit, qk_meas = np.zeros((Km, n)), np.zeros(Km)
        aW, awrap, alow, ahigh = aspec[0], aspec[1], aspec[2], aspec[3]
        cW, cwrap, clow, chigh = cspec[0], cspec[1], cspec[2], cspec[3]
        mW, mwrap, mlow, mhigh = mspec[0], mspec[1], mspec[2], mspec[3]
        x = np.zeros(n)
        xn = np.zeros(n)
        u = np.zeros(m)
        u_pol = np.zeros(m)
        du = np.zeros(m)
        xu = np.zeros(n + m)
        xpol = np.zeros(n + m)
        dfdu = np.zeros((m, n))
        g = np.zeros(m)
        ag = np.zeros(m)
        x_unw = np.zeros(n)
        merr = np.zeros(n)
        err1 = np.zeros(1)
        v1 = np.zeros(1)
        aerr = np.zeros(m)
        parts = np.zeros(comps.shape[0])
        D = diag.shape[0]
        dval = np.zeros(D)
        acc = np.zeros(D)
        model_error = 0.0
        e = 0
        # The critic's query at x_{k+1} (step k) is at the point of its query at x_k of step
        # k + 1, with one insertion in between: that query brings it up to date
        # (``_requery_row``) instead of starting afresh. c_prev: the point, c_prev_n: the
        # fill when it was queried; only for a distance-scored critic.
        c_prev = np.full(n, np.nan)
        c_prev_n = -1
        c_prev_sel = 0
        c_reuse = not cspec[6]
        c_spare = 1 if c_reuse else 0
        for t in range(T):
            expl = explore[t]
            if t == 0 or not continuing:
                r0 = 0 if continuing else t
                for i in range(n):
                    x[i] = x0[r0, i]
            for i in range(n):
                states[t, 0, i] = x[i]
            # reset_trial: every trace to 0 (memories persist).
            aT[:] = 0.0
            cT[:] = 0.0
            if mlac:
                mT[:] = 0.0
            for i in range(D):
                acc[i] = 0.0
            for k in range(S):
                # ---- act (MLAC step 1) ----
                ca, _st = _query_row(aXT, aIX, aY, afill, x, aW, awrap, aspec[5], aspec[6], aK,
                                     qa_y, qa_g, qa_nb, qa_fit, qa_meas, asc)
                for j in range(m):
                    u_pol[j] = _clip(qa_y[j], low[j], high[j])
                if expl and k % ee == 0:
                    for j in range(m):
                        du[j] = sigma * noise[e, j]
                    e += 1
                else:
                    for j in range(m):
                        du[j] = 0.0
                for j in range(m):
                    u[j] = _clip(_clip(u_pol[j] + du[j], low[j], high[j]), low[j], high[j])
                # ---- plant and reward (step 2) ----
                xn[0], xn[1] = _rk4_row(x[0], x[1], u[0], pp[0], pp[1], pp[2], pp[3], pp[4],
                                        substeps)
                r = _setpoint_row(rparams, rflags, x, u, xn, parts)
                # ---- learner update ----
                if mlac:
                    for i in range(n):
                        xu[i] = x[i]
                        xpol[i] = x[i]
                    for j in range(m):
                        xu[n + j] = u[j]
                        xpol[n + j] = u_pol[j]
                    # Step 3: f̂(x_k, u_pol) and f̂(x_k, u_k).
                    _c, _st = _query_row(mXT, mIX, mY, mfill, xpol, mW, mwrap, mspec[5], mspec[6],
                                         mK, qo_y, qo_g, qo_nb, qo_fit, qo_meas, msc)
                    ck, _st = _query_row(mXT, mIX, mY, mfill, xu, mW, mwrap, mspec[5], mspec[6],
                                         mK, qk_y, qk_g, qk_nb, qk_fit, qk_meas, msc)
                    # Step 4: saturation guard.
                    saturated = False
                    for j in range(m):
                        if u_pol[j] < guard_low[j] or u_pol[j] > guard_high[j]:
                            saturated = True
                    for j in range(m):
                        for i in range(n):
                            dfdu[j, i] = 0.0 if saturated else qo_g[n + j, i]
                    # Step 5 (critic at x_k, p, x_{k+1}; its memory is unchanged until step 9;
                    # x_k first: it may reuse the scratch's distances from x_{k+1} of step k).
                    cx = _critic_x(cXT, cIX, cY, cfill, x, cW, cwrap, cspec[5], cspec[6], cK, qx_y,
                                   qx_g, qx_nb, qx_fit, qx_meas, csc, c_reuse, c_prev,
                                   c_prev_n, clast, qn_nb, qn_meas, c_prev_sel)
                    _c, _st = _query_row(cXT, cIX, cY, cfill, qo_y, cW, cwrap, cspec[5], cspec[6],
                                         cK, qp_y, qp_g, qp_nb, qp_fit, qp_meas, csc)
                    _c, _st, c_prev_sel = _query_row_spare(
                        cXT, cIX, cY, cfill, xn, cW, cwrap, cspec[5], cspec[6], cK, c_spare,
                        qn_y, qn_g, qn_nb, qn_fit, qn_meas, csc)
                    for i in range(n):
                        c_prev[i] = xn[i]
                    c_prev_n = cfill
                    _setpoint_action_gradient(rparams, n, u_pol, ag)
                    for j in range(m):
                        dv = qp_g[0, 0] * dfdu[j, 0]
                        for i in range(1, n):
                            dv = dv + qp_g[i, 0] * dfdu[j, i]
                        g[j] = gamma * dv + ag[j]
                    # Step 6: model update towards the unwrapped next state.
                    for i in range(n):
                        x_unw[i] = (x[i] + _wrap(xn[i] - x[i])) if angle[i] else xn[i]
                    for i in range(n):
                        merr[i] = x_unw[i] - qk_y[i]
                    me = merr[0] * merr[0]
                    for i in range(1, n):
                        me = me + merr[i] * merr[i]
                    model_error = np.sqrt(me)
                    mlast, mfill = _update_row(
                        mXT, mIX, mW, mY, mS, mT, mfill, mlast, merr, xu, x_unw, mspec[6],
                        mspec[7], mspec[8], mspec[9], mspec[10], mlow, mhigh, qk_y, qk_nb, ck,
                        qk_fit, qk_meas)
                    # Step 7: actor update with the applied action.
                    if expl:
                        alast, afill = _update_row(
                            aXT, aIX, aW, aY, aS, aT, afill, alast, g, x, u, aspec[6],
                            aspec[7], aspec[8], aspec[9], aspec[10], alow, ahigh, qa_y, qa_nb,
                            ca, qa_fit, qa_meas)
                else:
                    cx = _critic_x(cXT, cIX, cY, cfill, x, cW, cwrap, cspec[5], cspec[6], cK, qx_y,
                                   qx_g, qx_nb, qx_fit, qx_meas, csc, c_reuse, c_prev,
                                   c_prev_n, clast, qn_nb, qn_meas, c_prev_sel)
                    _c, _st, c_prev_sel = _query_row_spare(
                        cXT, cIX, cY, cfill, xn, cW, cwrap, cspec[5], cspec[6], cK, c_spare,
                        qn_y, qn_g, qn_nb, qn_fit, qn_meas, csc)
                    for i in range(n):
                        c_prev[i] = xn[i]
                    c_prev_n = cfill
                # Step 9 (MLAC) / SAC: δ = r + γ V̂(x_{k+1}) − V̂(x_k); critic update.
                v_prev = qx_y[0]
                delta = r + gamma * qn_y[0] - v_prev
                err1[0] = delta
                v1[0] = v_prev
                clast, cfill = _update_row(
                    cXT, cIX, cW, cY, cS, cT, cfill, clast, err1, x, v1, cspec[6], cspec[7],
                    cspec[8], cspec[9], cspec[10], clow, chigh, qx_y, qx_nb, cx, qx_fit, qx_meas)
                if not mlac and expl:
                    for j in range(m):
                        aerr[j] = delta * du[j]
                    alast, afill = _update_row(
                        aXT, aIX, aW, aY, aS, aT, afill, alast, aerr, x, u, aspec[6],
                        aspec[7], aspec[8], aspec[9], aspec[10], alow, ahigh, qa_y, qa_nb, ca,
                        qa_fit, qa_meas)
                dval[0] = delta
                dval[1] = v_prev
                if mlac:
                    dval[2] = model_error
                    for j in range(m):
                        dval[3 + j] = g[j]
                # ---- the runner: divergence check, storage, diagnostic sums ----
                ok = np.isfinite(r)
                for i in range(n):
                    ok &= np.isfinite(xn[i])
                for j in range(m):
                    ok &= np.isfinite(u[j])
                for i in range(D):
                    ok &= np.isfinite(dval[i])
                if not ok:
                    diverged[b] = t
                    states[t] = np.nan
                    actions[t] = np.nan
                    rewards[t] = np.nan
                    comps[:, t] = np.nan
                    A[4][b], A[5][b] = afill, alast
                    C[4][b], C[5][b] = cfill, clast
                    if mlac:  # SAC passes the critic as M too: its fill must not be undone
                        M[4][b], M[5][b] = mfill, mlast
                    return e
                for i in range(n):
                    states[t, k + 1, i] = xn[i]
                for j in range(m):
                    actions[t, k, j] = u[j]
                rewards[t, k] = r
                for i in range(parts.shape[0]):
                    comps[i, t, k] = parts[i]
                for i in range(D):
                    acc[i] += dval[i]
                for i in range(n):
                    x[i] = xn[i]
            for i in range(D):
                diag[i, t] = acc[i] / S
        A[4][b], A[5][b] = afill, alast
        C[4][b], C[5][b] = cfill, clast
        if mlac:  # SAC passes the critic as M too: its fill must not be undone
            M[4][b], M[5][b] = mfill, mlast
        return e

    return ac_row


ac_row = _make_row_loop()


class ArmActorCriticTrials:
    """``kernels.Trials`` for an LLR actor-critic (``learners.sac.ActorCritic``) on the arm."""

    event_names: tuple[str, ...] = ()

    def __init__(self, learner: Any, plant_kernel: kernels.Kernel,
                 reward_kernel: kernels.Kernel) -> None:
        self.learner = learner
        self.mlac = hasattr(learner, "model")
        self.plant_kernel = plant_kernel
        self.reward_kernel = reward_kernel
        self.component_names = reward_kernel.components
        self.diagnostic_names = learner.diagnostic_names()

    @staticmethod
    def _llr(llr) -> tuple[tuple, tuple]:
        s = llr.spec
        arrays = (llr.XT, llr.Y, llr.score, llr.trace, llr.fill, llr.last, llr.IX)
        spec = (llr._W, llr._wrap, llr._low, llr._high, int(s.neighbours), llr._robust,
                llr._misfit, llr._keep, llr._gain, float(s.trace_decay), float(s.alpha))
        return arrays, spec

    def run(self, out: kernels.Outputs, progress: Callable[[int], None] | None) -> None:
        lr = self.learner
        c = lr.config
        T, S = out.rewards.shape[1:]
        ee = int(c.explore_every)
        per_trial = -(-S // ee)
        draws = int(out.explore.sum()) * per_trial
        noise = lr._noise.take(draws)                       # (B, draws, m)
        A, aspec = self._llr(lr.actor)
        C, cspec = self._llr(lr.critic)
        if self.mlac:
            M, mspec = self._llr(lr.model)
            guard_low, guard_high = lr._guard_low, lr._guard_high
        else:
            M, mspec = C, cspec                               # unused: same types
            guard_low, guard_high = lr._low, lr._high
        angle = np.asarray(lr.state_spec.wrap, dtype=np.bool_)
        pk, rk = self.plant_kernel, self.reward_kernel
        for b in range(out.rewards.shape[0]):
            ac_row(b, self.mlac, T, S, bool(out.continuing), ee, float(c.sigma), float(c.gamma),
                   lr._low, lr._high, guard_low, guard_high, angle, pk.params, rk.params,
                   rk.flags,
                   A, C, M, aspec, cspec, mspec, noise[b], out.x0[b], out.explore,
                   out.states[b], out.actions[b], out.rewards[b], out.components[:, b],
                   out.diagnostics[:, b], out.diverged_trial)
            if progress is not None:
                progress(T * S)
