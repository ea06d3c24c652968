"""MCAP files (``.mcap``) of one job: JSON messages with JSON schemas, zstd-compressed chunks.

Channels, two per experiment (one schema per channel)::

    /exp/007/step      schema rewardlab.Step, one message per stored step row k = 0 … steps:
                       {"trial", "step", "state": {name: x_k}, "action": {name: u_k},
                        "reward": r_{k+1}, "reward_components": {...}, "event": {...}}
                       (action, reward and their parts are null at k = steps, as in Parquet;
                        a non-finite value is null)
    /exp/007/learning  schema rewardlab.Trial, one message per trial:
                       {"trial", "return", "discounted_return", "diverged", "diag": {...}}

``log_time`` = ``publish_time`` = the interaction time of the sample in nanoseconds,
``(trial · steps + step) · round(dt · 1e9)``; a trial's learning message is at the end of the
trial. Messages are in log-time order (ties: trial, then steps before the trial's learning
message, then experiment), so a trial plays back in real time. ``--log final`` keeps the step
messages of the final trial only (the learning channel keeps every trial). Message count of a
file: experiments × logged trials × (steps + 1) step messages + experiments × trials learning
messages. One metadata record ``rewardlab`` holds the resolved cell, the seeds, the log mode,
the trajectory info and the package versions. No wall-clock time is written: the same run
gives byte-identical files.

The writer: ``mcap.writer.Writer.add_message`` costs about 5 µs per message in Python, which
is 15 s for the 3 M step messages of ``engel2014``, more than the run itself may grow. So the
Message and MessageIndex records, the only ones written per message, are packed with NumPy and
Arrow (``binary_join_element_wise`` builds every JSON text and record of a block at once), and
every other record (Header, Schema, Channel, Metadata, Chunk, ChunkIndex, Statistics, summary
offsets, Footer) is serialised by ``mcap.records``. Tests read the files back with
``mcap.reader.make_reader`` and the non-seeking reader with CRC checks.

Sources are columnar batches of messages (:class:`Batch`) on declared channels
(:class:`ChannelSpec`). A navigation-like plant (:mod:`bench.logs.nav`) adds, after the JSON
channels, ``/exp/NNN/pose`` (``geometry_msgs/msg/PoseStamped``) and ``/exp/NNN/goal``
(``geometry_msgs/msg/PointStamped``) with schema encoding ``ros2msg`` (the standard message
definitions) and message encoding ``cdr`` (:func:`nav_sources`). The CDR bytes are packed with
NumPy (the layout is fixed), and :func:`bench.logs.nav.check` compares them once per process
with mcap-ros2-support's own encoder; mcap-ros2-support's ``Writer`` costs its per-message
``add_message`` plus a Python encoder call, and writes a file of its own. The profile stays
``""``: the ros2 profile requires every channel to be CDR.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

if TYPE_CHECKING:
    from bench.logs import JobContext
    from bench.runner import Trajectories

CHUNK_SIZE = 1 << 20          # uncompressed bytes per chunk (as mcap.writer.Writer)
ZSTD_LEVEL = 1                # faster than 3 and, on these JSON messages, smaller
BLOCK_MESSAGES = 40_000      # messages built at once: bounds the memory (and page faults)
STEP_SCHEMA = "rewardlab.Step"
TRIAL_SCHEMA = "rewardlab.Trial"
_HEADER = np.dtype([("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"),
                    ("log", "<u8"), ("pub", "<u8")])  # packed: the 31 bytes before the data
assert _HEADER.itemsize == 31


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str
    schema_encoding: str      # "jsonschema" (or "ros2msg")
    schema_data: bytes
    message_encoding: str     # "json" (or "cdr")
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class Batch:
    """Messages in columns. ``parts`` concatenated element-wise give each message's data:
    each part is an Arrow string/binary array (one value per message) or a literal bytes."""

    channel: np.ndarray       # index into the channel list (0-based)
    log_time: np.ndarray      # uint64 ns
    sequence: np.ndarray      # uint32
    group: np.ndarray         # int64 tie-break after log_time (then channel)
    parts: list[Any]

    def __len__(self) -> int:
        return len(self.log_time)


# ------------------------------------------------------------------ JSON text, columnar

def _num(values: np.ndarray) -> pa.Array:
    """Shortest round-trip decimal text of float64 values; null for NaN and ±inf."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    text = pc.cast(pa.array(values), pa.string())
    bad = ~np.isfinite(values)
    if bad.any():
        text = pc.if_else(pa.array(bad), pa.scalar("null"), text)
    return text


