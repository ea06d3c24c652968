"""Foxglove's well-known protobuf messages encoded column by column: the per-row messages of a
file (``FrameTransforms``, ``PoseInFrame``) as one Arrow array each.

Building an SDK message object and calling its ``encode()`` costs a Python call per message,
more than the run that made the rows (``python -m bench.perf.logs`` measures both). So the
protobuf wire format is written here with NumPy and Arrow: tags, varints, fixed64 doubles,
length-delimited sub-messages, fields equal to their default left out as proto3 encoders do;
:func:`check` compares the bytes with the SDK's own ``encode()`` on sample rows once per process
(they must be equal, byte for byte). Schemas come from the Foxglove SDK (``foxglove-sdk``:
``foxglove.messages.<Type>.get_schema()``, protobuf ``FileDescriptorSet``s, so Foxglove decodes
them without set-up).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from bench.store import arrow

# The Foxglove SDK is imported where a schema or an SDK message is made, not here: every CLI
# command imports the log writers, and most of them (``--log none``, ``claims``, ``report``)
# write no MCAP file, so the SDK's import would only slow their start.


@dataclass
class Rows:
    """N byte strings of at most W bytes: ``data`` (N, W) uint8, row i's first ``lengths[i]``
    bytes (``data`` may be a broadcast view: a constant costs nothing)."""

    data: np.ndarray
    lengths: np.ndarray

    def __len__(self) -> int:
        return len(self.lengths)


Parts = list  # list[Rows]: a message, field after field, not yet assembled


def const(raw: bytes, n: int) -> Rows:
    data = np.frombuffer(raw, dtype=np.uint8)
    return Rows(np.broadcast_to(data, (n, len(raw))), np.full(n, len(raw), dtype=np.int64))


def assemble(parts: Parts) -> pa.Array:
    """The messages (one per row) that the parts make, field after field, as a large_binary
    array. Rows are grouped by the lengths of their variable parts: within a group every row
    has the same layout, so it is built by slicing and one copy; the groups are then put back
    in row order by Arrow."""
    N = len(parts[0])
    parts = [p for p in parts if p.data.shape[1]]
    key = np.zeros(N, dtype=np.int64)
    for p in parts:
        if N and p.lengths.min() != p.lengths.max():
            key = key * (p.data.shape[1] + 1) + p.lengths
    groups, inverse = np.unique(key, return_inverse=True)
    if len(groups) == 1:
        rows_of = [np.arange(N)]
    else:
        order = np.argsort(inverse, kind="stable")
        rows_of = np.split(order, np.cumsum(np.bincount(inverse, minlength=len(groups)))[:-1])
    arrays = []
    for rows in rows_of:
        if not len(rows):
            continue
        r0 = rows[0]
        # a constant (a broadcast view, stride 0) is broadcast again, not gathered
        block = np.concatenate([np.broadcast_to(p.data[0, :p.lengths[r0]],
                                                (len(rows), int(p.lengths[r0])))
                                if p.data.strides[0] == 0 else p.data[rows, :p.lengths[r0]]
                                for p in parts], axis=1) if parts else \
            np.zeros((len(rows), 0), dtype=np.uint8)
        width = block.shape[1]
        arrays.append(pa.Array.from_buffers(pa.large_binary(), len(rows), [
            None, pa.py_buffer(np.arange(len(rows) + 1, dtype=np.int64) * width),
            pa.py_buffer(np.ascontiguousarray(block).tobytes())]))
    if len(arrays) == 1:
        return arrays[0]
    merged = pa.concat_arrays(arrays)
    back = np.empty(N, dtype=np.int64)
    back[np.concatenate(rows_of)] = np.arange(N)
    return merged.take(arrow.array(back))


def varint(values: np.ndarray) -> Rows:
    """Base-128 varints of uint64 values."""
    v = np.asarray(values, dtype=np.uint64).reshape(-1)
    out = np.zeros((v.size, 10), dtype=np.uint8)
    lengths = np.ones(v.size, dtype=np.int64)
    for i in range(10):
        more = (v >> np.uint64(7 * (i + 1))) != 0
        out[:, i] = ((v >> np.uint64(7 * i)) & np.uint64(0x7F)).astype(np.uint8) | \
            (more.astype(np.uint8) << 7)
        lengths += more
        if not more.any():
            out = out[:, :i + 1]
            break
    return Rows(out, lengths)


def _lengths(parts: Parts) -> np.ndarray:
    total = np.zeros(len(parts[0]), dtype=np.int64)
    for p in parts:
        total = total + p.lengths
    return total


def _tag(field: int, wire: int) -> bytes:
    return bytes([(field << 3) | wire])  # field numbers < 16: one byte


def varint_field(field: int, values: np.ndarray) -> Parts:
    """An integer field, left out where it is 0 (proto3)."""
    v = np.asarray(values).reshape(-1)
    zero = v == 0
    tag = const(_tag(field, 0), v.size)
    body = varint(v)
    return [Rows(tag.data, np.where(zero, 0, tag.lengths)),
            Rows(body.data, np.where(zero, 0, body.lengths))]


def double_field(field: int, values: np.ndarray) -> Parts:
    """A double field (fixed64), left out where it equals 0.0 (proto3; NaN is written)."""
    v = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    data = np.empty((v.size, 9), dtype=np.uint8)
    data[:, 0] = _tag(field, 1)[0]
    data[:, 1:] = v.view(np.uint8).reshape(-1, 8)
    return [Rows(data, np.where(v != 0.0, 9, 0))]


def message_field(field: int, body: Parts) -> Parts:
    """A sub-message field (always written, as for a set message field)."""
    return [const(_tag(field, 2), len(body[0])), varint(_lengths(body)), *body]


def string_field(field: int, text: str) -> bytes:
    raw = text.encode()
    if not raw:
        return b""
    prefix = varint(np.array([len(raw)]))
    return _tag(field, 2) + prefix.data[0, :prefix.lengths[0]].tobytes() + raw


def strings_field(field: int, texts: Sequence[str], index: np.ndarray) -> Parts:
    """A string field of each row, ``texts[index[i]]``."""
    table = [string_field(field, t) for t in texts]
    width = max(len(t) for t in table)
    data = np.zeros((len(table), width), dtype=np.uint8)
    for i, raw in enumerate(table):
        data[i, :len(raw)] = np.frombuffer(raw, dtype=np.uint8)
    lengths = np.array([len(t) for t in table], dtype=np.int64)
    index = np.asarray(index, dtype=np.int64)
    return [Rows(data[index], lengths[index])]


def timestamp(field: int, t_ns: np.ndarray) -> Parts:
    """google.protobuf.Timestamp {seconds = 1, nanos = 2} of nanosecond times."""
    t = np.asarray(t_ns, dtype=np.uint64)
    sec, nsec = t // np.uint64(1_000_000_000), t % np.uint64(1_000_000_000)
    return message_field(field, varint_field(1, sec) + varint_field(2, nsec))


def vector3(field: int, xyz: np.ndarray) -> Parts:
    return message_field(field, [r for i in range(3) for r in double_field(i + 1, xyz[:, i])])


def quaternion(field: int, q: np.ndarray) -> Parts:
    return message_field(field, [r for i in range(4) for r in double_field(i + 1, q[:, i])])


def _take(parts: Parts, index: np.ndarray) -> Parts:
    """Rows ``index`` of every part (a broadcast part stays a broadcast view)."""
    return [Rows(np.broadcast_to(p.data[0], (len(index), p.data.shape[1]))
                 if p.data.strides[0] == 0 else p.data[index], p.lengths[index])
            for p in parts]


def transforms_about_y(t_ns: np.ndarray, counts: np.ndarray, parent: str,
                       children: Sequence[str], child: np.ndarray, phi: np.ndarray) -> pa.Array:
    """``foxglove.FrameTransforms`` messages at times ``t_ns`` (M,), message i holding
    ``counts[i]`` transforms ``parent`` -> ``children[child[j]]`` rotated by ``phi[j]`` about
    y, no translation: one message per stored step row of a link scene.

    The rotation's x and z are 0 (left out); when every y and w is non-zero and the frame
    names have one length (the usual case), each transform of a message has the same layout,
    so the messages of one timestamp length are built as one byte matrix, column block by
    column block; otherwise (an exact φ = 0 or π) the general :func:`assemble` is used."""
    h = np.asarray(phi, dtype=np.float64) / 2
    qy, qw = np.sin(h), np.cos(h)
    names = [string_field(3, c) for c in children]
    child = np.asarray(child, dtype=np.int64)
    counts = np.asarray(counts, dtype=np.int64)
    if (qy != 0).all() and (qw != 0).all() and len({len(x) for x in names}) == 1:
        return _transforms_regular(t_ns, counts, parent, names, child, qy, qw)
    n = int(counts.sum())
    per_message = np.repeat(np.arange(len(counts)), counts)
    ts = _take(timestamp(1, t_ns), per_message)
    rotation = message_field(5, double_field(2, qy) + double_field(4, qw))
    item = [*ts, const(string_field(2, parent), n), *strings_field(3, children, child),
            const(_tag(4, 2) + b"\x00", n), *rotation]
    return repeated(1, item, counts)


def _transforms_regular(t_ns: np.ndarray, counts: np.ndarray, parent: str, names: list[bytes],
                        child: np.ndarray, qy: np.ndarray, qw: np.ndarray) -> pa.Array:
    """:func:`transforms_about_y` when every transform of a message has the same layout."""
    ts_parts = timestamp(1, t_ns)
    ts_len = _lengths(ts_parts)
    ts = assemble(ts_parts)                        # (M,) the timestamp field of each message
    ts_off = np.frombuffer(ts.buffers()[1], dtype=np.int64)[ts.offset:ts.offset + len(ts) + 1]
    ts_data = np.frombuffer(ts.buffers()[2], dtype=np.uint8)
    head = string_field(2, parent)
    table = np.stack([np.frombuffer(x, dtype=np.uint8) for x in names])
    tail = _tag(4, 2) + b"\x00" + _tag(5, 2) + bytes([18])
    first = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=first[1:])
    out_messages: list[pa.Array] = []
    order: list[np.ndarray] = []
    for length in np.unique(ts_len):
        msgs = np.flatnonzero(ts_len == length)
        c = counts[msgs]
        within = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        rows = np.repeat(first[msgs], c) + within   # the transforms of these messages
        body = int(length) + len(head) + table.shape[1] + len(tail) + 18
        width = 2 + body                            # [0a][len < 128][body]
        block = np.empty((len(rows), width), dtype=np.uint8)
        block[:, 0] = _tag(1, 2)[0]
        block[:, 1] = body
        at = 2
        per_row_msg = np.repeat(msgs, c)
        starts = ts_off[per_row_msg]
        for i in range(int(length)):               # the message's timestamp, a few bytes
            block[:, at + i] = ts_data[starts + i]
        at += int(length)
        block[:, at:at + len(head)] = np.frombuffer(head, dtype=np.uint8)
        at += len(head)
        block[:, at:at + table.shape[1]] = table[child[rows]]
        at += table.shape[1]
        block[:, at:at + len(tail)] = np.frombuffer(tail, dtype=np.uint8)
        at += len(tail)
        block[:, at] = _tag(2, 1)[0]
        block[:, at + 1:at + 9] = np.ascontiguousarray(qy[rows], dtype="<f8").view(
            np.uint8).reshape(-1, 8)
        block[:, at + 9] = _tag(4, 1)[0]
        block[:, at + 10:at + 18] = np.ascontiguousarray(qw[rows], dtype="<f8").view(
            np.uint8).reshape(-1, 8)
        offsets = np.concatenate([[0], np.cumsum(c) * width]).astype(np.int64)
        out_messages.append(pa.Array.from_buffers(pa.large_binary(), len(msgs), [
            None, pa.py_buffer(offsets), pa.py_buffer(block.tobytes())]))
        order.append(msgs)
    if len(out_messages) == 1:
        return out_messages[0]
    back = np.empty(len(counts), dtype=np.int64)
    back[np.concatenate(order)] = np.arange(len(counts))
    return pa.concat_arrays(out_messages).take(arrow.array(back))


def pose_in_frame(t_ns: np.ndarray, frame: str, position: np.ndarray,
                  orientation: np.ndarray) -> pa.Array:
    """foxglove.PoseInFrame {timestamp 1, frame_id 2, pose 3 {position 1, orientation 2}}."""
    pose = vector3(1, position) + quaternion(2, orientation)
    return assemble([*timestamp(1, t_ns), const(string_field(2, frame), len(pose[0])),
                     *message_field(3, pose)])


def repeated(field: int, items: Parts, counts: np.ndarray) -> pa.Array:
    """Messages made of ``counts[i]`` consecutive ``items`` each, as repeated field ``field``:
    the wrapped items back to back, cut at the message boundaries (no copy per message)."""
    wrapped = assemble(message_field(field, items))
    offsets = np.frombuffer(wrapped.buffers()[1], dtype=np.int64)[
        wrapped.offset:wrapped.offset + len(wrapped) + 1]
    bounds = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=bounds[1:])
    return pa.Array.from_buffers(pa.large_binary(), len(counts), [
        None, pa.py_buffer(np.ascontiguousarray(offsets[bounds])), wrapped.buffers()[2]])


def y_rotation(phi: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) of a rotation by φ about the y axis."""
    h = np.asarray(phi, dtype=np.float64) / 2
    z = np.zeros_like(h)
    return np.stack([z, np.sin(h), z, np.cos(h)], axis=-1)


