"""Typed configs as JSON and from the command line: frozen (nested) dataclasses, `a.b=value` overrides."""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from typing import Any


def to_dict(config) -> dict:
    """A (nested) dataclass as plain JSON-able data."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def from_dict(cls, values: dict):
    """Rebuilds a (nested) dataclass of type `cls` from `to_dict` output; unknown keys are an error."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(fields)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    kwargs = {}
    for name, value in values.items():
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            kwargs[name] = from_dict(kind, value)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def without_seed(config):
    """`config` with its seed at 0: the config as a compiled program sees it. A seed only picks random numbers,
    which reach the programs as rng arguments, so runs that differ only in their seeds (a sweep's) can share
    the functions and static arguments that are keyed on their configs, and with them one compilation."""
    return dataclasses.replace(config, seed=0)


def check_fields(config, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = (),
                 fractions: tuple[str, ...] = ()) -> None:
    """Raises ValueError naming the field when a float field of `config` is NaN or infinite, a `positive` one
    is not > 0, a `non_negative` one is < 0, or a `fractions` one is outside [0, 1]. For `__post_init__`."""
    name = type(config).__name__
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{name}.{field.name} must be finite, got {value}")
    for field in positive:
        if not getattr(config, field) > 0:
            raise ValueError(f"{name}.{field} must be > 0, got {getattr(config, field)}")
    for field in non_negative:
        if not getattr(config, field) >= 0:
            raise ValueError(f"{name}.{field} must be >= 0, got {getattr(config, field)}")
    for field in fractions:
        if not 0.0 <= getattr(config, field) <= 1.0:
            raise ValueError(f"{name}.{field} must be in [0, 1], got {getattr(config, field)}")


def _parse(text: str, current: Any) -> Any:
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"expected true/false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, tuple):
        return tuple(type(current[0])(t) if current else int(t) for t in text.split(","))
    if current is None:
        return json.loads(text)
    return type(current)(text)


def override(config, assignments: list[str]):
    """Returns `config` with `field.sub=value` assignments applied (values parsed as the field's type)."""
    for assignment in assignments:
        if "=" not in assignment:
            raise ValueError(f"override {assignment!r}: expected field=value (e.g. model.layers=2)")
        path, text = assignment.split("=", 1)
        config = _replace_path(config, path.split("."), text, assignment)
    return config


def _replace_path(config, path: list[str], text: str, assignment: str):
    names = {f.name for f in dataclasses.fields(config)}
    if path[0] not in names:
        raise ValueError(f"override {assignment!r}: {type(config).__name__} has no field {path[0]!r}; "
                         f"fields: {sorted(names)}")
    current = getattr(config, path[0])
    if dataclasses.is_dataclass(current) and len(path) == 1:
        fields = sorted(f.name for f in dataclasses.fields(current))
        raise ValueError(f"override {assignment!r}: {path[0]!r} is a section, set one of its fields "
                         f"({path[0]}.{fields[0]}=..., fields: {fields})")
    if len(path) > 1 and not dataclasses.is_dataclass(current):
        raise ValueError(f"override {assignment!r}: {path[0]!r} is a value, not a section")
    if len(path) > 1:
        return dataclasses.replace(config, **{path[0]: _replace_path(current, path[1:], text, assignment)})
    try:
        return dataclasses.replace(config, **{path[0]: _parse(text, current)})
    except ValueError as error:  # a value that does not parse, or that the config's checks refuse
        raise ValueError(f"override {assignment!r}: {error}") from None


def _type_name(kind) -> str:
    return kind.__name__ if isinstance(kind, type) else str(kind).replace("typing.", "")


def describe(config, other=None, other_name: str = "paper", prefix: str = "") -> str:
    """Every field `--set` accepts, one per line: `path: type = value`, with `other`'s value beside where the
    two configs (e.g. the cpu and paper presets) differ. For a training script's `--help`."""
    hints = typing.get_type_hints(type(config))
    lines = []
    for field in dataclasses.fields(config):
        value, path = getattr(config, field.name), prefix + field.name
        theirs = getattr(other, field.name) if other is not None else None
        if dataclasses.is_dataclass(value):
            lines.append(describe(value, theirs, other_name, path + "."))
            continue
        note = f"  ({other_name}: {theirs!r})" if other is not None and theirs != value else ""
        lines.append(f"  {path}: {_type_name(hints[field.name])} = {value!r}{note}")
    return "\n".join(lines)