def _int(values: np.ndarray) -> pa.Array:
    return pc.cast(pa.array(np.ascontiguousarray(values, dtype=np.int64)), pa.string())


def _key(name: str) -> str:
    return json.dumps(str(name))


def _obj(prefix: str, names: Sequence[str], columns: Sequence[Any]) -> list[Any]:
    """Parts of ``prefix{"a":col0,"b":col1}``."""
    parts: list[Any] = []
    for i, (name, col) in enumerate(zip(names, columns)):
        parts.append(("{" if i == 0 else ",") + _key(name) + ":")
        parts.append(col)
    if not parts:
        return [prefix + "{}"]
    parts[0] = prefix + parts[0]
    parts.append("}")
    return parts


def _number(desc: str) -> dict[str, Any]:
    return {"type": ["number", "null"], "description": desc}


def _object(desc: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "description": desc, "properties": props,
            "required": list(props)}


def step_schema(info: dict[str, Any]) -> dict[str, Any]:
    state = {n: _number(f"x_k.{n} [{u}]") for n, u in zip(info["state_names"],
                                                          info["state_units"])}
    action = {n: _number(f"applied u_k.{n} [{u}]; null at k = steps")
              for n, u in zip(info["action_names"], info["action_units"])}
    parts = {n: _number(f"part {n} of the reward; null at k = steps")
             for n in info.get("component_names", [])}
    events = {n: _number(f"plant event {n} of the step; null at k = steps")
              for n in info.get("event_names", [])}
    props = {
        "trial": {"type": "integer", "description": "trial index (the last one is the greedy "
                                                     "test when greedy_final)"},
        "step": {"type": "integer", "description": "k = 0 … steps within the trial"},
        "state": _object("state x_k", state),
        "action": _object("applied (saturated) action u_k", action),
        "reward": _number("r_{k+1} = rho(x_k, u_k, x_{k+1}); null at k = steps"),
        "reward_components": _object("the reward's additive parts", parts),
        "event": _object("the plant's events", events),
    }
    return {"title": STEP_SCHEMA, "description": "one stored step row of one experiment",
            "type": "object", "properties": props, "required": list(props)}


def trial_schema(diag_names: Sequence[str]) -> dict[str, Any]:
    props = {
        "trial": {"type": "integer", "description": "trial index"},
        "return": _number("undiscounted return of the trial (the learning curve)"),
        "discounted_return": _number("sum of gamma^k r_{k+1}"),
        "diverged": {"type": "boolean", "description": "the experiment has diverged by now"},
        "diag": _object("learner diagnostics, per-trial means",
                        {n: _number(n) for n in diag_names}),
    }
    return {"title": TRIAL_SCHEMA, "description": "one trial record of one experiment",
            "type": "object", "properties": props, "required": list(props)}


def _schema_bytes(schema: dict[str, Any]) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()