def z_rotation(theta: np.ndarray) -> np.ndarray:
    h = np.asarray(theta, dtype=np.float64) / 2
    z = np.zeros_like(h)
    return np.stack([z, z, np.sin(h), np.cos(h)], axis=-1)


# ------------------------------------------------------------------ the SDK

def schema(name: str) -> tuple[str, str, bytes]:
    """(name, encoding, data) of a well-known Foxglove schema, from the SDK."""
    from foxglove import messages
    s = getattr(messages, name).get_schema()
    return s.name, s.encoding, bytes(s.data)


def sdk_transforms_about_y(t_ns: int, parent: str, children: Sequence[str],
                           phis: Sequence[float]) -> bytes:
    """What :func:`transforms_about_y` encodes, through the SDK's message objects."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
    ts = Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
    out = []
    for child, phi in zip(children, phis):
        q = y_rotation(np.array([phi]))[0]
        out.append(FrameTransform(timestamp=ts, parent_frame_id=parent, child_frame_id=child,
                                  translation=Vector3(x=0.0, y=0.0, z=0.0),
                                  rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
    return bytes(FrameTransforms(transforms=out).encode())


def sdk_pose(t_ns: int, frame: str, x: float, y: float, theta: float) -> bytes:
    """What :func:`pose_in_frame` encodes, through the SDK's message objects."""
    from foxglove.messages import Pose, PoseInFrame, Quaternion, Timestamp, Vector3
    q = z_rotation(np.array([theta]))[0]
    return bytes(PoseInFrame(
        timestamp=Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000),
        frame_id=frame, pose=Pose(position=Vector3(x=x, y=y, z=0.0),
                                        orientation=Quaternion(x=q[0], y=q[1], z=q[2],
                                                               w=q[3]))).encode())


