"""The recorder's fast decode accepts exactly what the codec accepts, and writes the same JSON."""

from __future__ import annotations

import copy
import json

import msgpack
import pytest

from schemas.registry import PUBLISHED, load_schema
from services.monitor.fastpath import decode_to_json
from usv.codec import MessageError, decode


def variants(schema: str) -> list[bytes]:
    ex = load_schema(schema)["examples"][0]
    out = [msgpack.packb(ex), msgpack.packb([ex]), b"\xc1", b"", msgpack.packb(ex) + b"\x00",
           msgpack.packb({**ex, "stamp_ns": -1}), msgpack.packb({**ex, "extra_field": 1})]
    for k, v in ex.items():
        if isinstance(v, float):
            for bad in (float("nan"), float("inf"), "text"):
                out.append(msgpack.packb({**ex, k: bad}))
        if isinstance(v, list) and v and isinstance(v[0], float):
            m = copy.deepcopy(ex)
            m[k][0] = float("-inf")
            out.append(msgpack.packb(m))
    m = dict(ex)
    m.pop("source")
    out.append(msgpack.packb(m))
    return out


@pytest.mark.parametrize("schema", sorted({t.schema for t in PUBLISHED}))
def test_same_verdict_as_the_codec(schema: str) -> None:
    for payload in variants(schema):
        try:
            want = decode(schema, payload)
        except MessageError:
            want = None
        try:
            got, data = decode_to_json(schema, payload)
        except MessageError:
            got = data = None
        assert (want is None) == (got is None), payload
        if want is not None:
            assert got == want and json.loads(data) == want