def json_sources(traj: Trajectories, ctx: JobContext,
                 extra: Callable[[list[int]], list[Batch]] | None = None
                 ) -> tuple[list[ChannelSpec], Callable[[], Iterator[list[Batch]]]]:
    """The step and learning channels of every experiment, and their messages in blocks of
    trials in time order. ``extra(trials)``: more batches of the logged ``trials`` of a block
    (on channels declared after these, see :func:`nav_sources`)."""
    info = traj.info
    B, T, S1, n = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    seeds = [int(s) for s in traj.seeds]
    state_names = list(info["state_names"])
    action_names = list(info["action_names"])
    comp_names = list(traj.components)
    event_names = list(traj.events)
    diag_names = list(traj.diagnostics)
    step_data = _schema_bytes(step_schema({**info, "component_names": comp_names,
                                           "event_names": event_names}))
    trial_data = _schema_bytes(trial_schema(diag_names))
    channels: list[ChannelSpec] = []
    for seed in seeds:
        meta = {"experiment": str(seed), "seed": str(seed)}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/step", STEP_SCHEMA, "jsonschema",
                                    step_data, "json", meta))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/learning", TRIAL_SCHEMA, "jsonschema",
                                    trial_data, "json", meta))
    logged = list(range(T)) if ctx.mode == "all" else [T - 1]
    per_trial = B * S1
    diverged_at = np.where(traj.diverged_trial >= 0, traj.diverged_trial, T)

    def padded(a: np.ndarray) -> np.ndarray:  # (B, t, S) -> (B, t, S+1), NaN at k = S
        out = np.full(a.shape[:2] + (S1,), np.nan)
        out[:, :, :S] = a
        return out

    def ordered(a: np.ndarray) -> np.ndarray:  # (B, t, S+1) -> flat in (trial, step, exp) order
        return np.ascontiguousarray(a.transpose(1, 2, 0)).reshape(-1)

    def steps(trials: list[int]) -> Batch:
        tr = np.asarray(trials)
        nt = len(tr)
        trial = np.repeat(tr, per_trial)
        step = np.tile(np.repeat(np.arange(S1), B), nt)
        b = np.tile(np.arange(B), nt * S1)
        parts: list[Any] = ['{"trial":', _int(trial), ',"step":', _int(step)]
        parts += _obj(',"state":', state_names,
                      [_num(ordered(traj.states[:, tr][..., j])) for j in range(n)])
        parts += _obj(',"action":', action_names,
                      [_num(ordered(padded(traj.actions[:, tr][..., j])))
                       for j in range(len(action_names))])
        parts += [',"reward":', _num(ordered(padded(traj.rewards[:, tr])))]
        parts += _obj(',"reward_components":', comp_names,
                      [_num(ordered(padded(traj.components[c][:, tr]))) for c in comp_names])
        parts += _obj(',"event":', event_names,
                      [_num(ordered(padded(traj.events[e][:, tr]))) for e in event_names])
        parts.append("}")
        seq = np.searchsorted(np.asarray(logged), trial) * S1 + step
        return Batch(channel=2 * b, log_time=((trial * S + step) * dt_ns).astype(np.uint64),
                     sequence=seq.astype(np.uint32), group=2 * trial, parts=parts)

    def learning(trials: list[int]) -> Batch:
        tr = np.asarray(trials)
        trial = np.repeat(tr, B)
        b = np.tile(np.arange(B), len(tr))

        def per(a: np.ndarray) -> np.ndarray:  # (B, T) -> (trial, exp) order
            return np.ascontiguousarray(a[:, tr].T).reshape(-1)

        div = trial >= diverged_at[b]
        parts: list[Any] = ['{"trial":', _int(trial), ',"return":', _num(per(traj.returns)),
                            ',"discounted_return":', _num(per(traj.discounted)),
                            ',"diverged":', pc.if_else(pa.array(div), "true", "false")]
        parts += _obj(',"diag":', diag_names, [_num(per(traj.diagnostics[d]))
                                               for d in diag_names])
        parts.append("}")
        return Batch(channel=2 * b + 1, log_time=((trial + 1) * S * dt_ns).astype(np.uint64),
                     sequence=trial.astype(np.uint32), group=2 * trial + 1, parts=parts)

    def blocks() -> Iterator[list[Batch]]:
        wanted = set(logged)
        for trials in trial_blocks(T, wanted, per_trial, B):
            here = [t for t in trials if t in wanted]
            yield ([steps(here)] + (extra(here) if extra else []) if here else []) \
                + [learning(trials)]

    return channels, blocks


def _binary(rows: np.ndarray) -> pa.Array:
    """(N, size) uint8 -> a binary array of N values of ``size`` bytes."""
    N, size = rows.shape
    return pa.Array.from_buffers(pa.large_binary(), N, [
        None, pa.py_buffer(np.arange(N + 1, dtype=np.int64) * size),
        pa.py_buffer(np.ascontiguousarray(rows).tobytes())])


