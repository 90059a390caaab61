"""Wire codec: msgpack on the wire, validated against the message's JSON Schema both ways.

Non-finite floats (NaN, inf) are never valid on the wire: schemas use ``null`` for unknown.
A bad payload raises ``MessageError`` carrying the schema name and the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import fastjsonschema
import msgpack

from schemas.registry import load_schema


class MessageError(ValueError):
    """A payload that is not a valid message of its schema."""

    def __init__(self, schema: str, reason: str) -> None:
        super().__init__(f"{schema}: {reason}")
        self.schema = schema
        self.reason = reason


@cache
def _validator(schema: str) -> Callable[[Any], Any]:
    return fastjsonschema.compile(load_schema(schema))


def _all_finite(obj: Any) -> bool:
    """Fast pass of every message (no path strings): x - x is 0 for finite x, NaN for NaN/inf."""
    if isinstance(obj, float):
        return obj - obj == 0.0
    if isinstance(obj, dict):
        obj = obj.values()
    elif not isinstance(obj, (list, tuple)):
        return True
    for v in obj:  # floats checked inline: no call per number
        if isinstance(v, float):
            if v - v != 0.0:
                return False
        elif isinstance(v, (dict, list, tuple)) and not _all_finite(v):
            return False
    return True


def _first_non_finite(obj: Any, path: str = "") -> str | None:
    """Where the first non-finite number is, for the error (only run when there is one)."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (path or "/")
    if isinstance(obj, dict):
        for k, v in obj.items():
            bad = _first_non_finite(v, f"{path}/{k}")
            if bad:
                return bad
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            bad = _first_non_finite(v, f"{path}/{i}")
            if bad:
                return bad
    return None


def validate(schema: str, msg: Any) -> dict:
    """Check ``msg`` against ``schema``; return it, or raise ``MessageError``."""
    if not isinstance(msg, dict):
        raise MessageError(schema, f"expected a map, got {type(msg).__name__}")
    bad = None if _all_finite(msg) else _first_non_finite(msg)
    if bad:
        raise MessageError(schema, f"non-finite number at {bad}")
    try:
        _validator(schema)(msg)
    except fastjsonschema.JsonSchemaValueException as exc:
        raise MessageError(schema, exc.message) from None
    return msg


class PackError(MessageError):
    """A valid message that msgpack cannot hold (e.g. an integer beyond 64 bits)."""


def encode(schema: str, msg: dict) -> bytes:
    """Validate and pack a message; ``MessageError`` (``PackError``) if it cannot be."""
    msg = validate(schema, msg)
    try:
        return msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError) as exc:
        raise PackError(schema, f"cannot pack: {exc!r}") from None


def decode(schema: str, payload: bytes) -> dict:
    """Unpack and validate a message; ``MessageError`` if it is not one."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError,
            TypeError) as exc:
        raise MessageError(schema, f"not msgpack: {exc}") from None
    return validate(schema, msg)
