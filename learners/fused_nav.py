"""The compiled trial loop of the tile-coded actor-critics on the unicycle (``bench.kernels``).

``nav_row`` runs one experiment (row b) through all its trials: per step the learner's act
(``_act_row`` on the tile features of the observation), the plant's exact unicycle step
(``_step_row``) with the goal and collision events, the observation (``_observe_row``), the
navigation reward (``_nav_parts``) and the learner's update (``_update_row``), with the
runner's storage, divergence check and diagnostic means. It calls the row kernels the Python
path's batched calls loop over, so both give the same arrays bit for bit
(``tests/harness/test_fused.py``).

A reached goal is respawned by the plant's ``_draw_goal_row`` with the row's generator (numba's
``Generator.integers`` draws numpy's numbers and advances the same state): the same draws in
the same order as ``Unicycle.step_events``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from bench import kernels
from learners.differential_ac import _act_row, _update_row
from learners.tiles import _tile_row
from plants.unicycle import _draw_goal_row, _observe_row, _step_row, no_goal_error
from rewards.navigation import _nav_parts

_DEPS = kernels.source_digest("learners.differential_ac", "learners.tiles", "plants.unicycle",
                              "rewards.navigation")
"""The sources this loop's compiled code comes from (see ``kernels.source_digest``)."""

@njit(cache=True, inline="always")
def _clip(v, lo, hi):  # pragma: no cover - jit
    """numpy's clip of one float: NaN stays NaN, else max(v, lo) then min(·, hi)."""
    if v != v:
        return v
    w = v if v > lo else lo
    return w if w < hi else hi


def _make_row_loop():
    deps = _DEPS  # in the closure: a change of a dependency's source is a new cache key

    @njit(cache=True)
    def nav_row(b, rng, goal_grid, goal_clear, goal_min_d, T, S, continuing, explore, pp,
                obstacles, half, obs_r, sectors, rays, max_range, rkind, rparams, tiles, w,
                th_mu, th_sig, rbar, z_w, z_mu, z_sig,
                a_s, mu_s, sig_s, tanh_s, sgm_s, center, halfw, lp, low, high, noise, x0,
                states, actions, rewards, events, diag, diverged):  # pragma: no cover - jit
        """Row b through all trials (module docstring). ``tiles``: ``TileCoder.kernel_args``;
        w … sgm_s: the learner's arrays of row b; ``lp``: its parameter vector; ``rng``: the
        row's goal generator. Returns the number of normals used, −1 if no goal was found."""
        if deps == 0:
            return 0
        (dims, tlow, tscale, twrap, ttiles, tbins, tstrides, toffsets, tper, tbias,
         tnf) = tiles
        n = x0.shape[1]
        m = low.shape[0]
        o = 2 + sectors
        na = toffsets.shape[0] + (1 if tbias else 0)
        x = np.empty(n)
        xn = np.empty(n)
        obs = np.empty(o)
        obsn = np.empty(o)
        idx = np.empty(na, dtype=np.int64)
        idx1 = np.empty(na, dtype=np.int64)
        u = np.empty(m)
        eps = np.zeros(m)
        parts = np.empty(3)
        D = diag.shape[0]
        dval = np.empty(D)
        acc = np.empty(D)
        e = 0
        for t in range(T):
            expl = explore[t]
            if t == 0 or not continuing:
                r0 = 0 if continuing else t
                for i in range(n):
                    x[i] = x0[r0, i]
            for i in range(n):
                states[t, 0, i] = x[i]
            _observe_row(x, obs, half, obstacles, obs_r, sectors, rays, max_range)
            _tile_row(obs, dims, tlow, tscale, twrap, ttiles, tbins, tstrides, toffsets, tper,
                      tbias, tnf, idx)
            # reset_trial: traces cleared if configured (lp[12]).
            if lp[12] > 0.5:
                z_w[:] = 0.0
                z_mu[:] = 0.0
                z_sig[:] = 0.0
            for i in range(D):
                acc[i] = 0.0
            for k in range(S):
                # ---- act (idx: the features of obs, from the trial's start or the step
                # before, where obs was that step's obsn) ----
                if expl:
                    for j in range(m):
                        eps[j] = noise[e, j]
                    e += 1
                else:
                    for j in range(m):
                        eps[j] = 0.0
                _act_row(idx, th_mu, th_sig, lp, center, halfw, eps, expl, a_s, mu_s, sig_s,
                         tanh_s, sgm_s, u)
                for j in range(m):
                    u[j] = _clip(u[j], low[j], high[j])
                # ---- plant: step, events, a reached goal respawned ----
                goal, coll = _step_row(x, u, xn, pp, obstacles)
                if goal != 0.0:
                    gx, gy, gd = _draw_goal_row(rng, goal_grid, goal_clear, xn[0], xn[1],
                                                goal_min_d)
                    if math.isnan(gx):
                        return -1
                    xn[3] = gx
                    xn[4] = gy
                    xn[5] = gd
                # The reward's distances and bearings to the goal are the observations'
                # first two entries (the same formulas of x and xn; test_fused checks it).
                _observe_row(xn, obsn, half, obstacles, obs_r, sectors, rays, max_range)
                r = _nav_parts(rkind, rparams, xn, u, goal, coll, parts, obs[0], obs[1],
                               obsn[0], obsn[1])
                # ---- learner update ----
                _tile_row(obsn, dims, tlow, tscale, twrap, ttiles, tbins, tstrides, toffsets,
                          tper, tbias, tnf, idx1)
                delta = _update_row(idx, idx1, r, expl, w, th_mu, th_sig, rbar, z_w, z_mu,
                                    z_sig, a_s, mu_s, sig_s, tanh_s, sgm_s, halfw, lp)
                dval[0] = delta
                sm = sig_s[0]
                for j in range(1, m):
                    sm = sm + sig_s[j]
                dval[1] = sm / m
                if D > 2:
                    dval[2] = rbar[0]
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
                    events[:, t] = np.nan
                    return e
                for i in range(n):
                    states[t, k + 1, i] = xn[i]
                for j in range(m):
                    actions[t, k, j] = u[j]
                rewards[t, k] = r
                events[0, t, k] = goal
                events[1, t, k] = coll
                for i in range(D):
                    acc[i] += dval[i]
                for i in range(n):
                    x[i] = xn[i]
                for i in range(o):
                    obs[i] = obsn[i]
                for i in range(na):
                    idx[i] = idx1[i]
            for i in range(D):
                diag[i, t] = acc[i] / S
        return e

    return nav_row


