"""numpy's random draws inside row kernels, from the generators a plugin was given.

A row kernel runs without numba's runtime (``bench.kernels.row_kernel``), where numba's own
``np.random.Generator`` cannot go. It holds each row's generator instead as two addresses
(:func:`addresses`): the generator's bit-generator state and its ``next_uint32`` function, as
numpy's C API exposes them (``bit_generator.ctypes``), and draws through them. The draws are
numpy's (and numba's ``Generator``'s): the same function of the same state, so the Python
generator and the kernel share one stream, draw for draw.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_UINT32_MAX = 0xFFFFFFFF


def addresses(generators: Sequence[np.random.Generator]) -> np.ndarray:
    """(B, 2) int64: per generator the address of its ``next_uint32`` function and of its
    bit generator's state. The generators must outlive every kernel call that uses them."""
    out = np.empty((len(generators), 2), dtype=np.int64)
    for i, g in enumerate(generators):
        c = g.bit_generator.ctypes
        out[i, 0] = ctypes.cast(c.next_uint32, ctypes.c_void_p).value
        out[i, 1] = c.state.value
    return out


@intrinsic
def _call_next_uint32(typingctx, function, state):
    """``next_uint32(state)`` through the function's address (a C function of the state)."""
    sig = types.uint32(types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(64)])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(fn, [args[1]])
    return sig, codegen


@njit(cache=True, inline="always")
def next_uint32(generators, b):  # pragma: no cover - jit
    """The next 32 random bits of row b's generator (``generators`` from :func:`addresses`)."""
    return _call_next_uint32(generators[b, 0], generators[b, 1])


@njit(cache=True, inline="always")
def integers(generators, b, high):  # pragma: no cover - jit
    """``Generator.integers(0, high)`` of row b's generator, 0 < high ≤ 2³²: numpy's bounded
    draw by Lemire's rejection on 32-bit words (``random_bounded_uint64`` with a range below
    2³², as numba's ``Generator.integers`` also computes it)."""
    rng = np.uint64(high - 1)
    if rng == 0:
        return 0
    if rng == _UINT32_MAX:
        return np.int64(next_uint32(generators, b))
    rng_excl = np.uint32(rng) + np.uint32(1)
    m = np.uint64(next_uint32(generators, b)) * np.uint64(rng_excl)
    leftover = m & np.uint64(_UINT32_MAX)
    if leftover < rng_excl:
        threshold = (np.uint32(_UINT32_MAX) - np.uint32(rng)) % rng_excl
        while leftover < threshold:
            m = np.uint64(next_uint32(generators, b)) * np.uint64(rng_excl)
            leftover = m & np.uint64(_UINT32_MAX)
    return np.int64(m >> np.uint64(32))
