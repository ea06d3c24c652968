"""Viewer logs of every trajectory: a Rerun recording and an MCAP file per block of seeds.

The orchestrator is :mod:`bench.logs.grid_logs` (what is written when, and how a run keeps
the files in step with the Parquet files); the names and places of the files are
:mod:`bench.logs.files`; the writers are :mod:`bench.logs.rerun_log` and
:mod:`bench.logs.mcap_log`. What a plant looks like in a viewer is the plant's own
``scene()`` (:data:`bench.types.Scene`), drawn by :mod:`bench.logs.scenes` and the writers.
"""

from bench.logs.files import (
    BLOCK,
    COMPANIONS,
    FORMATS,
    MODES,
    NAME_RE,
    PAUSE_ENV,
    JobContext,
    Options,
    companion,
    file_name,
    log_dir,
    log_files,
    mcap_complete,
    pause_point,
    pieces,
    runs,
)

_ORCHESTRATOR = ("GridLogs", "check_mcap", "complete", "write_files")


def __getattr__(name: str):
    # The orchestrator brings the store's readers and the runner: the executor imports this
    # package before its workers start and must not load the job code then
    # (tests/harness/test_import_order.py).
    if name in _ORCHESTRATOR:
        from bench.logs import grid_logs
        return getattr(grid_logs, name)
    raise AttributeError(f"module 'bench.logs' has no attribute {name!r}")

__all__ = ["BLOCK", "COMPANIONS", "FORMATS", "MODES", "NAME_RE", "PAUSE_ENV", "GridLogs",
           "JobContext", "Options", "check_mcap", "companion", "complete", "file_name",
           "log_dir", "log_files", "mcap_complete", "pause_point", "pieces", "runs",
           "write_files"]
