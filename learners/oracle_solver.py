"""The oracle's solver (:mod:`learners.oracle`): the value function of Eq. (1) on a grid.

Method (a semi-Lagrangian scheme):

- Grid: ``points[d]`` nodes per state dimension. A wrapping dimension (an angle, the arm's φ)
  is periodic: N nodes −π + 2πi/N, so −π and π are one node. A dimension with finite bounds
  in the plant's spec uses them; an unbounded one (the arm's ω) covers [−extent, extent].
  Outside that range V is taken at the nearest edge (constant extrapolation); the reward of the
  transition itself is always exact. Choose ``extent`` so that the greedy trajectories stay well
  inside: ``python -m bench.papers.engel2014.oracle_study --convergence`` prints the peak |ω|
  of each trial.
- Actions: ``actions`` evenly spaced values per action dimension over the plant's bounds, both
  bounds included (bang-bang is available); a product grid for several action dimensions.
- Transitions: x' = f(x_i, u_a) and r = ρ(x_i, u_a, x') for every node × action in one batched
  ``plant.step`` call and one reward call (rows in chunks of ``CHUNK_ROWS`` when the grid is
  larger, to bound memory; rows are independent, so chunking changes no bit).
- V at x' by multilinear interpolation of the node values (periodic in wrapping dimensions).
  The weights are non-negative and sum to one, so the discretised problem is itself a finite
  MDP (nodes, actions, transition probabilities = the weights) whose Bellman operator is a
  γ-contraction: value iteration converges to its fixed point from any start.
- Solver: modified policy iteration (Puterman 1994, Sec. 6.5): a full sweep over all actions
  (the Bellman operator T), then ``evaluation_sweeps`` cheap sweeps with the greedy actions held;
  ``evaluation_sweeps = 0`` is plain value iteration. V starts at min r / (1 − γ) (below V*, so
  T V₀ ≥ V₀ and the iterates increase monotonically to V*). It stops when a full sweep changes V
  by less than ``tolerance`` in the sup norm, which bounds the error of V against the
  discretised problem's V* by γ · tolerance / (1 − γ).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from bench.errors import ConfigError
from bench.types import ArraySpec

# --- the grid and multilinear interpolation --------------------------------------------------

@dataclass(frozen=True)
class StateGrid:
    """Nodes ``lo + i h`` (i = 0 … N − 1) per dimension; periodic where ``wrap``.

    V is held on an extended grid with one ghost layer at i = N in each periodic dimension (a
    copy of node 0), so that the upper neighbour of every cell is i + 1 in every dimension and
    the interpolation needs no branch."""

    lo: np.ndarray        # (n,)
    h: np.ndarray         # (n,)
    dims: np.ndarray      # (n,) int64 nodes per dimension
    wrap: np.ndarray      # (n,) bool

    @property
    def size(self) -> int:
        return int(np.prod(self.dims))

    @property
    def ext_dims(self) -> np.ndarray:
        return self.dims + self.wrap.astype(np.int64)

    @property
    def ext_strides(self) -> np.ndarray:
        """Row-major strides of the extended grid."""
        e = self.ext_dims
        strides = np.ones(len(e), dtype=np.int64)
        for d in range(len(e) - 2, -1, -1):
            strides[d] = strides[d + 1] * e[d + 1]
        return strides

    def _coords(self, dims: np.ndarray) -> np.ndarray:
        mesh = np.meshgrid(*[np.arange(k) for k in dims], indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=1)

    def nodes(self) -> np.ndarray:
        """All nodes, (size, n), in row-major order of their indices."""
        return self.lo + self._coords(self.dims) * self.h

    def ext_of_nodes(self) -> np.ndarray:
        """The extended-grid flat index of every node, (size,)."""
        return self._coords(self.dims) @ self.ext_strides

    def ghosts(self) -> tuple[np.ndarray, np.ndarray]:
        """(ghost, source) flat indices in the extended grid: V[ghost] = V[source]."""
        c = self._coords(self.ext_dims)
        is_ghost = (self.wrap & (c == self.dims)).any(axis=1)
        src = np.where(self.wrap & (c == self.dims), 0, c)
        strides = self.ext_strides
        return c[is_ghost] @ strides, src[is_ghost] @ strides

    def extend(self, V: np.ndarray) -> np.ndarray:
        """Node values (size,) on the extended grid, ghosts filled."""
        ext = np.zeros(int(np.prod(self.ext_dims)))
        ext[self.ext_of_nodes()] = V
        dst, src = self.ghosts()
        ext[dst] = ext[src]
        return ext

    def locate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower corners (rows,) as extended-grid flat indices (int64) and fractions (rows, n)
        in [0, 1].

        Periodic dimensions wrap (node N − 1's upper neighbour is the ghost of node 0); the
        others clamp to the grid, so V beyond an edge is the edge's value. Elementwise: row i
        of the result depends on row i of x only."""
        pos = (x - self.lo) / self.h
        base = np.zeros(x.shape[0], dtype=np.int64)
        frac = np.empty(x.shape)
        strides = self.ext_strides
        for d in range(x.shape[1]):
            n = int(self.dims[d])
            if self.wrap[d]:
                p = np.mod(pos[:, d], n)
                k = np.floor(p)
                k = np.where(k >= n, 0.0, k)  # np.mod may round up to exactly n
            else:
                p = np.clip(pos[:, d], 0.0, n - 1.0)
                k = np.minimum(np.floor(p), n - 2.0)
            frac[:, d] = np.clip(p - k, 0.0, 1.0)
            base += k.astype(np.int64) * strides[d]
        return base, frac


