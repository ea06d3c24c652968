"""Foxglove-native content of the MCAP files: well-known Foxglove schemas and a layout.

Schemas come from the Foxglove SDK (``foxglove-sdk``: ``foxglove.messages.<Type>.get_schema()``,
protobuf ``FileDescriptorSet``s, so Foxglove decodes them without set-up). Channels added to a
job's ``.mcap`` (message encoding ``protobuf``):

- arm-like plants (a state column ``phi``, :func:`arm_scene`):

  ``/arm/transforms`` ``foxglove.FrameTransforms``, one message per stored step row (as the
  ``/exp/NNN/step`` messages, same ``log_time``): for every experiment of the file that has a
  finite φ there, the transform ``arm`` -> ``exp_NNN/link``: the link frame rotated by φ about
  the y axis, so the link (its +z axis) points up at φ = 0 and down at φ = π, as in Eq. (6);
  ``/exp/NNN/arm`` ``foxglove.SceneUpdate``, once, at the file's first row (its entities live
  for ever; a viewer seeking later shows the latest message of a topic): the link as a cube of
  the arm's length ``l`` in its frame (frame-locked, so it follows the transforms), the
  payload as a sphere at its end, and the reward's target angle as a line in the ``arm`` frame;

- navigation-like plants (:mod:`bench.logs.nav`): ``/exp/NNN/robot`` ``foxglove.PoseInFrame``
  at the same rows as the ROS 2 pose (frame ``arena``), ``/exp/NNN/goal_pose``
  ``foxglove.PoseInFrame`` at the goal rows, and ``/arena/scene`` ``foxglove.SceneUpdate`` (walls
  and obstacles), once, at the file's first row.

Throughput. Building an SDK message object and calling ``encode()`` costs some µs per message
in Python (measured by ``python -m bench.logs.foxglove``), which for the 3 M step rows of an
``engel2014 --log all`` run is more than the run itself. So the per-row messages
(``FrameTransforms``, ``PoseInFrame``) are encoded column-wise here (NumPy + Arrow, the protobuf
wire format: tags, varints, fixed64 doubles, length-delimited sub-messages, fields equal to
their default left out as proto3 encoders do), and :func:`check` compares the bytes with the
SDK's own ``encode()`` on sample rows once per process (they must be equal, byte for byte).
The few ``SceneUpdate`` messages (one per experiment and file) are encoded by the SDK itself.

Layout: :func:`layout` builds, with the SDK's ``foxglove.layouts``, the Foxglove layout that
mirrors the Rerun blueprint of the same file (:func:`bench.logs.rerun_log.blueprint`): the 3-D
view of the first experiment, its state, action and reward plots, and the learning curves of
every experiment in the file; it ships beside each recording as
``seeds-AAAAAA-BBBBBB.foxglove-layout.json`` (Foxglove: Layouts -> Import from file).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

if TYPE_CHECKING:
    from bench.logs import JobContext
    from bench.logs.mcap_log import Batch, ChannelSpec
    from bench.runner import Trajectories

ARM_FRAME = "arm"
ARENA_FRAME = "arena"
TRANSFORMS_TOPIC = "/arm/transforms"
LINK_WIDTH = 0.004          # [m], the drawn thickness of the link
LINK_COLOR = (0.16, 0.47, 1.0, 1.0)
PAYLOAD_COLOR = (1.0, 0.55, 0.15, 1.0)
TARGET_COLOR = (0.16, 0.78, 0.31, 1.0)
WALL_COLOR = (0.63, 0.63, 0.63, 1.0)
OBSTACLE_COLOR = (0.78, 0.47, 0.24, 1.0)
LAYOUT_SUFFIX = ".foxglove-layout.json"


# ------------------------------------------------------------------ protobuf, column-wise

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
    return merged.take(pa.array(back))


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


def frame_transform(t_ns: np.ndarray, parent: str, child: Parts, translation: np.ndarray,
                    rotation: np.ndarray) -> Parts:
    """foxglove.FrameTransform {timestamp 1, parent_frame_id 2, child_frame_id 3,
    translation 4, rotation 5}; ``child`` holds each row's encoded field 3."""
    n = len(child[0])
    return [*timestamp(1, t_ns), const(string_field(2, parent), n), *child,
            *vector3(4, translation), *quaternion(5, rotation)]


