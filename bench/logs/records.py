"""What the MCAP writers share: channel declarations, columnar batches of messages, the
blocks of trials they are built in, and the records that say which job a file holds."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa
from mcap.writer import LIBRARY_IDENTIFIER
from mcap_ros2 import __version__ as MCAP_ROS2_VERSION

from bench.logs import nav
from bench.logs.files import JobContext
from bench.logs.scenes import ArenaView
from bench.run.runner import Trajectories

BLOCK_MESSAGES = 40_000      # messages built at once: bounds the memory (and page faults)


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


def binary(rows: np.ndarray) -> pa.Array:
    """(N, size) uint8 -> a binary array of N values of ``size`` bytes."""
    N, size = rows.shape
    return pa.Array.from_buffers(pa.large_binary(), N, [
        None, pa.py_buffer(np.arange(N + 1, dtype=np.int64) * size),
        pa.py_buffer(np.ascontiguousarray(rows).tobytes())])


def logged_trials(ctx: JobContext, T: int) -> list[int]:
    """The trials whose steps a file of ``ctx``'s log mode holds (every trial, or the last)."""
    return list(range(T)) if ctx.mode == "all" else [T - 1]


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


def library_id(versions: dict[str, str], ros2: bool = False) -> str:
    out = f"rewardlab/{versions.get('rewardlab', '?')} {LIBRARY_IDENTIFIER}"
    if ros2:
        out += f" mcap-ros2-support/{MCAP_ROS2_VERSION}"
    return out


def job_metadata(traj: Trajectories, ctx: JobContext, scene: ArenaView | None = None
                 ) -> list[tuple[str, dict[str, str]]]:
    """The ``rewardlab`` metadata record: keys in a fixed order, values JSON text."""
    info = traj.info
    arena: dict[str, str] = {}
    if scene is not None:
        T, S = traj.states.shape[1], traj.states.shape[2] - 1
        every = nav.stride(T if ctx.mode == "all" else 1, S)
        arena = {"navigation": json.dumps({
            "pose_channel": "/exp/NNN/pose", "goal_channel": "/exp/NNN/goal",
            "frame_id": nav.FRAME_ID, "pose_every_steps": every,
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
        **arena,
    })]


