"""Every message's golden example round-trips and validates; bad payloads get a typed error."""

from __future__ import annotations

import copy
import enum
import math

import msgpack
import pytest

from schemas.registry import PUBLISHED, TOPICS, load_schema, schema_names
from usv import codec
from usv.codec import MessageError, PackError, decode, encode

NAMES = schema_names()


def test_every_topic_has_a_schema_and_every_schema_a_topic() -> None:
    used = {t.schema for t in TOPICS.values()}
    assert used == set(NAMES)
    assert all(t.key.startswith("usv/") for t in TOPICS.values())
    assert len({t.key for t in PUBLISHED}) == len(PUBLISHED)


@pytest.mark.parametrize("name", NAMES)
def test_golden_example_round_trips(name: str) -> None:
    schema = load_schema(name)
    (example,) = schema["examples"]
    assert decode(name, encode(name, example)) == example


def _fields(schema: dict, path: str):
    """Every property of ``schema``, nested objects, array items and definitions included."""
    for field, spec in schema.get("properties", {}).items():
        yield f"{path}.{field}", spec
        yield from _fields(spec, f"{path}.{field}")
        if isinstance(spec.get("items"), dict):
            yield from _fields(spec["items"], f"{path}.{field}[]")
    for name, spec in schema.get("definitions", {}).items():
        yield from _fields(spec, f"{path}#{name}")


@pytest.mark.parametrize("name", NAMES)
def test_every_field_states_its_unit_or_meaning(name: str) -> None:
    schema = load_schema(name)
    for field, spec in _fields(schema, name):
        assert spec.get("description") or "$ref" in spec, f"{field} has no description"
    for ref in (s for _, s in _fields(schema, name) if "$ref" in s):
        target = schema["definitions"][ref["$ref"].rsplit("/", 1)[-1]]
        assert target.get("description"), f"{name}: {ref['$ref']} has no description"
    assert schema["required"][:2] == ["stamp_ns", "source"]


def _example(name: str) -> dict:
    return copy.deepcopy(load_schema(name)["examples"][0])


BAD = [
    ("not msgpack", lambda: b"\xc1\xff\x00garbage"),
    ("not a map", lambda: msgpack.packb([1, 2, 3])),
    ("missing field", lambda: msgpack.packb({k: v for k, v in _example("gps_fix").items()
                                            if k != "lat_deg"})),
    ("wrong type", lambda: msgpack.packb({**_example("gps_fix"), "lat_deg": "fifty"})),
    ("out of range", lambda: msgpack.packb({**_example("gps_fix"), "lat_deg": 91.0})),
    ("NaN", lambda: msgpack.packb({**_example("gps_fix"), "lon_deg": math.nan})),
    ("inf nested", lambda: msgpack.packb({**_example("imu_sample"),
                                          "accel_mps2": [0.0, math.inf, 9.8]})),
    ("extra field", lambda: msgpack.packb({**_example("gps_fix"), "surprise": 1})),
    ("negative time", lambda: msgpack.packb({**_example("gps_fix"), "stamp_ns": -5})),
    ("float time", lambda: msgpack.packb({**_example("gps_fix"), "stamp_ns": 1.5})),
]


@pytest.mark.parametrize("label,payload", BAD, ids=[b[0] for b in BAD])
def test_bad_payload_raises_typed_error(label: str, payload) -> None:
    schema = "imu_sample" if "nested" in label else "gps_fix"
    with pytest.raises(MessageError) as err:
        decode(schema, payload())
    assert err.value.schema == schema and err.value.reason


def test_reasons_stay_readable() -> None:
    # a review's planner replies: 1e308 written out in 300 digits, a quoted value unbounded,
    # and "not msgpack: " with nothing after it
    req = {"stamp_ns": 0, "source": "t", "goal": {"cell": [180, 180]}}
    with pytest.raises(MessageError) as err:
        decode("plan_request", msgpack.packb({**req, "alpha": 1e308}))
    assert err.value.reason == "/alpha: 1e+308 is greater than the maximum of 1"
    with pytest.raises(MessageError) as err:
        decode("plan_request", msgpack.packb({**req, "goal": {"cell": ["x" * 100_000, 1]}}))
    assert len(err.value.reason) < 400 and err.value.reason.endswith("characters)")
    with pytest.raises(MessageError) as err:
        decode("plan_request", b"\xc1")
    assert err.value.reason == "not msgpack: FormatError"


def test_encode_refuses_invalid_messages() -> None:
    with pytest.raises(MessageError):
        encode("gps_fix", {**_example("gps_fix"), "accuracy_m": -1.0})


@pytest.mark.parametrize("name", NAMES)
def test_stamps_stop_at_int64(name: str) -> None:
    # past 2**64 msgpack cannot pack a stamp at all; int64 is what every consumer can hold
    msg = _example(name)
    msg["stamp_ns"] = 2**63 - 1
    assert decode(name, encode(name, msg)) == msg
    msg["stamp_ns"] = 2**64
    with pytest.raises(MessageError, match="stamp_ns"):
        encode(name, msg)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("single", [False, True], ids=["float64", "float32"])
def test_non_finite_is_refused_in_either_float_width_and_nullable_fields(value: float,
                                                                         single: bool) -> None:
    """The wire check reads msgpack's float tags; a producer may send 32-bit floats. alt_m may
    be null, and the validator alone would read NaN as null."""
    payload = msgpack.packb({**_example("gps_fix"), "alt_m": value}, use_single_float=single)
    with pytest.raises(MessageError, match="non-finite number at /alt_m"):
        decode("gps_fix", payload)
    with pytest.raises(MessageError, match="non-finite number at /alt_m"):
        encode("gps_fix", {**_example("gps_fix"), "alt_m": value})
    with pytest.raises(MessageError, match="non-finite number at /lat_deg"):  # not nullable
        encode("gps_fix", {**_example("gps_fix"), "lat_deg": value})


