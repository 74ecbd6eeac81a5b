"""JSON from outside the process, parsed within limits that a hostile sender cannot get around.

`json.loads` trusts its input in three ways that a 10 KB message breaks: nesting (`[` x 5000
raises `RecursionError`, which callers catching `JSONDecodeError` let through and which took
down a handler), numbers (`1e999` parses as infinity, 5000 digits raise a plain `ValueError`
from `int`), and size. Every JSON that arrives over Zenoh, a WebSocket or a recording file goes
through `loads`: it bounds the size and the nesting depth before parsing, refuses non-finite
numbers, integers beyond 64 bits and NaN/Infinity literals, and raises `JSONInputError` (a `ValueError`) naming what was
wrong, whatever the parser itself would have raised.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

MAX_DEPTH = 32
"""nesting depth of arrays and objects (our deepest message, a training config, has 6)"""

_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


class JSONInputError(ValueError):
    """JSON refused before or while parsing; the text says why."""


def nesting_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in `text`, brackets inside strings not counted
    (an unterminated string counts as text: the parser refuses it anyway)."""
    skeleton = np.frombuffer(_STRINGS.sub('""', text).encode("utf-8", "replace"), dtype=np.uint8)
    steps = np.isin(skeleton, (ord("["), ord("{"))).astype(np.int64) - np.isin(skeleton, (ord("]"), ord("}")))
    return int(np.cumsum(steps).max(initial=0))


def loads(data: bytes | str, *, max_bytes: int, max_depth: int = MAX_DEPTH, what: str = "JSON") -> Any:
    """Parse `data` (UTF-8 bytes or text) or raise `JSONInputError` naming `what` and the problem."""
    if not isinstance(data, (bytes, bytearray, memoryview, str)):
        raise JSONInputError(f"{what} must be text, got {type(data).__name__}")
    if len(data) > max_bytes:
        raise JSONInputError(f"{what} of {len(data)} bytes exceeds {max_bytes}")
    try:
        text = data.decode("utf-8") if isinstance(data, (bytes, bytearray, memoryview)) else data
    except UnicodeDecodeError as exc:
        raise JSONInputError(f"{what} is not UTF-8: {exc}") from None
    depth = nesting_depth(text)
    if depth > max_depth:
        raise JSONInputError(f"{what} nests {depth} levels deep, more than {max_depth}")
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float, parse_int=_bounded_int)
    except JSONInputError as exc:
        raise JSONInputError(f"{what}: {exc}") from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, int digit limits, and anything the depth scan missed
        raise JSONInputError(f"{what} is not valid JSON: {exc}") from None


def _reject_constant(name: str):
    raise JSONInputError(f"{name} is not a number JSON input may carry")


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > 19:  # beyond int64: no field of ours, and float() of it may overflow
        raise JSONInputError(f"the integer {text[:20]}... has {len(text)} digits")
    return int(text)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise JSONInputError(f"the number {text[:20]} is not finite")
    return value
