"""Angle differences as the LLR measures them: the wrap to (−π, π] of query step 2."""

from __future__ import annotations

import numpy as np

from bench import kernels

TWO_PI = 2.0 * np.pi


@kernels.inline
def _wrap(a):
    """Wrap an angle difference to (−π, π]: one ±2π shift (a single rounding) when that lands
    in (−π, π], else a − 2π·ceil((a − π) / 2π). ``bench.types.wrap_angle`` up to rounding."""
    if a > np.pi:
        b = a - TWO_PI
    elif a <= -np.pi:
        b = a + TWO_PI
    else:
        return a
    if -np.pi < b <= np.pi:
        return b
    return a - TWO_PI * np.ceil((a - np.pi) / TWO_PI)