def test_bytes_that_look_like_a_non_finite_float_are_not_one() -> None:
    # 0xcb 0x7f 0xf8 opens NaN's float64 encoding; inside a 64-bit integer it is just digits
    msg = {**_example("gps_fix"), "stamp_ns": 0x00CB7FF800000000}
    assert b"\xcb\x7f\xf8" in msgpack.packb(msg)
    assert decode("gps_fix", encode("gps_fix", msg)) == msg


def test_numpy_numbers_are_judged_as_the_plain_numbers_they_travel_as() -> None:
    np = pytest.importorskip("numpy")
    msg = {**_example("gps_fix"), "lat_deg": np.float64(50.3)}
    assert decode("gps_fix", encode("gps_fix", msg))["lat_deg"] == 50.3
    with pytest.raises(MessageError, match="lat_deg"):
        encode("gps_fix", {**msg, "lat_deg": np.float64(91.0)})
    with pytest.raises(MessageError, match="non-finite"):
        encode("gps_fix", {**msg, "lat_deg": np.float64(math.nan)})


def test_values_json_or_msgpack_cannot_carry_are_named_in_the_error() -> None:
    np = pytest.importorskip("numpy")
    with pytest.raises(PackError, match="/lon_deg: cannot pack"):  # float32: no msgpack format
        encode("gps_fix", {**_example("gps_fix"), "lat_deg": np.float64(5.0),
                           "lon_deg": np.float32(5.0)})
    with pytest.raises(PackError, match="/stamp_ns: cannot pack"):
        encode("gps_fix", {**_example("gps_fix"), "stamp_ns": np.int64(5)})
    with pytest.raises(PackError, match="/details/n/1: cannot pack"):  # untyped, beyond 64 bits
        encode("service_health", {**_example("service_health"), "details": {"n": [1, 2**70]}})
    with pytest.raises(MessageError, match="/source: not a JSON value"):
        decode("gps_fix", msgpack.packb({**_example("gps_fix"), "source": b"gps"},
                                        use_bin_type=True))


@pytest.mark.parametrize("key", [3, 2.5, True, None, (1, 2), b"k"])
def test_a_key_that_is_not_a_string_is_refused_where_a_schema_leaves_keys_open(key) -> None:
    """The validator does not look inside an untyped map (health's details, an alert's values),
    so a non-string key there passed it and was packed as it is; every decode then refused the
    payload (a bytes key, which msgpack's decode takes, no JSON log could hold)."""
    msg = {**_example("service_health"), "details": {"ok": 1, "counts": {key: 1}}}
    with pytest.raises(MessageError, match=r"/details/counts: map key .* is not a string"):
        encode("service_health", msg)
    with pytest.raises(MessageError):
        decode("service_health", msgpack.packb(msg, use_bin_type=True))
    with pytest.raises(MessageError, match=r"^service_health: /details: map key"):  # top level
        encode("service_health", {**_example("service_health"), "details": {key: 1}})
    alert = _example("monitor_alert")
    with pytest.raises(MessageError, match=r"/values: map key .* is not a string"):
        encode("monitor_alert", {**alert, "values": {**alert.get("values", {}), key: 1}})
    # a typed map: the validator refuses it, and the error says the same
    with pytest.raises(MessageError, match=r"^gps_fix: /: map key .* is not a string"):
        encode("gps_fix", {**_example("gps_fix"), key: 1})


def test_string_subclass_keys_travel_as_the_strings_they_are() -> None:
    class Key(enum.StrEnum):
        A = "a"

    msg = {**_example("service_health"), "details": {Key.A: 1}}
    assert decode("service_health", encode("service_health", msg))["details"] == {"a": 1}


def test_exactly_the_schemas_with_untyped_contents_are_walked() -> None:
    """health's details and an alert's values are the only places the validator does not look;
    what counts as such a place, on schemas made for the purpose."""
    assert {n for n in schema_names() if codec._has_open_maps(n)} == {"monitor_alert",
                                                                       "service_health"}
    closed = {"type": "object", "additionalProperties": False,
              "properties": {"a": {"type": "number"}, "b": {"type": "array",
                                                           "items": {"type": "string"}}},
              "examples": [{"type": "object"}]}
    assert not codec._open_maps(closed, closed)
    for sub in ({}, True, {"description": "anything"}, {"type": ["object", "null"]},
                {"type": "array"}, {"type": "object", "additionalProperties": True}):
        schema = {**closed, "properties": {**closed["properties"], "c": sub}}
        assert codec._open_maps(schema, schema), sub
    ref = {**closed, "properties": {"r": {"$ref": "#/definitions/x"}},
           "definitions": {"x": {"type": "object"}}}
    assert codec._open_maps(ref, ref)


def test_bytes_in_an_untyped_map_are_refused_both_ways() -> None:
    """The validator does not look inside health's details: bytes there passed both ways, and the
    monitor's JSON log could not hold them."""
    msg = {**_example("service_health"), "details": {"blob": [b"abc"]}}
    with pytest.raises(MessageError, match="/details/blob/0: bytes are not a JSON value"):
        encode("service_health", msg)
    with pytest.raises(MessageError, match="/details/blob/0: bytes are not a JSON value"):
        decode("service_health", msgpack.packb(msg, use_bin_type=True))
