"""The recorder's decode: msgpack payload -> validated message and its JSON, in one pass.

Accepts exactly what ``usv.codec.decode`` accepts (tested side by side), but checks for
non-finite numbers with the C JSON encoder (``allow_nan=False``) it needs anyway for the file,
instead of a Python walk over the message: at 20,000+ messages/s that walk was a third of the
monitor's cost per message.
"""

from __future__ import annotations

import json
from typing import Any

from usv.codec import MessageError, check_schema, unpack_map

_ENCODE = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode


def to_json(msg: dict[str, Any]) -> bytes:
    """Compact JSON; ValueError on NaN or infinity."""
    return _ENCODE(msg).encode()


def decode_to_json(schema: str, payload: bytes) -> tuple[dict[str, Any], bytes]:
    """(message, its JSON) or ``MessageError``."""
    msg = unpack_map(schema, payload)
    check_schema(schema, msg)
    try:
        return msg, to_json(msg)
    except ValueError:
        raise MessageError(schema, "non-finite number") from None
    except TypeError as exc:  # e.g. bytes from a msgpack bin field: not JSON
        raise MessageError(schema, f"not JSON-representable: {exc}") from None
