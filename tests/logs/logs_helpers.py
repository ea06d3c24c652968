"""Helpers of the log tests: subprocess environment, the CLI, readers of both formats."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[2]


def env(**extra: str) -> dict[str, str]:
    out = {**os.environ, "PYTHONPATH": str(ROOT), **extra}
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        out.pop(var, None)
    return out


def rewardlab(*args: str, **extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bench", *args], capture_output=True,
                          text=True, env=env(**extra), cwd=ROOT)


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env())


# ------------------------------------------------------------------ readers

def log_files(root: Path, ext: str) -> list[Path]:
    return sorted(root.rglob(f"logs/seeds-*.{ext}"))


def seed_range(path: Path) -> list[int]:
    first, last = path.name.split(".")[0].split("-")[1:]
    return list(range(int(first), int(last) + 1))


def parquet(cell: Path, seed: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The step and trial tables of one stored seed, as NumPy columns."""
    steps = pq.read_table(cell / "seeds" / f"seed-{seed:06d}.steps.parquet")
    trials = pq.read_table(cell / "seeds" / f"seed-{seed:06d}.trials.parquet")
    return ({c: steps.column(c).to_numpy(zero_copy_only=False) for c in steps.column_names},
            {c: trials.column(c).to_numpy(zero_copy_only=False) for c in trials.column_names})


def read_rrd(path: Path) -> dict[str, Any]:
    """Every chunk of the recording through ``rerun.chunk.RrdReader``: entity -> columns
    (timelines and ``values``) for the temporal data, entity -> static columns, and the
    recording's and the blueprint's entries."""
    from rerun.chunk import RrdReader
    reader = RrdReader(path)
    (recording,) = reader.recordings()
    temporal: dict[str, dict[str, list]] = {}
    static: dict[str, dict[str, Any]] = {}
    timelines: set[str] = set()
    for chunk in reader.stream(store=recording).to_chunks():
        batch = chunk.to_record_batch()
        cols = {n: batch.column(i) for i, n in enumerate(batch.schema.names)
                if not n.startswith("rerun.controls")}
        timelines |= set(chunk.timeline_names)
        if chunk.is_static:
            static.setdefault(chunk.entity_path, {}).update(
                {n: c.to_pylist() for n, c in cols.items()})
            continue
        into = temporal.setdefault(chunk.entity_path, {})
        for name, col in cols.items():
            if name == "Scalars:scalars":
                flat = col.flatten().to_numpy(zero_copy_only=False)
                assert len(flat) == len(col), "one scalar per row"
                into.setdefault("values", []).append(flat)
            elif name in ("trial", "step"):
                into.setdefault(name, []).append(col.to_numpy())
            elif name == "time":
                into.setdefault(name, []).append(col.cast("int64").to_numpy())
    data = {}
    for entity, cols in temporal.items():
        table = {k: np.concatenate(v) for k, v in cols.items()}
        # Rerun's data model is unordered (the SDK sorts an unsorted chunk by one of its
        # timelines): put the rows in (trial, step) order, the order of the Parquet rows.
        keys = [table[k] for k in ("step", "trial") if k in table]
        order = np.lexsort(keys) if keys else np.arange(len(table["values"]))
        data[entity] = {k: v[order] for k, v in table.items()}
    blueprints = reader.blueprints()
    bp_chunks = [c for b in blueprints for c in reader.stream(store=b).to_chunks()]
    return {"recording": recording, "data": data, "static": static, "timelines": timelines,
            "blueprints": blueprints, "blueprint_chunks": bp_chunks}


def blueprint_rows(chunks: list) -> dict[str, dict[str, Any]]:
    """Blueprint entity -> its components (first row), e.g. the views' origins and queries."""
    out: dict[str, dict[str, Any]] = {}
    for c in chunks:
        batch = c.to_record_batch()
        row = {n: batch.column(i).to_pylist()[0] for i, n in enumerate(batch.schema.names)
               if not n.startswith("rerun.controls") and n not in ("blueprint", "log_time")}
        out.setdefault(c.entity_path, {}).update(row)
    return out


def arm_mcap_messages(experiments: int, logged: int, trials: int, steps: int) -> int:
    """Messages of an arm job's .mcap: the JSON step and learning messages, one
    foxglove.FrameTransforms per stored step row and one foxglove.SceneUpdate per experiment."""
    return experiments * logged * (steps + 1) + experiments * trials + logged * (steps + 1) \
        + experiments


def read_mcap(path: Path) -> dict[str, Any]:
    """Summary, header, metadata and every message (decoded JSON; the raw bytes of the other
    channels) via ``mcap.reader``; the messages are read twice: seeking (summary, indexes) and
    non-seeking (CRC checks)."""
    from mcap.reader import NonSeekingReader, make_reader
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(channel.topic, schema.name, msg.log_time, msg.publish_time, msg.sequence,
                     json.loads(msg.data) if channel.message_encoding == "json" else msg.data)
                    for schema, channel, msg in reader.iter_messages()]
    with open(path, "rb") as fh:
        streamed = [(c.topic, m.log_time, m.data) for _, c, m in
                    NonSeekingReader(fh, validate_crcs=True).iter_messages()]
    return {"summary": summary, "header": header, "metadata": metadata, "messages": messages,
            "streamed": streamed}