def nav_sources(traj: Trajectories, ctx: JobContext, scene: Any, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """The ROS 2 pose and goal channels of every experiment (see :mod:`bench.logs.nav`), their
    channel indices from ``offset``, and the batches of a list of logged trials."""
    from bench.logs import nav
    nav.check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    logged = list(range(T)) if ctx.mode == "all" else [T - 1]
    every = nav.stride(len(logged), S)
    ks = nav.pose_steps(S, every)
    st = traj.states
    # goal rows of every logged trial, and each one's sequence number on its channel
    gmask = np.stack([nav.goal_rows(st[b][logged][..., scene.goal_x],
                                    st[b][logged][..., scene.goal_y]) for b in range(B)])
    gseq = np.cumsum(gmask.reshape(B, -1), axis=1).reshape(gmask.shape) - 1
    where = {t: i for i, t in enumerate(logged)}
    channels: list[ChannelSpec] = []
    for seed in (int(s) for s in traj.seeds):
        meta = {"experiment": str(seed), "seed": str(seed), "frame_id": nav.FRAME_ID}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/pose", nav.POSE_TYPE, "ros2msg",
                                    nav.POSE_MSGDEF.encode(), "cdr",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/goal", nav.POINT_TYPE, "ros2msg",
                                    nav.POINT_MSGDEF.encode(), "cdr", meta))

    def batches(trials: list[int]) -> list[Batch]:
        out = []
        tr = np.asarray(trials)
        li = np.asarray([where[t] for t in trials])
        for b in range(B):
            # poses: the rows k in ks of each trial, in (trial, k) order
            rows = st[b][tr][:, ks]                                     # (nt, nk, n)
            trial = np.repeat(tr, len(ks))
            k = np.tile(ks, len(tr))
            t_ns = ((trial * S + k) * dt_ns).astype(np.uint64)
            flat = rows.reshape(-1, rows.shape[-1])
            data = nav.cdr_stamped(t_ns, nav.pose_doubles(flat[:, scene.x], flat[:, scene.y],
                                                          flat[:, scene.theta]))
            seq = np.repeat(li, len(ks)) * len(ks) + np.tile(np.arange(len(ks)), len(tr))
            out.append(Batch(channel=np.full(len(k), offset + 2 * b), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[_binary(data)]))
            # goals: the first row of each trial and every change
            m = gmask[b][li]                                            # (nt, S1)
            ti, kk = np.nonzero(m)
            trial = tr[ti]
            t_ns = ((trial * S + kk) * dt_ns).astype(np.uint64)
            g = st[b][trial, kk]
            data = nav.cdr_stamped(t_ns, nav.point_doubles(g[:, scene.goal_x],
                                                           g[:, scene.goal_y]))
            out.append(Batch(channel=np.full(len(kk), offset + 2 * b + 1), log_time=t_ns,
                             sequence=gseq[b][li][ti, kk].astype(np.uint32), group=2 * trial,
                             parts=[_binary(data)]))
        return out

    return channels, batches


# ------------------------------------------------------------------ the writer

class _Out:
    """A file with its offset and the CRC of the data section so far."""

    def __init__(self, fh: BinaryIO) -> None:
        self.fh = fh
        self.offset = 0
        self.crc = 0

    def write(self, data: bytes | memoryview) -> None:
        self.fh.write(data)
        self.offset += len(data)
        self.crc = zlib.crc32(data, self.crc)


def _record(obj: Any) -> bytes:
    from mcap.data_stream import RecordBuilder
    builder = RecordBuilder()
    obj.write(builder)
    return builder.end()


def trial_blocks(T: int, logged: set[int], logged_cost: int, other_cost: int,
                 limit: int = BLOCK_MESSAGES) -> Iterator[list[int]]:
    """Consecutive runs of the T trials of about ``limit`` messages each (at least one trial):
    a trial whose steps are logged costs ``logged_cost`` messages, any other (its learning-curve
    point only, e.g. every trial but the last under --log final) ``other_cost``. With every
    trial logged this is runs of ⌊limit / logged_cost⌋ trials."""
    block: list[int] = []
    total = 0
    for t in range(T):
        cost = logged_cost if t in logged else other_cost
        if block and total + cost > limit:
            yield block
            block, total = [], 0
        block.append(t)
        total += cost
    if block:
        yield block


