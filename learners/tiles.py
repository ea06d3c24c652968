"""Tile coding (Sutton & Barto 2018, §9.5.4): sparse binary features of a few bounded inputs.

``n_tilings`` grids of ``tiles`` intervals per input dimension cover the inputs' box
[low, high]; tiling t is displaced by t · (2j + 1) / n_tilings of a tile width in dimension j
(the asymmetric offsets S&B recommend, after Miller & Glanz). A non-periodic dimension needs
``tiles + 1`` intervals per tiling to cover the box under every offset (values outside the box
are clipped to it); a periodic one (an angle, ``wrap``) has ``tiles`` intervals that wrap
around, so −π and π fall into the same tile. Each tiling activates exactly one feature, plus
an optional always-on bias feature (the last one). Features are returned as indices
``(B, n_active)`` (int64), row i computed from row i alone (a scalar loop per row)::

    coder = TileCoder.from_spec(obs_spec, dims=(0, 1), tiles=8, n_tilings=8)
    idx = coder.indices(obs)             # (B, 9): 8 tiles + bias
    v = w[np.arange(B)[:, None], idx].sum(axis=1)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from bench import kernels
from bench.errors import ConfigError
from bench.types import ArraySpec

MAX_FEATURES = 100_000
"""More features than this is an error (a typo in dims, not a coding anyone wants: weights are
dense per experiment)."""


class TileCoder:
    """Tile coding of the inputs ``dims`` of a (B, d) array; see the module docstring."""

    def __init__(self, low: Sequence[float], high: Sequence[float],
                 wrap: Sequence[bool] | None = None, dims: Sequence[int] | None = None,
                 tiles: int | Sequence[int] = 8, n_tilings: int = 8, bias: bool = True) -> None:
        low = np.asarray(low, dtype=np.float64)
        high = np.asarray(high, dtype=np.float64)
        dims = tuple(range(low.size)) if not dims else tuple(int(d) for d in dims)
        wrap = np.zeros(low.size, bool) if wrap is None else np.asarray(wrap, dtype=bool)
        if any(d < 0 or d >= low.size for d in dims) or len(set(dims)) != len(dims):
            raise ConfigError(f"tile coding: dims {dims} do not select distinct columns of "
                              f"{low.size} inputs", f"use column numbers 0 .. {low.size - 1}")
        self.dims = np.asarray(dims, dtype=np.int64)
        self.low = low[self.dims]
        self.high = high[self.dims]
        if not (np.isfinite(self.low).all() and np.isfinite(self.high).all()
                and (self.high > self.low).all()):
            raise ConfigError("tile coding needs finite bounds low < high for every tiled input",
                              "give the inputs finite bounds (or choose dims)")
        k = len(dims)
        tiles = np.broadcast_to(np.asarray(tiles, dtype=np.int64), (k,)).copy()
        if (tiles < 1).any() or n_tilings < 1:
            raise ConfigError("tile coding: tiles and n_tilings must be >= 1", "use >= 1")
        self.tiles = tiles
        self.n_tilings = int(n_tilings)
        self.wrap = wrap[self.dims].copy()
        self.bins = np.where(self.wrap, tiles, tiles + 1)
        per_tiling = int(np.prod(self.bins))
        self.strides = np.ones(k, dtype=np.int64)
        for j in range(k - 2, -1, -1):
            self.strides[j] = self.strides[j + 1] * self.bins[j + 1]
        self.per_tiling = per_tiling
        self.bias = bool(bias)
        self.n_features = self.n_tilings * per_tiling + int(self.bias)
        if self.n_features > MAX_FEATURES:
            raise ConfigError(f"tile coding: {self.n_features} features for {k} inputs",
                              "tile fewer inputs (dims) or use fewer tiles")
        self.n_active = self.n_tilings + int(self.bias)
        # offsets[t, j] in tile widths, in [0, 1)
        t = np.arange(self.n_tilings)[:, None]
        j = np.arange(k)[None, :]
        self.offsets = np.mod(t * (2 * j + 1), self.n_tilings) / self.n_tilings
        self.scale = tiles / (self.high - self.low)

    @classmethod
    def from_spec(cls, spec: ArraySpec, dims: Sequence[int] | None = None,
                  tiles: int | Sequence[int] = 8, n_tilings: int = 8,
                  bias: bool = True) -> TileCoder:
        """Bounds and periodicity from an :class:`~bench.types.ArraySpec` (its ``wrap``)."""
        return cls(spec.low, spec.high, spec.wrap, dims, tiles, n_tilings, bias)

    def indices(self, x: np.ndarray) -> np.ndarray:
        """Active feature indices (B, n_active), int64; the bias is the last column."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        out = np.empty((x.shape[0], self.n_active), dtype=np.int64)
        _tile_rows(x, self.dims, self.low, self.scale, self.wrap, self.tiles, self.bins,
                   self.strides, self.offsets, self.per_tiling, self.bias, self.n_features, out)
        return out

    def kernel_args(self) -> TileState:
        """The arguments of ``_tile_row`` after x, before out (for row kernels:
        :func:`tile_features`)."""
        return TileState(self.dims, self.low, self.scale, self.wrap, self.tiles, self.bins,
                         self.strides, self.offsets, int(self.per_tiling), bool(self.bias),
                         int(self.n_features))

    def dense(self, x: np.ndarray) -> np.ndarray:
        """The binary feature vectors (B, n_features) (for tests and small problems)."""
        idx = self.indices(x)
        out = np.zeros((x.shape[0], self.n_features))
        out[np.arange(x.shape[0])[:, None], idx] = 1.0
        return out


@kernels.row_kernel
def _tile_row(x, dims, low, scale, wrap, tiles, bins, strides, offsets, per_tiling, bias,
              n_features, out):  # pragma: no cover - jit
    """The active features of one row x (d,) into out (n_active,): ``indices`` of one row
    (the batched call and the compiled trial loops both use it)."""
    k = dims.shape[0]
    n_tilings = offsets.shape[0]
    for t in range(n_tilings):
        index = t * per_tiling
        for j in range(k):
            s = (x[dims[j]] - low[j]) * scale[j]
            if wrap[j]:
                c = int(np.floor(s + offsets[t, j])) % tiles[j]
            else:
                s = min(max(s, 0.0), float(tiles[j]))
                c = min(int(np.floor(s + offsets[t, j])), bins[j] - 1)
            index += c * strides[j]
        out[t] = index
    if bias:
        out[n_tilings] = n_features - 1


@kernels.jit
def _tile_rows(x, dims, low, scale, wrap, tiles, bins, strides, offsets, per_tiling, bias,
               n_features, out):  # pragma: no cover - jit
    for i in range(x.shape[0]):
        _tile_row(x[i], dims, low, scale, wrap, tiles, bins, strides, offsets, per_tiling, bias,
                  n_features, out[i])


class TileState(NamedTuple):
    """A tile coder's arrays as ``_tile_row`` reads them (``TileCoder.kernel_args``)."""

    dims: np.ndarray
    low: np.ndarray
    scale: np.ndarray
    wrap: np.ndarray
    tiles: np.ndarray
    bins: np.ndarray
    strides: np.ndarray
    offsets: np.ndarray
    per_tiling: int
    bias: bool
    n_features: int


@kernels.inline
def tile_features(t, x, out):  # pragma: no cover - jit
    """The active features of one row x into out (``_tile_row`` with the coder ``t``)."""
    _tile_row(x, t.dims, t.low, t.scale, t.wrap, t.tiles, t.bins, t.strides, t.offsets,
              t.per_tiling, t.bias, t.n_features, out)
