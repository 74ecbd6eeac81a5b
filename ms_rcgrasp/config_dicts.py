"""Config dataclasses from JSON-like dicts, strictly: a typo in a preset or an env kwarg is an
error naming the key, never a silently ignored setting. Training configs, presets and the envs'
`thresholds=` / `perception=` arguments all come through here."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

import dacite

T = TypeVar("T")


def read_json_object(path: Path, what: str, hint: str = "") -> dict:
    """The JSON object in `path`; a missing or truncated file or another JSON value is a
    ValueError naming the file and `what` it should hold (`hint`: what the reader should do about it)."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a {what} ({exc}){hint}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a {what} holds a JSON object, got {type(data).__name__}")
    return data


def strict_from_dict(cls: type[T], data: dict, what: str) -> T:
    """`cls` from a dict; unknown or mistyped keys raise a ValueError naming them and `what`."""
    try:
        return dacite.from_dict(cls, data, config=dacite.Config(strict=True, cast=[tuple]))
    except (dacite.DaciteError, TypeError) as exc:
        raise ValueError(f"invalid {what}: {exc}") from None


def config_argument(cls: type[T], value: T | dict | None, what: str) -> T:
    """An env keyword argument that takes the config itself, a dict of its fields (what a JSON
    training config carries to remote workers) or None for the defaults."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        return strict_from_dict(cls, value, what)
    raise TypeError(f"{what} must be a {cls.__name__} or a dict, got {type(value).__name__}")