nav_row = _make_row_loop()


class NavigationTrials:
    """``kernels.Trials`` for ``differential_ac`` / ``discounted_ac`` on the unicycle."""

    component_names: tuple[str, ...] = ()

    def __init__(self, learner: Any, plant_kernel: kernels.Kernel,
                 reward_kernel: kernels.Kernel) -> None:
        self.learner = learner
        self.plant_kernel = plant_kernel
        self.reward_kernel = reward_kernel
        self.event_names = plant_kernel.events
        self.diagnostic_names = learner.diagnostic_names()

    def run(self, out: kernels.Outputs, progress: Callable[[int], None] | None) -> None:
        lr = self.learner
        pk, rk = self.plant_kernel, self.reward_kernel
        ex = pk.extra
        T, S = out.rewards.shape[1:]
        noise = lr.take_noise(int(out.explore.sum()) * S)      # (B, draws, m)
        params = np.concatenate((lr._params, [1.0 if lr.config.reset_traces else 0.0]))
        tiles = lr.coder.kernel_args()
        plant = ex["plant"]
        for b in range(out.rewards.shape[0]):
            used = nav_row(b, plant.goal_generator(b), ex["goal_grid"], ex["goal_clear"],
                           ex["goal_min_distance"], T, S, bool(out.continuing), out.explore,
                           pk.params, ex["obstacles"], float(ex["half"]),
                           ex["obstacle_radius"], int(pk.flags[0]), int(pk.flags[1]),
                           ex["laser_max_range"], int(rk.flags[0]), rk.params, tiles, lr.w[b],
                           lr.theta_mu[b], lr.theta_sigma[b], lr.rbar[b:b + 1], lr.z_w[b],
                           lr.z_mu[b], lr.z_sigma[b], lr._a[b], lr._mu[b], lr._sig[b],
                           lr._tanh[b], lr._sgm[b], lr._center, lr._half, params, lr._low,
                           lr._high, noise[b], out.x0[b], out.states[b], out.actions[b],
                           out.rewards[b], out.events[:, b], out.diagnostics[:, b],
                           out.diverged_trial)
            if used < 0:
                raise no_goal_error()  # pragma: no cover - see Unicycle._draw_goal
            if progress is not None:
                progress(T * S)
