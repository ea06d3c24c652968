"""One job of a grid run (a cell and a chunk of its seeds) and its outcome.

Both executors hand these jobs out (:mod:`bench.run.executor`'s local pool and
:mod:`bench.run.dask_executor`'s cluster) to the same job function (:mod:`bench.run.worker`), so the
results are the same. This module is light (no numpy, numba or pyarrow): the parent imports it
before its workers are started.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "NUMBA_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


@dataclass(frozen=True)
class Job:
    cell: int
    seeds: tuple[int, ...]


@dataclass
class JobOutcome:
    job: Job
    trajectories: Any = None
    error: str | None = None
    wall: float = 0.0
    encoded: Any = None
    """The seed files as bytes (``store.encode_seeds``), encoded where the job ran, or
    written there under temporary names (``store.stage_seeds``)."""
    storage: tuple[str, str] | None = None
    """A storage failure where the job ran (problem, fix): the parent stops the run with it."""
    warnings: dict[str, int] | None = None
    """Numeric warnings of the job's plugins, by message (:mod:`bench.run.numeric`)."""


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Worker processes started inside this block use one BLAS/OpenMP/numba thread each."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old