@numba.njit(cache=True, inline="always")
def _interp_row(V, base, frac, t, strides):  # pragma: no cover - jit
    # Multilinear interpolation in the cell whose lower corner is base[t]: Σ over its 2^n
    # corners of Π_d (f_d or 1 − f_d) · V[corner]. One and two dimensions are written out
    # (the arm's case dominates the run time); they sum in the same order as the general loop.
    n = frac.shape[1]
    b = base[t]
    if n == 1:
        f = frac[t, 0]
        return (1.0 - f) * V[b] + f * V[b + strides[0]]
    if n == 2:
        f0 = frac[t, 0]
        f1 = frac[t, 1]
        s0 = strides[0]
        s1 = strides[1]
        return ((1.0 - f0) * (1.0 - f1) * V[b] + f0 * (1.0 - f1) * V[b + s0]
                + (1.0 - f0) * f1 * V[b + s1] + f0 * f1 * V[b + s0 + s1])
    val = 0.0
    for c in range(1 << n):
        off = 0
        w = 1.0
        for d in range(n):
            if (c >> d) & 1:
                off += strides[d]
                w *= frac[t, d]
            else:
                w *= 1.0 - frac[t, d]
        val += w * V[b + off]
    return val


@numba.njit(cache=True)
def _interp_rows(V, base, frac, strides, out):  # pragma: no cover - jit
    for t in range(base.shape[0]):
        out[t] = _interp_row(V, base, frac, t, strides)


@numba.njit(cache=True)
def _solve(V, ext_of, ghost, source, rew, base, frac, strides, n_actions, gamma, tol,
           eval_sweeps, max_sweeps):  # pragma: no cover - jit
    """Modified policy iteration on the extended-grid values ``V`` (start value, updated in
    place; Jacobi sweeps: every node's new value is computed from the previous sweep's V).

    Returns (full sweeps, evaluation sweeps, last full sweep's sup-norm change)."""
    S = ext_of.shape[0]
    n = frac.shape[1]
    Vn = np.empty(S)
    pol = np.zeros(S, dtype=np.int64)
    # The greedy transitions, gathered into contiguous arrays for the evaluation sweeps (a
    # stride of n_actions through the full tables would miss the cache on every node).
    p_base = np.empty(S, dtype=np.int64)
    p_frac = np.empty((S, n))
    p_rew = np.empty(S)
    full = 0
    evals = 0
    res = np.inf
    while full < max_sweeps:
        res = 0.0
        for s in range(S):
            t0 = s * n_actions
            best = -np.inf
            arg = 0
            for a in range(n_actions):
                q = rew[t0 + a] + gamma * _interp_row(V, base, frac, t0 + a, strides)
                if q > best:  # strict: the lowest action index wins a tie
                    best = q
                    arg = a
            Vn[s] = best
            pol[s] = arg
            d = abs(best - V[ext_of[s]])
            if d > res:
                res = d
        for s in range(S):
            V[ext_of[s]] = Vn[s]
        for g in range(ghost.shape[0]):
            V[ghost[g]] = V[source[g]]
        full += 1
        if res < tol:
            break
        if eval_sweeps > 0:
            for s in range(S):
                t = s * n_actions + pol[s]
                p_base[s] = base[t]
                p_rew[s] = rew[t]
                for d in range(n):
                    p_frac[s, d] = frac[t, d]
        for _ in range(eval_sweeps):
            for s in range(S):
                Vn[s] = p_rew[s] + gamma * _interp_row(V, p_base, p_frac, s, strides)
            for s in range(S):
                V[ext_of[s]] = Vn[s]
            for g in range(ghost.shape[0]):
                V[ghost[g]] = V[source[g]]
            evals += 1
    return full, evals, res