_CHECKED = False


def check() -> None:
    """Once per process: the column-wise bytes equal the SDK's ``encode()`` on sample rows
    (zeros, negative and large values, the start of time, φ = π)."""
    global _CHECKED
    if _CHECKED:
        return
    times = np.array([0, 20_000_000, 1_000_000_000, 3_999_980_000_000], dtype=np.uint64)
    phis = np.array([np.pi, 0.0, -2.5, 1e-300])
    children = ["exp_000/link", "exp_017/link", "exp_003/link", "exp_999/link"]
    counts = np.array([1, 2, 0, 1])
    for sample in (phis, phis + 0.25):  # the general path (φ = 0 exactly), the regular one
        got = transforms_about_y(times, counts, "arm", children, np.arange(4),
                                 sample).to_pylist()
        k = 0
        for i, t in enumerate(times):
            n = int(counts[i])
            want = sdk_transforms_about_y(int(t), "arm", children[k:k + n], sample[k:k + n])
            if got[i] != want:
                raise AssertionError("column-wise foxglove.FrameTransforms differ from the "
                                     "SDK's")
            k += n
    xs, ys, th = np.array([0.0, -1.25, 1.9, 0.3]), np.array([0.0, 0.5, -1.7, 0.0]), \
        np.array([0.0, np.pi, -0.7, 3.0])
    got = pose_in_frame(times, "arena", np.column_stack([xs, ys, np.zeros(4)]),
                        z_rotation(th)).to_pylist()
    for i in range(4):
        if got[i] != sdk_pose(int(times[i]), "arena", xs[i], ys[i], th[i]):
            raise AssertionError("column-wise foxglove.PoseInFrame differs from the SDK's")
    _CHECKED = True