def _merge(batches: Sequence[Batch]) -> tuple[np.ndarray, np.ndarray, pa.Array]:
    """Sort one block's messages by (log_time, group, channel); build their Message records.

    Returns the channel indices and log times in file order and the records (large_binary)."""
    from mcap.opcode import Opcode
    records = []
    for batch in batches:
        parts = [p.cast(pa.large_binary()) if isinstance(p, pa.Array)
                 else pa.scalar(p.encode() if isinstance(p, str) else p, pa.large_binary())
                 for p in batch.parts]
        N = len(batch)
        size = np.zeros(N, dtype=np.int64)
        for p in parts:
            if isinstance(p, pa.Array):
                size += pc.binary_length(p).to_numpy(zero_copy_only=False)
            else:
                size += len(p.as_py())
        hdr = np.empty(N, dtype=_HEADER)
        hdr["op"] = int(Opcode.MESSAGE)
        hdr["len"] = 22 + size
        hdr["channel"] = batch.channel + 1
        hdr["seq"] = batch.sequence
        hdr["log"] = batch.log_time
        hdr["pub"] = batch.log_time
        head = pa.Array.from_buffers(pa.large_binary(), N, [
            None, pa.py_buffer(np.arange(N + 1, dtype=np.int64) * _HEADER.itemsize),
            pa.py_buffer(hdr.tobytes())])
        records.append(pc.binary_join_element_wise(head, *parts,
                                                   pa.scalar(b"", pa.large_binary())))
    channel = np.concatenate([b.channel for b in batches]).astype(np.int64)
    log_time = np.concatenate([b.log_time for b in batches]).astype(np.uint64)
    group = np.concatenate([b.group for b in batches]).astype(np.int64)
    order = np.lexsort((channel, group, log_time))
    merged = pa.concat_arrays(records)
    if not np.array_equal(order, np.arange(len(order))):
        merged = merged.take(pa.array(order))
    return channel[order], log_time[order], merged


def _message_indexes(channel: np.ndarray, log_time: np.ndarray, rel: np.ndarray,
                     base: int) -> tuple[bytes, dict[int, int]]:
    """MessageIndex records of one chunk (by channel id) and their file offsets."""
    from mcap.opcode import Opcode
    order = np.argsort(channel, kind="stable")
    ch = channel[order]
    cuts = np.flatnonzero(np.diff(ch)) + 1
    out = bytearray()
    offsets: dict[int, int] = {}
    for idx in np.split(order, cuts):
        cid = int(channel[idx[0]]) + 1
        pairs = np.empty((len(idx), 2), dtype="<u8")
        pairs[:, 0] = log_time[idx]
        pairs[:, 1] = rel[idx]
        body = pairs.tobytes()
        offsets[cid] = base + len(out)
        out += struct.pack("<BQHI", int(Opcode.MESSAGE_INDEX), 2 + 4 + len(body), cid, len(body))
        out += body
    return bytes(out), offsets


