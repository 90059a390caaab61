"""Wire codec: msgpack on the wire, validated against the message's JSON Schema both ways.

Non-finite floats (NaN, inf) are never valid on the wire: schemas use ``null`` for unknown.
A bad payload raises ``MessageError`` carrying the schema name and the reason.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from decimal import Decimal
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


class PackError(MessageError):
    """A valid message that msgpack cannot hold (e.g. an integer beyond 64 bits)."""


@cache
def _checker(schema: str) -> tuple[Any, bool]:
    """The schema's validator, and whether it has contents that validator does not look at
    (``_open_maps``): one cache lookup per message."""
    root = load_schema(schema)
    return jsonschema_rs.validator_for(root), _open_maps(root, root)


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


_JSON_TYPES = (dict, list, tuple, str, int, float, bool, type(None))  # what the validator reads
_PACKABLE = (dict, list, tuple, str, bytes, int, float, type(None))  # subclasses too, for msgpack


def _first_odd(obj: Any, ok: Callable[[Any], bool], path: str = "") -> str | None:
    """The path of the first value (or map key) that ``ok`` refuses, for an error message."""
    if type(obj) is dict:
        for k, v in obj.items():
            where = f"{path}/{k}"
            bad = where if not ok(k) else _first_odd(v, ok, where)
            if bad:
                return bad
    elif type(obj) in (list, tuple):
        for i, v in enumerate(obj):
            bad = _first_odd(v, ok, f"{path}/{i}")
            if bad:
                return bad
    elif not ok(obj):
        return path or "/"
    return None


def _unpackable_at(msg: Any) -> str:
    """Where msgpack fails: a type it has no format for, else (an integer beyond 64 bits) "/"."""
    def ok(v: Any) -> bool:
        return isinstance(v, _PACKABLE) and not (type(v) is int and not -2**63 <= v < 2**64)
    return _first_odd(msg, ok) or "/"


_LONG_NUMBER = re.compile(r"-?\d{17,}(?:\.\d+)?")  # the validator writes 1e308 out in full
REASON_CHARS = 300  # a validator's message quotes the value: a 2 MB string must not come back


def shorten(text: str, limit: int = REASON_CHARS) -> str:
    """A reason fit to reply or log: cut at ``limit`` characters, saying how long it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def _compact_numbers(text: str) -> str:
    def g(num: str) -> str:
        x = float(num)  # past 1.8e308 infinite: Decimal then
        return f"{x:.6g}" if math.isfinite(x) else f"{Decimal(num):.6g}"

    return _LONG_NUMBER.sub(lambda m: g(m.group()), text)


def _schema_error(validator: Any, msg: Any) -> tuple[str | None, bool]:
    """(why ``msg`` is invalid or None, whether it holds a type the validator cannot read)."""
    try:
        if validator.is_valid(msg):
            return None, False
        validator.validate(msg)
    except jsonschema_rs.ValidationError as exc:
        where = "/" + "/".join(str(p) for p in exc.instance_path)
        return f"{where}: {shorten(_compact_numbers(exc.message))}", False
    except ValueError as exc:  # e.g. numpy's float64, bytes: no JSON word for them
        where = _first_odd(msg, lambda v: type(v) in _JSON_TYPES) or "/"
        return f"{where}: not a JSON value ({exc})", True
    return "invalid", False  # unreachable: is_valid and validate disagree


_VALUE_KEYWORDS = ("properties", "patternProperties")  # maps of names to the values' schemas
_BRANCHES = ("allOf", "anyOf", "oneOf", "if", "then", "else")  # more rules on the same value


def _types(node: dict) -> set[str]:
    t = node.get("type")
    return {t} if isinstance(t, str) else set(t) if isinstance(t, list) else set()


