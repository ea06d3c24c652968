"""A plant's scene, resolved against one job: which columns of the stored arrays the writers
draw, and the constants they draw with.

The plant says what it looks like (its optional ``scene()``, :data:`bench.types.Scene`, plain
data that names state and action columns); this module finds the plant of a job's cell (the
resolved cell's plant name and config, through the registry, as the runner builds it) and turns
the column names into indices of the job's arrays. The writers (:mod:`bench.logs.rerun_log`,
:mod:`bench.logs.mcap_log`, :mod:`bench.logs.foxglove`, :mod:`bench.logs.ros2bag`) know the
kinds of scene, never a plant or its column names. A plant without ``scene`` gets the generic
logs (states, actions, rewards and learning curves) and no picture.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from bench import config as cfg
from bench.plan import registry
from bench.types import ArenaScene, LinkScene, Scene


@dataclass(frozen=True)
class LinkView:
    """A :class:`~bench.types.LinkScene` of one job: where φ is, l, and the target angle."""

    name: str
    phi: int
    length: float
    target: float | None        # the reward's target angle φ_d, if it has one


@dataclass(frozen=True)
class ArenaView:
    """An :class:`~bench.types.ArenaScene` of one job: its columns as indices."""

    x: int
    y: int
    theta: int
    goal_x: int
    goal_y: int
    half: float | None
    obstacles: tuple[tuple[float, float, float], ...]
    goal_radius: float | None
    robot_radius: float
    turn: int | None            # action column of ω; None: no such action
    speed: int | None           # action column of v; None: ``fixed_speed``
    fixed_speed: float


View = LinkView | ArenaView


@functools.lru_cache(maxsize=64)
def plant_scene(cell_json: str) -> Scene | None:
    """The scene of the plant of a resolved cell (canonical JSON of its record), or None."""
    if not cell_json:
        return None
    plant = ((json.loads(cell_json).get("document") or {}).get("plant")) or {}
    if not plant.get("name"):
        return None
    klass = registry.load("plant", plant["name"])
    config = cfg.build(klass.Config, dict(plant.get("config") or {}), f"plant {plant['name']}")
    describe = getattr(klass(config), "scene", None)
    return describe() if describe is not None else None


def _index(names: Sequence[str], column: str, what: str) -> int:
    if column not in names:
        raise ValueError(f"the plant's scene names {what} column {column!r}, which is not one "
                         f"of {list(names)}: fix the plant's scene()")
    return list(names).index(column)


def _reward_target(record: dict[str, Any], key: str | None, state_names: Sequence[str],
                   phi: int) -> float | None:
    if key is None:
        return None
    target = (((record.get("document") or {}).get("reward") or {}).get("config") or {}).get(key)
    if isinstance(target, list) and len(target) == len(state_names):
        return float(target[phi])
    return None


def view(info: dict[str, Any], cell_json: str) -> View | None:
    """The scene of a job with trajectory info ``info`` (state and action names), or None."""
    scene = plant_scene(cell_json)
    states = list(info.get("state_names", ()))
    if isinstance(scene, LinkScene):
        phi = _index(states, scene.angle, "the state")
        return LinkView(name=scene.name, phi=phi, length=scene.length,
                        target=_reward_target(json.loads(cell_json), scene.target_key, states,
                                              phi))
    if isinstance(scene, ArenaScene):
        actions = list(info.get("action_names", ()))
        return ArenaView(
            *(_index(states, c, "the state") for c in
              (scene.x, scene.y, scene.heading, scene.goal_x, scene.goal_y)),
            half=scene.half, obstacles=tuple(scene.obstacles), goal_radius=scene.goal_radius,
            robot_radius=scene.robot_radius,
            turn=None if scene.turn is None else _index(actions, scene.turn, "the action"),
            speed=None if scene.speed is None else _index(actions, scene.speed, "the action"),
            fixed_speed=scene.fixed_speed)
    return None