def write_file(fh: BinaryIO, channels: Sequence[ChannelSpec], batches: Iterable[list[Batch]],
               metadata: Sequence[tuple[str, dict[str, str]]], profile: str, library: str,
               pause: Callable[[], None] | None = None) -> dict[str, int]:
    """Write a complete MCAP file. ``batches`` yields blocks of batches in time order (each
    block's messages sort after the previous block's). Returns counts (messages, chunks)."""
    import zstandard
    from mcap.opcode import Opcode
    from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                              MetadataIndex, Schema, Statistics, SummaryOffset)
    from mcap.writer import MCAP0_MAGIC

    out = _Out(fh)
    out.write(MCAP0_MAGIC)
    out.write(_record(Header(profile=profile, library=library)))
    schema_ids: dict[tuple[str, str, bytes], int] = {}
    schemas: list[Schema] = []
    chans: list[Channel] = []
    for spec in channels:
        skey = (spec.schema_name, spec.schema_encoding, spec.schema_data)
        if skey not in schema_ids:
            schema_ids[skey] = len(schemas) + 1
            schemas.append(Schema(id=schema_ids[skey], name=spec.schema_name,
                                  encoding=spec.schema_encoding, data=spec.schema_data))
            out.write(_record(schemas[-1]))
        chans.append(Channel(id=len(chans) + 1, topic=spec.topic,
                             message_encoding=spec.message_encoding,
                             schema_id=schema_ids[skey], metadata=dict(spec.metadata)))
        out.write(_record(chans[-1]))
    meta_index: list[MetadataIndex] = []
    for name, data in metadata:
        rec = _record(Metadata(name=name, metadata=dict(data)))
        meta_index.append(MetadataIndex(offset=out.offset, length=len(rec), name=name))
        out.write(rec)

    compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    chunk_index: list[ChunkIndex] = []
    counts = np.zeros(len(channels), dtype=np.int64)
    t_min, t_max, n_msgs = None, 0, 0
    for block_no, block in enumerate(batches):
        if not block or not sum(len(b) for b in block):
            continue
        channel, log_time, recs = _merge(block)
        counts += np.bincount(channel, minlength=len(channels))
        n_msgs += len(channel)
        t_min = int(log_time[0]) if t_min is None else min(t_min, int(log_time[0]))
        t_max = max(t_max, int(log_time.max()))
        bufs = recs.buffers()
        offs = np.frombuffer(bufs[1], dtype=np.int64)[recs.offset:recs.offset + len(recs) + 1]
        data = memoryview(bufs[2])
        i, N = 0, len(recs)
        while i < N:
            j = int(np.searchsorted(offs, offs[i] + CHUNK_SIZE, side="left"))
            j = min(max(j, i + 1), N)
            raw = data[int(offs[i]):int(offs[j])]
            packed = compressor.compress(raw)
            chunk = Chunk(compression="zstd", data=packed,
                          message_start_time=int(log_time[i:j].min()),
                          message_end_time=int(log_time[i:j].max()),
                          uncompressed_crc=zlib.crc32(raw), uncompressed_size=len(raw))
            start = out.offset
            rec = _record(chunk)
            out.write(rec)
            index, idx_offsets = _message_indexes(channel[i:j], log_time[i:j],
                                                  offs[i:j] - offs[i], out.offset)
            out.write(index)
            chunk_index.append(ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time, chunk_start_offset=start,
                chunk_length=len(rec), message_index_offsets=idx_offsets,
                message_index_length=len(index), compression="zstd",
                compressed_size=len(packed), uncompressed_size=len(raw)))
            i = j
        if block_no == 0 and pause is not None:
            fh.flush()
            pause()

    out.write(_record(DataEnd(data_section_crc=out.crc)))
    summary_start = out.offset
    summary = bytearray()
    offsets: list[SummaryOffset] = []

    def group(opcode: int, records: Iterable[Any]) -> None:
        begin = len(summary)
        for r in records:
            summary.extend(_record(r))
        if len(summary) > begin:
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=len(summary) - begin))

    stats = Statistics(message_count=n_msgs, schema_count=len(schemas),
                       channel_count=len(chans), attachment_count=0,
                       metadata_count=len(meta_index), chunk_count=len(chunk_index),
                       message_start_time=t_min or 0, message_end_time=t_max,
                       channel_message_counts={c.id: int(counts[c.id - 1]) for c in chans
                                               if counts[c.id - 1]})
    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, chans)
    group(Opcode.STATISTICS, [stats])
    group(Opcode.CHUNK_INDEX, chunk_index)
    group(Opcode.METADATA_INDEX, meta_index)
    summary_offset_start = summary_start + len(summary)
    for o in offsets:
        summary.extend(_record(o))
    crc = zlib.crc32(bytes(summary))
    crc = zlib.crc32(struct.pack("<BQQQ", int(Opcode.FOOTER), 20, summary_start,
                                 summary_offset_start), crc)
    out.write(bytes(summary))
    out.write(_record(Footer(summary_start=summary_start,
                             summary_offset_start=summary_offset_start, summary_crc=crc)))
    out.write(MCAP0_MAGIC)
    return {"messages": n_msgs, "chunks": len(chunk_index)}