# --- the solution ----------------------------------------------------------------------------

@dataclass
class Solution:
    """The value function on the grid and how it was obtained."""

    key: str
    grid: StateGrid
    actions: np.ndarray  # (A, m)
    V: np.ndarray        # (grid.size,) node values, in the order of grid.nodes()
    info: dict[str, Any]

    def __post_init__(self) -> None:
        self._ext = self.grid.extend(self.V)
        self._strides = self.grid.ext_strides

    def value(self, x: np.ndarray) -> np.ndarray:
        """Interpolated V at states ``x`` (rows, n) → (rows,); row i depends on row i only.
        A non-finite row gives NaN (the kernel does not check indices, so it never sees one)."""
        bad = ~np.isfinite(x).all(axis=1)
        if bad.any():
            x = np.where(bad[:, None], self.grid.lo, x)
        base, frac = self.grid.locate(x)
        out = np.empty(x.shape[0])
        _interp_rows(self._ext, base, frac, self._strides, out)
        out[bad] = np.nan
        return out


def state_grid(config: Any, spec: ArraySpec) -> StateGrid:
    """The grid of ``config`` (an :class:`learners.oracle.OracleConfig`: points, extent) over
    the plant's state spec."""
    n = spec.size
    points = config.points * n if len(config.points) == 1 else config.points
    if len(points) != n:
        raise ConfigError(f"learner oracle: points has {len(config.points)} entries, the plant "
                          f"has {n} state dimensions ({', '.join(spec.names)})",
                          f"give 1 or {n} values")
    low, high = spec.low_array, spec.high_array
    open_dims = [d for d in range(n) if not spec.wrap[d]
                 and not (np.isfinite(low[d]) and np.isfinite(high[d]))]
    extent = config.extent * len(open_dims) if len(config.extent) == 1 else config.extent
    if len(extent) != len(open_dims):
        raise ConfigError(f"learner oracle: extent has {len(config.extent)} entries for "
                          f"{len(open_dims)} unbounded state dimensions "
                          f"({', '.join(spec.names[d] for d in open_dims) or 'none'})",
                          f"give 1 or {len(open_dims)} values")
    lo, h = np.empty(n), np.empty(n)
    for d in range(n):
        N = points[d]
        if spec.wrap[d]:
            if N < 3:
                raise ConfigError(f"learner oracle: a periodic dimension needs >= 3 points, "
                                  f"{spec.names[d]} has {N}", "raise points")
            lo[d], h[d] = -np.pi, 2.0 * np.pi / N
        else:
            if d in open_dims:
                e = extent[open_dims.index(d)]
                a, b = -e, e
            else:
                a, b = low[d], high[d]
            lo[d], h[d] = a, (b - a) / (N - 1)
    return StateGrid(lo=lo, h=h, dims=np.asarray(points, dtype=np.int64),
                     wrap=np.asarray(spec.wrap, dtype=bool))


def action_set(count: int, spec: ArraySpec) -> np.ndarray:
    """``count`` evenly spaced values per action dimension, bounds included; their product."""
    axes = [np.linspace(lo, hi, count) for lo, hi in zip(spec.low, spec.high)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)
