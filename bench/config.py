"""Plugin configs: frozen dataclasses built from TOML values, and their canonical JSON.

TOML ``1`` and ``1.0`` coerce by the field's annotation before hashing, so equal configs hash
equally whatever the file wrote.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from typing import Any, Literal, get_args, get_origin, get_type_hints

from bench.errors import ConfigError, did_you_mean


def field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    origin = get_origin(annotation)
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where} must be true or false, got {value!r}", "write true or false")
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be an integer, got {value!r}", "write a whole number")
        if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
            raise ConfigError(f"{where} must be an integer, got {value!r}", "write a whole number")
        return int(value)
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}", "write a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where} must be finite, got {value!r}", "write a finite number")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a string, got {value!r}", "quote the value")
        return value
    if origin is Literal:
        choices = get_args(annotation)
        if value not in choices:
            raise ConfigError(f"{where} must be one of {', '.join(map(repr, choices))}, "
                              f"got {value!r}", f"write one of {', '.join(map(repr, choices))}")
        return value
    if origin is tuple:
        args = get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {value!r}", "write [a, b, ...]")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where} must have {len(args)} entries, got {len(value)}",
                              f"write a list of {len(args)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        args = get_args(annotation)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as err:
                errors.append(err)
        raise errors[0]
    raise ConfigError(f"{where} has an unsupported annotation {annotation!r}",
                      "use bool, int, float, str, Literal or tuple fields")


def build(cls: type, params: dict[str, Any], where: str) -> Any:
    """``cls(**params)`` with unknown keys rejected (did-you-mean) and values coerced."""
    if not dataclasses.is_dataclass(cls):
        raise ConfigError(f"{where}: Config {cls!r} is not a dataclass",
                          "make the plugin's Config a frozen dataclass")
    hints = get_type_hints(cls)
    names = field_names(cls)
    kwargs = {}
    for key, value in params.items():
        if key not in names:
            raise ConfigError(
                f"unknown parameter '{key}' for {where}.{did_you_mean(key, names)}",
                f"Known parameters: {', '.join(names) or '(none)'}")
        kwargs[key] = _coerce(value, hints[key], f"{where}.{key}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}", "fix the parameter") from None


def to_dict(config: Any) -> dict[str, Any]:
    """A config as plain JSON-able values (tuples become lists)."""
    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v
    return {f.name: plain(getattr(config, f.name)) for f in dataclasses.fields(config)}


def canonical_json(obj: Any) -> str:
    """Canonical JSON: sorted keys, no spaces, floats by ``repr`` (shortest round-trip)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def describe_fields(cls: type) -> list[tuple[str, str, Any]]:
    """(name, type, default) of each config field, for ``rewardlab list``."""
    hints = get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        t = hints[f.name]
        tname = getattr(t, "__name__", None) or str(t).replace("typing.", "")
        if get_origin(t) is Literal:
            tname = "|".join(map(str, get_args(t)))
        out.append((f.name, tname, default))
    return out
