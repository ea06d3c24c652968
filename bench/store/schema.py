"""The shape of every JSON file of a results folder, and the one checker of them all.

A results folder may come from elsewhere (copied, half-synced, edited by hand): a file that
parses but holds the wrong shape must be damage named on one line, never a reader's
``KeyError``. A schema is plain data:

- a type (or a tuple of types): the value is an instance (``bool`` is no number here);
- ``NUMBER``: an int or a float, not a bool;
- ``Where(test, what)``: ``test(value)`` holds (``what`` says what was expected);
- ``[item]``: a list whose every element matches ``item``;
- ``Map(value)``: an object with string keys, every value matching ``value``;
- ``{"name": schema, "name?": schema}``: an object with those fields (``?``: optional);
  other fields are allowed (a newer writer may add some).

:func:`problem` names the first field that does not match (``cells[2].key: ...``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable

from bench.plan.grid import KEY_LENGTH


@dataclass(frozen=True)
class Where:
    test: Callable[[Any], bool]
    what: str


@dataclass(frozen=True)
class Map:
    value: Any


NUMBER = Where(lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number")
INT = Where(lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer")
COUNT = Where(lambda v: INT.test(v) and v >= 0, "an integer >= 0")
_KEY = re.compile(f"[0-9a-f]{{{KEY_LENGTH}}}")
_SHA256 = re.compile("[0-9a-f]{64}")
CELL_KEY = Where(lambda v: isinstance(v, str) and _KEY.fullmatch(v) is not None,
                 "a cell key")
SHA256 = Where(lambda v: isinstance(v, str) and _SHA256.fullmatch(v) is not None,
               "a sha256 in hex")

INDEX_CELL = {"key": CELL_KEY, "label?": str, "axes?": dict, "plant?": str, "learner?": str,
              "reward?": str}
INDEX = {"cells": [INDEX_CELL], "grid?": str, "base_seed?": (int, type(None)),
         "runs?": Map([INDEX_CELL])}
CELL = {"grid": str, "key": CELL_KEY, "digest": SHA256, "axes": dict,
        "document": {"schedule": dict, "plant": {"name": str}, "learner": {"name": str},
                     "reward": {"name": str}}}
META = {"versions": Map(str), "git_commit": (str, type(None)), "platform": str, "grid": str,
        "key": CELL_KEY, "finished_unix": NUMBER, "machine?": str, "wall_time_s?": NUMBER,
        "seeds_computed?": [INT], "workers?": INT, "repaired?": bool}
TRAJECTORY_INFO = {"dt": NUMBER, "state_names": [str], "state_units": [str],
                   "action_names": [str], "action_units": [str], "component_names": [str],
                   "trials": COUNT, "steps": COUNT, "state_wrap?": [bool],
                   "event_names?": [str], "gamma?": NUMBER, "continuing?": bool,
                   "greedy_final?": bool}
MANIFEST = {"files": Map({"sha256": SHA256, "bytes": COUNT})}
ERRORS = [{"seeds": [INT], "error": str, "log?": str}]

INTERVAL = Where(lambda v: isinstance(v, list) and len(v) == 3 and all(NUMBER.test(x) for x in v),
                 "[estimate, low, high]")
SUMMARY = {"claims": Map(Map({"verdict?": (str, type(None))})),
           "metrics": Map(Map({"key": str, "config?": str, "final_return?": INTERVAL}))}
"""A night's ``summary.json`` (:mod:`bench.nightly`), as far as the next night compares it."""

FILES = {"index.json": INDEX, "cell.json": CELL, "meta.json": META,
         "trajectory_info.json": TRAJECTORY_INFO, "manifest.json": MANIFEST,
         "errors.json": ERRORS, "summary.json": SUMMARY}
"""The schema of each results file, by file name."""


def _what(schema: Any) -> str:
    if isinstance(schema, Where):
        return schema.what
    if isinstance(schema, tuple):
        return " or ".join(_what(s) for s in schema)
    if isinstance(schema, type):
        return {str: "a string", bool: "true or false", dict: "an object", list: "a list",
                int: "an integer", float: "a number", type(None): "null"}.get(
                    schema, schema.__name__)
    return "a list" if isinstance(schema, list) else "an object"


def _got(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _matches_type(value: Any, schema: Any) -> bool:
    if isinstance(schema, tuple):
        return any(_matches_type(value, s) for s in schema)
    if isinstance(schema, Where):
        return schema.test(value)
    if schema in (int, float) and isinstance(value, bool):
        return False
    return isinstance(value, schema)


def problem(value: Any, schema: Any, where: str = "") -> str | None:
    """Why ``value`` does not match ``schema`` (naming the field), or None if it does."""
    at = where or "the file"
    if isinstance(schema, list):
        if not isinstance(value, list):
            return f"{at}: expected a list, got {_got(value)}"
        for i, item in enumerate(value):
            if (why := problem(item, schema[0], f"{where}[{i}]")) is not None:
                return why
        return None
    if isinstance(schema, (dict, Map)):
        if not isinstance(value, dict):
            return f"{at}: expected an object, got {_got(value)}"
        if isinstance(schema, Map):
            for name, item in value.items():
                if (why := problem(item, schema.value, f"{where}.{name}" if where else name)):
                    return why
            return None
        for name, sub in schema.items():
            field = name.rstrip("?")
            path = f"{where}.{field}" if where else field
            if field not in value:
                if not name.endswith("?"):
                    return f"{path}: missing"
                continue
            if (why := problem(value[field], sub, path)) is not None:
                return why
        return None
    if not _matches_type(value, schema):
        return f"{at}: expected {_what(schema)}, got {_got(value)}"
    return None