def _take(parts: Parts, index: np.ndarray) -> Parts:
    """Rows ``index`` of every part (a broadcast part stays a broadcast view)."""
    return [Rows(np.broadcast_to(p.data[0], (len(index), p.data.shape[1]))
                 if p.data.strides[0] == 0 else p.data[index], p.lengths[index])
            for p in parts]


def arm_transforms(t_ns: np.ndarray, counts: np.ndarray, children: Sequence[str],
                   child: np.ndarray, phi: np.ndarray) -> pa.Array:
    """``foxglove.FrameTransforms`` messages at times ``t_ns`` (M,), message i holding
    ``counts[i]`` transforms ``arm`` -> ``children[child[j]]`` rotated by ``phi[j]`` about y,
    no translation: the arm's hot path.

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
        return _arm_transforms_regular(t_ns, counts, names, child, qy, qw)
    n = int(counts.sum())
    per_message = np.repeat(np.arange(len(counts)), counts)
    ts = _take(timestamp(1, t_ns), per_message)
    rotation = message_field(5, double_field(2, qy) + double_field(4, qw))
    item = [*ts, const(string_field(2, ARM_FRAME), n), *strings_field(3, children, child),
            const(_tag(4, 2) + b"\x00", n), *rotation]
    return repeated(1, item, counts)


def _arm_transforms_regular(t_ns: np.ndarray, counts: np.ndarray, names: list[bytes],
                            child: np.ndarray, qy: np.ndarray, qw: np.ndarray) -> pa.Array:
    """:func:`arm_transforms` when every transform of a message has the same layout."""
    ts_parts = timestamp(1, t_ns)
    ts_len = _lengths(ts_parts)
    ts = assemble(ts_parts)                        # (M,) the timestamp field of each message
    ts_off = np.frombuffer(ts.buffers()[1], dtype=np.int64)[ts.offset:ts.offset + len(ts) + 1]
    ts_data = np.frombuffer(ts.buffers()[2], dtype=np.uint8)
    head = string_field(2, ARM_FRAME)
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
    return pa.concat_arrays(out_messages).take(pa.array(back))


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


def _sdk_frame_transforms(t_ns: int, children: Sequence[str], phis: Sequence[float]) -> bytes:
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
    ts = Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
    out = []
    for child, phi in zip(children, phis):
        q = y_rotation(np.array([phi]))[0]
        out.append(FrameTransform(timestamp=ts, parent_frame_id=ARM_FRAME, child_frame_id=child,
                                  translation=Vector3(x=0.0, y=0.0, z=0.0),
                                  rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
    return bytes(FrameTransforms(transforms=out).encode())


def _sdk_pose(t_ns: int, x: float, y: float, theta: float) -> bytes:
    from foxglove.messages import Pose, PoseInFrame, Quaternion, Timestamp, Vector3
    q = z_rotation(np.array([theta]))[0]
    return bytes(PoseInFrame(
        timestamp=Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000),
        frame_id=ARENA_FRAME, pose=Pose(position=Vector3(x=x, y=y, z=0.0),
                                        orientation=Quaternion(x=q[0], y=q[1], z=q[2],
                                                               w=q[3]))).encode())


def _frame_field(children: Sequence[str], index: np.ndarray | None = None) -> Parts:
    idx = np.arange(len(children)) if index is None else np.asarray(index)
    return strings_field(3, children, idx)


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
        got = arm_transforms(times, counts, children, np.arange(4), sample).to_pylist()
        k = 0
        for i, t in enumerate(times):
            n = int(counts[i])
            want = _sdk_frame_transforms(int(t), children[k:k + n], sample[k:k + n])
            if got[i] != want:
                raise AssertionError("column-wise foxglove.FrameTransforms differ from the "
                                     "SDK's")
            k += n
    xs, ys, th = np.array([0.0, -1.25, 1.9, 0.3]), np.array([0.0, 0.5, -1.7, 0.0]), \
        np.array([0.0, np.pi, -0.7, 3.0])
    got = pose_in_frame(times, ARENA_FRAME, np.column_stack([xs, ys, np.zeros(4)]),
                        z_rotation(th)).to_pylist()
    for i in range(4):
        if got[i] != _sdk_pose(int(times[i]), xs[i], ys[i], th[i]):
            raise AssertionError("column-wise foxglove.PoseInFrame differs from the SDK's")
    _CHECKED = True


def _color(rgba: tuple[float, ...]) -> Any:
    from foxglove.messages import Color
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0,
          q: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    from foxglove.messages import Pose, Quaternion, Vector3
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def _timestamp(t_ns: int) -> Any:
    from foxglove.messages import Timestamp
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


# ------------------------------------------------------------------ scenes

@dataclass(frozen=True)
class ArmScene:
    """Where φ is and what the 3-D picture of the arm needs."""

    phi: int
    length: float               # the link length l [m] (plant config), 1 when unknown
    target: float | None        # the reward's target angle φ_d, if it has one


def arm_scene(info: dict[str, Any], cell_json: str) -> ArmScene | None:
    """An arm-like plant: a state column named ``phi`` (the angle, 0 up, π down)."""
    names = list(info.get("state_names", ()))
    if "phi" not in names:
        return None
    record = json.loads(cell_json) if cell_json else {}
    doc = record.get("document") or {}
    plant = (doc.get("plant") or {}).get("config") or {}
    length = plant.get("l")
    target = ((doc.get("reward") or {}).get("config") or {}).get("target")
    phi = names.index("phi")
    goal = float(target[phi]) if isinstance(target, list) and len(target) == len(names) else None
    return ArmScene(phi=phi, length=float(length) if isinstance(length, (int, float)) and
                    length > 0 else 1.0, target=goal)


def link_frame(seed: int) -> str:
    return f"exp_{int(seed):03d}/link"


def arm_scene_message(t_ns: int, seed: int, scene: ArmScene) -> bytes:
    """The SceneUpdate of one experiment: link, payload, target line (SDK-encoded)."""
    from foxglove.messages import (
        CubePrimitive,
        Duration,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Vector3,
    )
    ts, forever = _timestamp(t_ns), Duration(sec=0, nsec=0)
    ell = scene.length
    link = SceneEntity(
        timestamp=ts, frame_id=link_frame(seed), id="link", lifetime=forever, frame_locked=True,
        cubes=[CubePrimitive(pose=_pose(z=ell / 2), size=Vector3(x=LINK_WIDTH, y=LINK_WIDTH,
                                                                  z=ell),
                             color=_color(LINK_COLOR))],
        spheres=[SpherePrimitive(pose=_pose(z=ell), size=Vector3(x=3 * LINK_WIDTH,
                                                                 y=3 * LINK_WIDTH,
                                                                 z=3 * LINK_WIDTH),
                                 color=_color(PAYLOAD_COLOR))])
    entities = [link]
    if scene.target is not None:
        end = Point3(x=ell * math.sin(scene.target), y=0.0, z=ell * math.cos(scene.target))
        entities.append(SceneEntity(
            timestamp=ts, frame_id=ARM_FRAME, id=f"target_{int(seed):03d}", lifetime=forever,
            frame_locked=True,
            lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(),
                                 thickness=2.0, scale_invariant=True,
                                 points=[Point3(x=0.0, y=0.0, z=0.0), end],
                                 color=_color(TARGET_COLOR))]))
    return bytes(SceneUpdate(entities=entities).encode())


def arena_scene_message(t_ns: int, scene: Any) -> bytes:
    """Walls (a line loop at ±half) and obstacles (cylinders), SDK-encoded."""
    from foxglove.messages import (
        CylinderPrimitive,
        Duration,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
        Vector3,
    )
    ts, forever = _timestamp(t_ns), Duration(sec=0, nsec=0)
    lines, cylinders = [], []
    if scene.half is not None:
        h = scene.half
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=_pose(),
                                   thickness=0.02, scale_invariant=False,
                                   points=[Point3(x=a, y=b, z=0.0) for a, b in
                                           ((-h, -h), (h, -h), (h, h), (-h, h))],
                                   color=_color(WALL_COLOR)))
    for x, y, r in scene.obstacles:
        cylinders.append(CylinderPrimitive(pose=_pose(x, y, 0.1), size=Vector3(x=2 * r, y=2 * r,
                                                                                z=0.2),
                                           bottom_scale=1.0, top_scale=1.0,
                                           color=_color(OBSTACLE_COLOR)))
    return bytes(SceneUpdate(entities=[SceneEntity(
        timestamp=ts, frame_id=ARENA_FRAME, id="arena", lifetime=forever, frame_locked=True,
        lines=lines, cylinders=cylinders)]).encode())


# ------------------------------------------------------------------ MCAP sources

def _logged(ctx: JobContext, T: int) -> list[int]:
    return list(range(T)) if ctx.mode == "all" else [T - 1]


def arm_sources(traj: Trajectories, ctx: JobContext, scene: ArmScene, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """``/arm/transforms`` and ``/exp/NNN/arm`` (module docstring), channel indices from
    ``offset``, and the batches of a list of logged trials."""
    from bench.logs.mcap_log import Batch, ChannelSpec
    check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    seeds = [int(s) for s in traj.seeds]
    logged = _logged(ctx, T)
    where = {t: i for i, t in enumerate(logged)}
    name, enc, data = schema("FrameTransforms")
    channels = [ChannelSpec(TRANSFORMS_TOPIC, name, enc, data, "protobuf",
                            {"frames": f"{ARM_FRAME} -> exp_NNN/link"})]
    sname, senc, sdata = schema("SceneUpdate")
    for seed in seeds:
        channels.append(ChannelSpec(f"/exp/{seed:03d}/arm", sname, senc, sdata, "protobuf",
                                    {"experiment": str(seed), "seed": str(seed)}))
    children = [link_frame(s) for s in seeds]

    def batches(trials: list[int]) -> list[Batch]:
        tr = np.asarray(trials)
        nt = len(tr)
        phi = traj.states[:, tr][..., scene.phi]                   # (B, nt, S1)
        # rows in (trial, step, experiment) order; a diverged (NaN) row is left out
        flat = np.ascontiguousarray(phi.transpose(1, 2, 0)).reshape(-1)
        ok = np.isfinite(flat)
        b = np.tile(np.arange(B), nt * S1)[ok]
        trial = np.repeat(tr, S1)
        step = np.tile(np.arange(S1), nt)
        t_ns = ((trial * S + step) * dt_ns).astype(np.uint64)
        counts = ok.reshape(nt * S1, B).sum(axis=1)
        seq = np.asarray([where[t] for t in trials]).repeat(S1) * S1 + step
        out = [Batch(channel=np.full(nt * S1, offset), log_time=t_ns,
                     sequence=seq.astype(np.uint32), group=2 * trial,
                     parts=[arm_transforms(t_ns, counts, children, b, flat[ok])])]
        if logged[0] in trials:  # the scene: once, at the file's first row (module docstring)
            t0 = np.array([logged[0] * S * dt_ns], dtype=np.uint64)
            for i, seed in enumerate(seeds):
                out.append(Batch(channel=np.full(1, offset + 1 + i), log_time=t0,
                                 sequence=np.zeros(1, dtype=np.uint32),
                                 group=np.array([2 * logged[0]]), parts=[pa.array(
                                     [arm_scene_message(int(t0[0]), seed, scene)],
                                     pa.large_binary())]))
        return out

    return channels, batches


def nav_sources(traj: Trajectories, ctx: JobContext, scene: Any, offset: int
                ) -> tuple[list[ChannelSpec], Callable[[list[int]], list[Batch]]]:
    """``/exp/NNN/robot``, ``/exp/NNN/goal_pose`` (``foxglove.PoseInFrame``) and
    ``/arena/scene`` (``foxglove.SceneUpdate``), channel indices from ``offset``."""
    from bench.logs import nav
    from bench.logs.mcap_log import Batch, ChannelSpec
    check()
    info = traj.info
    B, T, S1, _ = traj.states.shape
    S = S1 - 1
    dt_ns = int(round(float(info["dt"]) * 1e9))
    logged = _logged(ctx, T)
    where = {t: i for i, t in enumerate(logged)}
    every = nav.stride(len(logged), S)
    ks = nav.pose_steps(S, every)
    st = traj.states
    gmask = np.stack([nav.goal_rows(st[b][logged][..., scene.goal_x],
                                    st[b][logged][..., scene.goal_y]) for b in range(B)])
    gseq = np.cumsum(gmask.reshape(B, -1), axis=1).reshape(gmask.shape) - 1
    name, enc, data = schema("PoseInFrame")
    sname, senc, sdata = schema("SceneUpdate")
    channels = [ChannelSpec("/arena/scene", sname, senc, sdata, "protobuf",
                            {"frame_id": ARENA_FRAME})]
    for seed in (int(s) for s in traj.seeds):
        meta = {"experiment": str(seed), "seed": str(seed), "frame_id": ARENA_FRAME}
        channels.append(ChannelSpec(f"/exp/{seed:03d}/robot", name, enc, data, "protobuf",
                                    {**meta, "every_steps": str(every)}))
        channels.append(ChannelSpec(f"/exp/{seed:03d}/goal_pose", name, enc, data, "protobuf",
                                    meta))

    def batches(trials: list[int]) -> list[Batch]:
        tr = np.asarray(trials)
        li = np.asarray([where[t] for t in trials])
        out = []
        if logged[0] in trials:  # the arena: once, at the file's first row
            t0 = np.array([logged[0] * S * dt_ns], dtype=np.uint64)
            out.append(Batch(channel=np.full(1, offset), log_time=t0,
                             sequence=np.zeros(1, dtype=np.uint32),
                             group=np.array([2 * logged[0]]),
                             parts=[pa.array([arena_scene_message(int(t0[0]), scene)],
                                             pa.large_binary())]))
        for b in range(B):
            rows = st[b][tr][:, ks].reshape(-1, st.shape[-1])
            trial = np.repeat(tr, len(ks))
            k = np.tile(ks, len(tr))
            t_ns = ((trial * S + k) * dt_ns).astype(np.uint64)
            xy0 = np.column_stack([rows[:, scene.x], rows[:, scene.y], np.zeros(len(rows))])
            seq = np.repeat(li, len(ks)) * len(ks) + np.tile(np.arange(len(ks)), len(tr))
            out.append(Batch(channel=np.full(len(k), offset + 1 + 2 * b), log_time=t_ns,
                             sequence=seq.astype(np.uint32), group=2 * trial,
                             parts=[pose_in_frame(t_ns, ARENA_FRAME, xy0,
                                                  z_rotation(rows[:, scene.theta]))]))
            m = gmask[b][li]
            ti, kk = np.nonzero(m)
            trial = tr[ti]
            t_ns = ((trial * S + kk) * dt_ns).astype(np.uint64)
            g = st[b][trial, kk]
            gxy = np.column_stack([g[:, scene.goal_x], g[:, scene.goal_y], np.zeros(len(g))])
            out.append(Batch(channel=np.full(len(kk), offset + 2 + 2 * b), log_time=t_ns,
                             sequence=gseq[b][li][ti, kk].astype(np.uint32), group=2 * trial,
                             parts=[pose_in_frame(t_ns, ARENA_FRAME, gxy,
                                                  z_rotation(np.zeros(len(g))))]))
        return out

    return channels, batches


# ------------------------------------------------------------------ layout

def layout(traj: Trajectories, ctx: JobContext, arm: ArmScene | None, nav_scene: Any) -> str:
    """The Foxglove layout of one file, mirroring its Rerun blueprint (module docstring)."""
    import foxglove.layouts as fl
    info = traj.info
    seeds = [int(s) for s in traj.seeds]
    first = seeds[0]
    e = f"/exp/{first:03d}"

    def plot(title: str, series: list[tuple[str, str]]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label) for v, label in series]))

    state = plot(f"experiment {first}: state", [
        (f"{e}/step.state.{n}", f"{n} [{u}]")
        for n, u in zip(info["state_names"], info["state_units"])])
    action = plot(f"experiment {first}: action", [
        (f"{e}/step.action.{n}", f"{n} [{u}]")
        for n, u in zip(info["action_names"], info["action_units"])])
    reward = plot(f"experiment {first}: reward", [(f"{e}/step.reward", "reward")] + [
        (f"{e}/step.reward_components.{n}", f"reward part {n}")
        for n in info.get("component_names", [])])
    curves = plot(f"learning curves: return per trial, experiments {seeds[0]}-{seeds[-1]}",
                  [(f"/exp/{s:03d}/learning.return", f"experiment {s}") for s in seeds])
    columns = [fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=state), fl.SplitItem(content=action),
        fl.SplitItem(content=reward)])), fl.SplitItem(proportion=2, content=curves)]
    view = None
    if arm is not None:
        topics = {TRANSFORMS_TOPIC: fl.BaseRendererBaseSettings(visible=True)}
        topics.update({f"/exp/{s:03d}/arm": fl.BaseRendererSceneUpdateTopicSettings(
            visible=s == first) for s in seeds})
        view = fl.ThreeDeePanel(title=f"experiment {first}: arm", config=fl.ThreeDeeConfig(
            follow_tf=ARM_FRAME, topics=topics, camera_state=fl.ThreeDeeCameraState(
                distance=6 * arm.length, perspective=True, phi=90.0, theta_offset=0.0,
                target=(0.0, 0.0, 0.0))))
    elif nav_scene is not None:
        topics = {"/arena/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}
        for s in seeds:
            for what in ("robot", "goal_pose"):
                topics[f"/exp/{s:03d}/{what}"] = fl.BaseRendererPoseTopicSettings(
                    visible=s == first)
        half = nav_scene.half if nav_scene.half is not None else 2.0
        view = fl.ThreeDeePanel(title=f"experiment {first}: arena", config=fl.ThreeDeeConfig(
            follow_tf=ARENA_FRAME, topics=topics, camera_state=fl.ThreeDeeCameraState(
                distance=3.2 * half, perspective=False, phi=0.0, target=(0.0, 0.0, 0.0))))
    if view is not None:
        columns.insert(0, fl.SplitItem(proportion=3, content=view))
    doc = json.loads(fl.Layout(content=fl.SplitContainer(direction="row", items=columns))
                     .to_json())
    doc["rewardlab"] = {"grid": ctx.grid, "cell_key": ctx.key, "seeds": seeds,
                        "mirrors": "the default Rerun blueprint of the .rrd of the same seeds"}
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def main() -> None:
    """``python -m bench.logs.foxglove``: messages/s of the SDK's encoder and of ours."""
    import time
    check()
    n, per = 20_000, 25  # an engel2014 job's shape: 25 experiments per time point
    t_ns = np.arange(n, dtype=np.uint64) * np.uint64(20_000_000)
    phi = np.linspace(-np.pi, np.pi, n * per)
    children = [link_frame(i) for i in range(per)]
    m = 400  # the SDK path is slow: time fewer messages
    start = time.perf_counter()
    for i in range(m):
        _sdk_frame_transforms(int(t_ns[i]), children, phi[i * per:(i + 1) * per])
    sdk = m * per / (time.perf_counter() - start)
    start = time.perf_counter()
    arm_transforms(t_ns, np.full(n, per), children, np.tile(np.arange(per), n), phi)
    ours = n * per / (time.perf_counter() - start)
    print(f"foxglove.FrameTransforms of {per} transforms: SDK objects + encode() "
          f"{sdk:,.0f} transforms/s, column-wise {ours:,.0f} transforms/s ({ours / sdk:.0f} x)")

if __name__ == "__main__":
    main()
