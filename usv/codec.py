"""Wire codec: msgpack on the wire, validated against the message's JSON Schema both ways.

Non-finite floats (NaN, inf) are never valid on the wire: schemas use ``null`` for unknown.
A bad payload raises ``MessageError`` carrying the schema name and the reason.
"""

from __future__ import annotations

import math
import re
from functools import cache
from typing import Any

import jsonschema_rs
import msgpack

from schemas.registry import load_schema


class MessageError(ValueError):
    """A payload that is not a valid message of its schema."""

    def __init__(self, schema: str, reason: str) -> None:
        super().__init__(f"{schema}: {reason}")
        self.schema = schema
        self.reason = reason


@cache
def _validator(schema: str) -> Any:
    return jsonschema_rs.validator_for(load_schema(schema))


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


# A msgpack float64 (0xcb) or float32 (0xca) whose exponent bits are all ones: NaN or ±inf.
# Every float on the wire carries one of these tags, so a payload with no match holds none; a
# match inside a string or an integer is a false alarm that the walk over the message settles.
_MAYBE_NON_FINITE = re.compile(rb"\xcb[\x7f\xff][\xf0-\xff]|\xca[\x7f\xff][\x80-\xff]")


def _check_map(schema: str, msg: Any) -> None:
    if not isinstance(msg, dict):
        raise MessageError(schema, f"expected a map, got {type(msg).__name__}")


def _check_finite(schema: str, msg: Any) -> None:
    bad = None if _all_finite(msg) else _first_non_finite(msg)
    if bad:
        raise MessageError(schema, f"non-finite number at {bad}")


def _schema_error(validator: Any, msg: Any) -> str | None:
    try:
        if validator.is_valid(msg):
            return None
        validator.validate(msg)
    except jsonschema_rs.ValidationError as exc:
        where = "/" + "/".join(str(p) for p in exc.instance_path)
        return f"{where}: {exc.message}"
    except ValueError as exc:  # a Python type the validator has no JSON word for
        return f"not a JSON value: {exc}"
    return "invalid"  # unreachable: is_valid and validate disagree


def check_schema(schema: str, msg: Any) -> None:
    """``MessageError`` unless ``msg`` (finite, or checked elsewhere) is valid for ``schema``."""
    v = _validator(schema)
    reason = _schema_error(v, msg)
    if reason is None:
        return
    if reason.startswith("not a JSON value"):
        # a float or int subclass (numpy's float64) travels as its plain value: judge that
        try:
            wire = msgpack.unpackb(msgpack.packb(msg, use_bin_type=True), raw=False)
        except (OverflowError, ValueError, TypeError):
            wire = None
        if wire is not None:
            reason = _schema_error(v, wire)
            if reason is None:
                return
    _check_finite(schema, msg)  # the validator reads NaN as null: name it for what it is
    raise MessageError(schema, reason)


def validate(schema: str, msg: Any) -> dict:
    """Check ``msg`` against ``schema``; return it, or raise ``MessageError``."""
    _check_map(schema, msg)
    _check_finite(schema, msg)
    check_schema(schema, msg)
    return msg


class PackError(MessageError):
    """A valid message that msgpack cannot hold (e.g. an integer beyond 64 bits)."""


def encode(schema: str, msg: dict) -> bytes:
    """Validate and pack a message; ``MessageError`` (``PackError``) if it cannot be."""
    _check_map(schema, msg)
    check_schema(schema, msg)
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError) as exc:
        raise PackError(schema, f"cannot pack: {exc!r}") from None
    if _MAYBE_NON_FINITE.search(payload):  # the walk only when the bytes say it may be needed
        _check_finite(schema, msg)
    return payload


def decode(schema: str, payload: bytes) -> dict:
    """Unpack and validate a message; ``MessageError`` if it is not one."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError,
            TypeError) as exc:
        raise MessageError(schema, f"not msgpack: {exc}") from None
    _check_map(schema, msg)
    if _MAYBE_NON_FINITE.search(payload):
        _check_finite(schema, msg)
    check_schema(schema, msg)
    return msg
