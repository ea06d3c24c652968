"""Navigation logs: the robot's pose and the goal of a planar navigation plant.

A plant whose ``scene()`` is an :class:`bench.types.ArenaScene` names the columns of the
robot's pose (x, y, θ) and of its goal, the walls and the obstacles
(:class:`bench.logs.scenes.ArenaView` once resolved against a job's columns).

What is added (both formats, same rows):

- MCAP: ``/exp/NNN/pose`` (``geometry_msgs/msg/PoseStamped``: position (x, y, 0), orientation
  the quaternion (0, 0, sin θ/2, cos θ/2)) and ``/exp/NNN/goal`` (``geometry_msgs/msg/
  PointStamped``: (goal_x, goal_y, 0)), CDR-encoded, ``header.frame_id = "arena"``,
  ``header.stamp`` = ``log_time`` = the interaction time of the row (as the JSON messages).
- Rerun: ``/exp/NNN/nav/robot`` (Points2D, one per pose row), ``/exp/NNN/nav/heading``
  (Arrows2D, θ), ``/exp/NNN/nav/goal`` (Points2D, radius = goal_radius), ``/exp/NNN/nav/path``
  (LineStrips2D, one strip per logged trial: its whole path, logged at the trial's first row so
  that it is on screen while the trial plays) and, static, ``/arena/walls`` and
  ``/arena/obstacles`` (LineStrips2D).

Rows. Goals are piecewise constant: a goal message / point is written at the first row of each
logged trial and at every row where the goal changes (latest-at gives the goal of every row).
Poses are written at every ``stride``-th row of each logged trial (k = 0, stride, 2·stride, …;
the path strip also ends at k = steps), where ``stride = ceil(logged rows per experiment /
POSE_ROWS)``: 1 (every row) up to POSE_ROWS rows per experiment, e.g. ``--log final`` of any
grid and ``--log all`` of a 50 × 1000-step schedule. It depends on the schedule and the log mode
only (never on the chunking), so a file's content does not depend on the workers. A schedule
of 200 trials × 1000 steps under ``--log all`` gives stride 5 (every fifth row); the
JSON/scalar step logs stay at every row, so ``--log all`` of a long schedule still writes
several GB: ``--log final`` (the last trial at every row, plus every learning curve) is
the recommended mode there.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

POSE_ROWS = 50_000           # pose rows per experiment and file before decimation
FRAME_ID = "arena"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
POINT_TYPE = "geometry_msgs/msg/PointStamped"

_SEP = "=" * 80
_HEADER_DEFS = f"""{_SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
_POINT_DEF = f"""{_SEP}
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
"""
POSE_MSGDEF = ("std_msgs/Header header\ngeometry_msgs/Pose pose\n" + _HEADER_DEFS + f"""{_SEP}
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
""" + _POINT_DEF + f"""{_SEP}
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
""")
POINT_MSGDEF = "std_msgs/Header header\ngeometry_msgs/Point point\n" + _HEADER_DEFS + _POINT_DEF


def stride(logged_trials: int, steps: int) -> int:
    """Pose decimation: every ``stride``-th row (see the module docstring)."""
    return max(1, math.ceil(logged_trials * (steps + 1) / POSE_ROWS))


def pose_steps(steps: int, every: int) -> np.ndarray:
    """The step indices k of the pose rows of one trial."""
    return np.arange(0, steps + 1, every)


def path_steps(steps: int, every: int) -> np.ndarray:
    k = pose_steps(steps, every)
    return k if k[-1] == steps else np.append(k, steps)


def goal_rows(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """(trials, S+1) goal columns -> bool mask of the rows with a goal message: the first row
    of each trial and every row whose goal differs from the previous row's (NaN equals NaN)."""
    def changed(a: np.ndarray) -> np.ndarray:
        prev, cur = a[:, :-1], a[:, 1:]
        return ~((prev == cur) | (np.isnan(prev) & np.isnan(cur)))

    mask = np.zeros(gx.shape, dtype=bool)
    mask[:, 0] = True
    mask[:, 1:] = changed(gx) | changed(gy)
    return mask


def quaternion(theta: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) of a rotation by θ about z."""
    h = np.asarray(theta, dtype=np.float64) / 2
    return np.stack([np.zeros_like(h), np.zeros_like(h), np.sin(h), np.cos(h)], axis=-1)


# ------------------------------------------------------------------ CDR, columnar

def _header_prefix(frame_id: str) -> tuple[int, bytes]:
    """Offset of the first float64 after a std_msgs/Header, and the frame_id bytes with their
    length prefix and padding (CDR alignment counts from after the 4-byte encapsulation)."""
    raw = frame_id.encode() + b"\0"
    end = 8 + 4 + len(raw)
    pad = (-end) % 8
    return end + pad, struct_len(len(raw)) + raw + b"\0" * pad


def struct_len(n: int) -> bytes:
    return int(n).to_bytes(4, "little")


def cdr_stamped(log_time_ns: np.ndarray, doubles: np.ndarray,
                frame_id: str = FRAME_ID) -> np.ndarray:
    """CDR (little endian) of ``Header`` + ``len(doubles[0])`` float64, one message per row:
    a (N, size) uint8 array. Matches mcap-ros2-support's encoder (checked by :func:`check`)."""
    t = np.asarray(log_time_ns, dtype=np.uint64)
    doubles = np.ascontiguousarray(doubles, dtype="<f8")
    N, m = doubles.shape
    start, frame = _header_prefix(frame_id)
    size = 4 + start + 8 * m
    out = np.zeros((N, size), dtype=np.uint8)
    out[:, :4] = (0, 1, 0, 0)  # CDR_LE encapsulation
    stamp = np.empty((N, 2), dtype="<u4")
    stamp[:, 0] = (t // np.uint64(1_000_000_000)).astype(np.uint32)  # sec (int32, >= 0)
    stamp[:, 1] = (t % np.uint64(1_000_000_000)).astype(np.uint32)
    out[:, 4:12] = stamp.view(np.uint8).reshape(N, 8)
    out[:, 12:4 + start] = np.frombuffer(frame, dtype=np.uint8)
    out[:, 4 + start:] = doubles.view(np.uint8).reshape(N, 8 * m)
    return out


def pose_doubles(x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
    return np.column_stack([x, y, np.zeros_like(x), quaternion(theta)])


def point_doubles(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.column_stack([x, y, np.zeros_like(x)])


def ros_message(kind: str, t_ns: int, values: Any) -> dict[str, Any]:
    """One message as the dict mcap-ros2-support's encoder takes (for checks and tests)."""
    header = {"stamp": {"sec": int(t_ns // 1_000_000_000),
                        "nanosec": int(t_ns % 1_000_000_000)}, "frame_id": FRAME_ID}
    v = [float(a) for a in values]
    if kind == "pose":
        return {"header": header, "pose": {
            "position": {"x": v[0], "y": v[1], "z": v[2]},
            "orientation": {"x": v[3], "y": v[4], "z": v[5], "w": v[6]}}}
    return {"header": header, "point": {"x": v[0], "y": v[1], "z": v[2]}}


_CHECKED = False


def check() -> None:
    """Once per process: the columnar CDR equals mcap-ros2-support's encoder on a sample."""
    global _CHECKED
    if _CHECKED:
        return
    t = 12_345_678_901
    for kind, typ, text, vals in (
            ("pose", POSE_TYPE, POSE_MSGDEF, pose_doubles(np.array([0.5]), np.array([-1.25]),
                                                          np.array([2.0]))[0]),
            ("point", POINT_TYPE, POINT_MSGDEF, np.array([0.3, -0.7, 0.0]))):
        encode = serialize_dynamic(typ, text)[typ]
        want = bytes(encode(ros_message(kind, t, vals)))
        got = cdr_stamped(np.array([t]), np.asarray(vals)[None, :])[0].tobytes()
        if want != got:
            raise AssertionError(f"columnar CDR of {typ} differs from mcap-ros2-support's")
    _CHECKED = True