def _open_maps(node: Any, root: dict, seen: frozenset[str] = frozenset(),
               branch: bool = False) -> bool:
    """Does a value this (sub)schema describes reach contents the validator does not look at:
    a map's keys it does not name (no ``additionalProperties: false``), an array's items with no
    ``items``, or a value with no type (``{}``, ``true``)? ``branch``: a combinator's branch,
    which adds rules to a value that its parent already types."""
    if node is True:
        return not branch
    if not isinstance(node, dict):
        return False
    ref = node.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/"):
        if ref in seen:
            return False
        target: Any = root
        for part in ref[2:].split("/"):
            target = target.get(part, {}) if isinstance(target, dict) else {}
        return _open_maps(target, root, seen | {ref}, branch)
    types = _types(node)
    if not branch and not types and "enum" not in node and "const" not in node and not any(
            k in node for k in _BRANCHES):
        return True
    if "object" in types and node.get("additionalProperties", True) is True:
        return True
    if "array" in types and "items" not in node:
        return True
    subs: list[tuple[Any, bool]] = [(v, False) for k in _VALUE_KEYWORDS
                                    for v in node.get(k, {}).values()]
    items = node.get("items")
    subs += [(v, False) for v in (items if isinstance(items, list) else [items] if items else [])]
    if isinstance(node.get("additionalProperties"), dict):
        subs.append((node["additionalProperties"], False))
    for k in _BRANCHES:
        v = node.get(k)
        subs += [(b, True) for b in (v if isinstance(v, list) else [v] if v else [])]
    return any(_open_maps(v, root, seen, b) for v, b in subs)


def _has_open_maps(schema: str) -> bool:
    """Whether ``schema`` has contents the validator does not look at (``_open_maps``). Where it
    looks it refuses a non-string key or bytes; inside an untyped value it does not, and msgpack
    packs them as they are: a non-string key that every decode then refuses, bytes that no JSON
    log can hold."""
    return _checker(schema)[1]


def _not_json_at(obj: Any, path: str = "", values: bool = True) -> str | None:
    """Where the first non-string map key (or, with ``values``, bytes value) is, with what it
    is; None if none."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, str):
                return f"{path or '/'}: map key {k!r} is not a string"
            bad = _not_json_at(v, f"{path}/{k}", values)
            if bad:
                return bad
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            bad = _not_json_at(v, f"{path}/{i}", values)
            if bad:
                return bad
    elif values and isinstance(obj, (bytes, bytearray, memoryview)):
        return f"{path or '/'}: bytes are not a JSON value"
    return None


def check_schema(schema: str, msg: Any) -> None:
    """``MessageError`` unless ``msg`` (finite, or checked elsewhere) is valid for ``schema``;
    ``PackError`` if it holds a value msgpack cannot carry."""
    v, open_maps = _checker(schema)
    if open_maps:  # _has_open_maps
        bad = _not_json_at(msg)
        if bad:
            raise MessageError(schema, bad)
    reason, foreign = _schema_error(v, msg)
    if reason is None:
        return
    if foreign:  # numpy's scalars travel as the plain numbers msgpack makes of them: judge those
        key = _not_json_at(msg, values=False)  # msgpack packs it; a decode refuses it or not
        if key:
            raise MessageError(schema, key)
        try:
            wire = msgpack.unpackb(msgpack.packb(msg, use_bin_type=True), raw=False)
        except (OverflowError, ValueError, TypeError) as exc:
            raise PackError(schema, f"{_unpackable_at(msg)}: cannot pack: {exc!r}") from None
        reason, _ = _schema_error(v, wire)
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


def encode(schema: str, msg: dict) -> bytes:
    """Validate and pack a message; ``MessageError`` (``PackError``) if it cannot be."""
    _check_map(schema, msg)
    check_schema(schema, msg)
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError) as exc:
        raise PackError(schema, f"{_unpackable_at(msg)}: cannot pack: {exc!r}") from None
    if _MAYBE_NON_FINITE.search(payload):  # the walk only when the bytes say it may be needed
        _check_finite(schema, msg)
    return payload


def unpack_map(schema: str, payload: bytes) -> dict:
    """Unpack a payload that must be a msgpack map; ``MessageError`` if it is not one."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError,
            TypeError) as exc:
        raise MessageError(schema, f"not msgpack: {str(exc) or type(exc).__name__}") from None
    _check_map(schema, msg)
    return msg


def decode(schema: str, payload: bytes) -> dict:
    """Unpack and validate a message; ``MessageError`` if it is not one."""
    msg = unpack_map(schema, payload)
    if _MAYBE_NON_FINITE.search(payload):
        _check_finite(schema, msg)
    check_schema(schema, msg)
    return msg
