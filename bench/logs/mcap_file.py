"""An MCAP file written from columnar batches of messages (:class:`bench.logs.records.Batch`).

The Message and MessageIndex records, the only ones written per message, are packed with NumPy
and Arrow (``binary_join_element_wise`` builds every record of a block at once): a Python call
per message (``mcap.writer.Writer.add_message``) would cost more than the run that made the
messages. Every other record (Header, Schema, Channel, Metadata, Chunk, ChunkIndex, Statistics,
summary offsets, Footer) is serialised by ``mcap.records``. Messages are zstd-compressed in
chunks of :data:`CHUNK_SIZE` uncompressed bytes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterable, Sequence
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from bench.logs.records import Batch, ChannelSpec
from bench.store import arrow

CHUNK_SIZE = 1 << 20          # uncompressed bytes per chunk (as mcap.writer.Writer)
ZSTD_LEVEL = 1                # faster than 3 and, on these JSON messages, smaller
_HEADER = np.dtype([("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"),
                    ("log", "<u8"), ("pub", "<u8")])  # packed: the 31 bytes before the data
assert _HEADER.itemsize == 31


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
    builder = RecordBuilder()
    obj.write(builder)
    return builder.end()


def _merge(batches: Sequence[Batch]) -> tuple[np.ndarray, np.ndarray, pa.Array]:
    """Sort one block's messages by (log_time, group, channel); build their Message records.

    Returns the channel indices and log times in file order and the records (large_binary)."""
    records = []
    for batch in batches:
        parts = [p.cast(pa.large_binary()) if isinstance(p, pa.Array)
                 else arrow.binary([p.encode() if isinstance(p, str) else p], large=True)[0]
                 for p in batch.parts]
        N = len(batch)
        size = np.zeros(N, dtype=np.int64)
        for p in parts:
            if isinstance(p, pa.Array):
                size += arrow.values(pc.binary_length(p))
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
                                                   arrow.binary([b""], large=True)[0]))
    channel = np.concatenate([b.channel for b in batches]).astype(np.int64)
    log_time = np.concatenate([b.log_time for b in batches]).astype(np.uint64)
    group = np.concatenate([b.group for b in batches]).astype(np.int64)
    order = np.lexsort((channel, group, log_time))
    merged = pa.concat_arrays(records)
    if not np.array_equal(order, np.arange(len(order))):
        merged = merged.take(arrow.array(order))
    return channel[order], log_time[order], merged


def _message_indexes(channel: np.ndarray, log_time: np.ndarray, rel: np.ndarray,
                     base: int) -> tuple[bytes, dict[int, int]]:
    """MessageIndex records of one chunk (by channel id) and their file offsets."""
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