def library_id(versions: dict[str, str], ros2: bool = False) -> str:
    from mcap.writer import LIBRARY_IDENTIFIER
    out = f"rewardlab/{versions.get('rewardlab', '?')} {LIBRARY_IDENTIFIER}"
    if ros2:
        from mcap_ros2 import __version__
        out += f" mcap-ros2-support/{__version__}"
    return out


def job_metadata(traj: Trajectories, ctx: JobContext, scene: Any = None
                 ) -> list[tuple[str, dict[str, str]]]:
    """The ``rewardlab`` metadata record: keys in a fixed order, values JSON text."""
    info = traj.info
    nav: dict[str, str] = {}
    if scene is not None:
        from bench.logs import nav as nav_mod
        T, S = traj.states.shape[1], traj.states.shape[2] - 1
        every = nav_mod.stride(T if ctx.mode == "all" else 1, S)
        nav = {"navigation": json.dumps({
            "pose_channel": "/exp/NNN/pose", "goal_channel": "/exp/NNN/goal",
            "frame_id": nav_mod.FRAME_ID, "pose_every_steps": every,
            "goal": "first row of each logged trial and every change",
            "arena_half": scene.half, "obstacles": [list(o) for o in scene.obstacles]},
            sort_keys=True)}
    return [("rewardlab", {
        "grid": ctx.grid,
        "cell_key": ctx.key,
        "label": ctx.label,
        "cell": ctx.cell_json,
        "seeds": json.dumps([int(s) for s in traj.seeds]),
        "log": ctx.mode,
        "trajectory_info": json.dumps(info, sort_keys=True),
        "time": "log_time = publish_time = (trial * steps + step) * round(dt * 1e9) ns; "
                "a trial's learning message at (trial + 1) * steps * dt",
        "channels": "/exp/NNN/step (rewardlab.Step, one per stored step row), "
                    "/exp/NNN/learning (rewardlab.Trial, one per trial)",
        "versions": json.dumps(ctx.versions, sort_keys=True),
        **nav,
    })]


def write(path: Path, traj: Trajectories, ctx: JobContext) -> dict[str, int]:
    """Write the MCAP file of ``traj`` (the job's seeds) to ``path``, and its companions
    (:data:`bench.logs.COMPANIONS`) beside it: the Foxglove layout and, for a navigation-like
    plant, the ROS 2 bag (:mod:`bench.logs.ros2bag`). The companions are complete, under their
    final names, before this file is: its rename is the commit point of the three."""
    from bench import atomic
    from bench.logs import companion, foxglove, nav, pause_point, ros2bag
    scene = nav.scene_from_json(traj.info, ctx.cell_json)
    arm = foxglove.arm_scene(traj.info, ctx.cell_json)
    folder = Path(path).parent
    atomic.write_text(companion(folder, ctx.first, ctx.last, "mcap", foxglove.LAYOUT_SUFFIX),
                      foxglove.layout(traj, ctx, arm, scene))
    if scene is not None:
        atomic.write_with(companion(folder, ctx.first, ctx.last, "mcap", ros2bag.SUFFIX),
                          lambda tmp: ros2bag.write(tmp, traj, ctx, scene))
    offset = 2 * len(traj.seeds)
    extra_channels: list[ChannelSpec] = []
    sources: list[Callable[[list[int]], list[Batch]]] = []
    if scene is not None:
        for make in (nav_sources, foxglove.nav_sources):
            chans, batches = make(traj, ctx, scene, offset=offset)
            extra_channels += chans
            sources.append(batches)
            offset += len(chans)
    if arm is not None:
        chans, batches = foxglove.arm_sources(traj, ctx, arm, offset=offset)
        extra_channels += chans
        sources.append(batches)

    def extra(trials: list[int]) -> list[Batch]:
        return [b for source in sources for b in source(trials)]

    channels, blocks = json_sources(traj, ctx, extra if sources else None)
    # the profile stays "": the file mixes JSON, protobuf and CDR channels (the ros2 profile
    # requires every channel to be CDR: that is the .ros2.mcap companion)
    with open(path, "wb") as fh:
        return write_file(fh, channels + extra_channels, blocks(),
                          job_metadata(traj, ctx, scene), profile="",
                          library=library_id(ctx.versions, ros2=scene is not None),
                          pause=lambda: pause_point("mcap"))
