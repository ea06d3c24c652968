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

The JSON texts are built column by column with Arrow, a block of trials at once, and written
by :func:`bench.logs.mcap_file.write_file` (a Python call per message would cost more than the
run that made the messages). Tests read the files back with ``mcap.reader.make_reader`` and the
non-seeking reader with CRC checks.

Sources are columnar batches of messages (:class:`bench.logs.records.Batch`) on declared
channels (:class:`bench.logs.records.ChannelSpec`). The plant's scene (:mod:`bench.logs.scenes`)
adds channels after the JSON ones: an arena scene the ROS 2 ``/exp/NNN/pose``
(``geometry_msgs/msg/PoseStamped``) and ``/exp/NNN/goal`` (``geometry_msgs/msg/PointStamped``),
schema encoding ``ros2msg``, message encoding ``cdr`` (:func:`bench.logs.ros2bag.pose_sources`),
and Foxglove's pose and scene channels; a link scene Foxglove's transforms and scene
(:mod:`bench.logs.foxglove`). The profile stays ``""``: the ros2 profile requires every
channel to be CDR.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from bench.logs import foxglove, layout, ros2bag, scenes
from bench.logs.files import JobContext, companion, pause_point
from bench.logs.mcap_file import write_file
from bench.logs.records import (
    Batch,
    ChannelSpec,
    job_metadata,
    library_id,
    logged_trials,
    trial_blocks,
)
from bench.logs.scenes import ArenaView, LinkView
from bench.run.runner import Trajectories
from bench.store import arrow, atomic

STEP_SCHEMA = "rewardlab.Step"
TRIAL_SCHEMA = "rewardlab.Trial"


# ------------------------------------------------------------------ JSON text, columnar

def _num(values: np.ndarray) -> pa.Array:
    """Shortest round-trip decimal text of float64 values; null for NaN and ±inf."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    text = pc.cast(arrow.array(values), pa.string())
    bad = ~np.isfinite(values)
    if bad.any():
        text = pc.if_else(arrow.array(bad), arrow.text("null"), text)
    return text


def _int(values: np.ndarray) -> pa.Array:
    return pc.cast(arrow.array(np.ascontiguousarray(values, dtype=np.int64)), pa.string())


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
    (on channels declared after these, see :func:`write`)."""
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
    logged = logged_trials(ctx, T)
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
                            ',"diverged":', pc.if_else(arrow.array(div), arrow.text("true"), arrow.text("false"))]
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


def write(path: Path, traj: Trajectories, ctx: JobContext) -> dict[str, int]:
    """Write the MCAP file of ``traj`` (the job's seeds) to ``path``, and its companions
    (:data:`bench.logs.files.COMPANIONS`) beside it: the Foxglove layout and, for a plant with
    an arena scene, the ROS 2 bag (:mod:`bench.logs.ros2bag`). The companions are complete,
    under their final names, before this file is: its rename is the commit point of the
    three."""
    view = scenes.view(traj.info, ctx.cell_json)
    scene = view if isinstance(view, ArenaView) else None
    arm = view if isinstance(view, LinkView) else None
    folder = Path(path).parent
    atomic.write_text(companion(folder, ctx.first, ctx.last, "mcap", layout.SUFFIX),
                      layout.layout(traj, ctx, arm, scene))
    if scene is not None:
        atomic.write_with(companion(folder, ctx.first, ctx.last, "mcap", ros2bag.SUFFIX),
                          lambda tmp: ros2bag.write(tmp, traj, ctx, scene))
    offset = 2 * len(traj.seeds)
    extra_channels: list[ChannelSpec] = []
    sources: list[Callable[[list[int]], list[Batch]]] = []
    if scene is not None:
        for make in (ros2bag.pose_sources, foxglove.arena_sources):
            chans, batches = make(traj, ctx, scene, offset=offset)
            extra_channels += chans
            sources.append(batches)
            offset += len(chans)
    if arm is not None:
        chans, batches = foxglove.link_sources(traj, ctx, arm, offset=offset)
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
