"""The imports kept inside functions keep their reason: ``rewardlab --help`` loads no numerical
library (``bench/cli.py``), and the executor loads none of the job code before it has started
its workers (``bench/run/executor.py``), nor the optional Dask extra."""

import subprocess
import sys

import pytest


def loaded_after(module: str, names: tuple[str, ...]) -> list[str]:
    """Which of ``names`` are in ``sys.modules`` after importing ``module`` in a fresh
    interpreter."""
    code = (f"import sys, {module}; "
            f"print(' '.join(n for n in {names!r} if n in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return out.stdout.split()


@pytest.mark.parametrize("module, absent", [
    ("bench.cli", ("numpy", "numba", "pyarrow", "pandas", "matplotlib", "bench.plan.registry",
                   "bench.plan.grid", "bench.run.executor")),
    ("bench.run.executor", ("numba", "pyarrow", "pandas", "bench.store.results", "bench.run.runner",
                        "bench.run.worker", "bench.run.dask_executor", "distributed")),
    ("bench.run.dask_executor", ("distributed",)),
])
def test_lazy_imports_stay_out_of_the_light_modules(module, absent):
    assert loaded_after(module, absent) == []


def test_the_worker_module_brings_the_job_code():
    # the counterpart: what the executor leaves out, the worker start (executor._init_worker)
    # imports, so that the first job does not pay for it
    assert loaded_after("bench.run.worker", ("bench.run.runner", "bench.store.results")) == ["bench.run.runner",
                                                                           "bench.store.results"]
