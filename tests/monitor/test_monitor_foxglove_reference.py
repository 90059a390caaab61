"""Our Foxglove JSON schemas (foxglove_schemas.py, hand-written) against an independent source:
Foxglove's own protobuf definitions of the same messages (PyPI ``foxglove-schemas-protobuf``, a
test-only dependency). Field names, types, repetition, nested messages and enum values must
agree, in both directions; and what the converters produce parses as Foxglove's messages."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf import json_format
from google.protobuf.descriptor import Descriptor, FieldDescriptor

from schemas.registry import load_schema
from services.monitor import foxglove_convert as fx
from services.monitor.foxglove_schemas import SCHEMAS

REFERENCE = {"foxglove.LocationFix": LocationFix, "foxglove.GeoJSON": GeoJSON,
             "foxglove.Grid": Grid, "foxglove.Log": Log}
F = FieldDescriptor
NUMBER = {F.TYPE_DOUBLE, F.TYPE_FLOAT}
INTEGER = {F.TYPE_INT32, F.TYPE_INT64, F.TYPE_SINT32, F.TYPE_SINT64, F.TYPE_SFIXED32,
           F.TYPE_SFIXED64}
UNSIGNED = {F.TYPE_UINT32, F.TYPE_UINT64, F.TYPE_FIXED32, F.TYPE_FIXED64}


def _repeated(f: FieldDescriptor) -> bool:
    if hasattr(f, "is_repeated"):  # protobuf >= 6; .label is gone in 7
        return bool(f.is_repeated)
    return f.label == F.LABEL_REPEATED


def _enum_values(ours: dict[str, Any]) -> dict[str, int]:
    return {o["title"]: o["const"] for o in ours["oneOf"]}


def _compare(ours: dict[str, Any], ref: Descriptor, where: str) -> list[str]:
    """Differences between one of our object schemas and a protobuf message descriptor."""
    errs = []
    props = ours.get("properties", {})
    fields = {f.name: f for f in ref.fields}
    for name in sorted(set(fields) - set(props)):
        errs.append(f"{where}.{name}: in Foxglove's definition, not in ours")
    for name in sorted(set(props) - set(fields)):
        errs.append(f"{where}.{name}: in ours, not in Foxglove's definition")
    for name in sorted(set(props) & set(fields)):
        f, p, at = fields[name], props[name], f"{where}.{name}"
        if _repeated(f):
            if p.get("type") != "array":
                errs.append(f"{at}: repeated in Foxglove's, {p.get('type')} in ours")
                continue
            p = p["items"]
        if f.type == F.TYPE_MESSAGE and f.message_type.full_name == "google.protobuf.Timestamp":
            # Foxglove's JSON encoding of a time: {sec, nsec}
            if set(p.get("properties", {})) != {"sec", "nsec"}:
                errs.append(f"{at}: a time must be {{sec, nsec}}")
        elif f.type == F.TYPE_MESSAGE:
            if p.get("type") != "object":
                errs.append(f"{at}: message {f.message_type.full_name}, ours {p.get('type')}")
            else:
                errs += _compare(p, f.message_type, at)
        elif f.type == F.TYPE_ENUM:
            want = {v.name: v.number for v in f.enum_type.values}
            if "oneOf" not in p or _enum_values(p) != want:
                errs.append(f"{at}: enum {want}, ours {p}")
        else:
            t = p.get("type")
            ok = ((f.type in NUMBER and t == "number")
                  or (f.type in INTEGER and t == "integer")
                  or (f.type in UNSIGNED and t == "integer" and p.get("minimum") == 0)
                  or (f.type == F.TYPE_STRING and t == "string")
                  or (f.type == F.TYPE_BYTES and t == "string"
                      and p.get("contentEncoding") == "base64")
                  or (f.type == F.TYPE_BOOL and t == "boolean"))
            if not ok:
                errs.append(f"{at}: protobuf type {f.type}, ours {p}")
    return errs


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_schema_matches_foxglove_definition(name: str) -> None:
    ref = REFERENCE[name].DESCRIPTOR
    assert ref.full_name == name == SCHEMAS[name]["title"]
    assert _compare(SCHEMAS[name], ref, name) == []


def test_the_comparison_sees_a_wrong_field() -> None:
    bad = copy.deepcopy(SCHEMAS["foxglove.Log"])
    bad["properties"]["line"] = {"type": "number"}
    bad["properties"]["msg"] = bad["properties"].pop("message")
    errs = _compare(bad, Log.DESCRIPTOR, "Log")
    assert len(errs) == 3, errs


def _as_protobuf_json(out: dict[str, Any]) -> dict[str, Any]:
    """Foxglove's JSON encoding -> protobuf's JSON mapping (time as RFC 3339, enums as ints are
    accepted as they are, bytes base64 in both)."""
    out = json.loads(json.dumps(out))
    t = out.pop("timestamp", None)
    if t is not None:
        out["timestamp"] = f"{t['sec']}.{t['nsec']:09d}s"
    return out


def _parse(name: str, out: dict[str, Any]) -> Any:
    msg = REFERENCE[name]()
    stamp = out.get("timestamp")
    body = _as_protobuf_json(out)
    body.pop("timestamp", None)
    json_format.ParseDict(body, msg)  # unknown field or wrong type: ParseError
    if stamp is not None:
        msg.timestamp.seconds, msg.timestamp.nanos = stamp["sec"], stamp["nsec"]
    return msg


def example(name: str) -> dict:
    return copy.deepcopy(load_schema(name)["examples"][0])


def test_converter_outputs_parse_as_foxglove_messages() -> None:
    fused = example("nav_fused")
    fused["heading_deg"] = 90.0
    fix = _parse("foxglove.LocationFix", fx.location_from_fused(fused))
    assert fix.latitude == fused["lat_deg"] and fix.longitude == fused["lon_deg"]
    assert fix.position_covariance_type == LocationFix.PositionCovarianceType.KNOWN
    assert fix.heading == pytest.approx(1.5707963267948966)
    assert fix.velocity.x == fused["vel_east_mps"] and fix.velocity.y == fused["vel_north_mps"]
    assert fix.timestamp.seconds * 10**9 + fix.timestamp.nanos == fused["stamp_ns"]
    gps = _parse("foxglove.LocationFix", fx.location_from_gps(example("gps_fix")))
    assert gps.position_covariance_type == LocationFix.PositionCovarianceType.DIAGONAL_KNOWN
    _parse("foxglove.LocationFix", fx.location_from_truth(example("sim_truth")))
    for gj in (fx.geojson_from_path(example("plan_path")), fx.geojson_vessel(fused)):
        json.loads(_parse("foxglove.GeoJSON", gj).geojson)
    grid = _parse("foxglove.Grid", fx.grid_from_map(example("constrained_map")))
    m = example("constrained_map")
    assert grid.column_count == m["width"] and len(grid.data) == m["width"] * m["height"]
    assert grid.fields[0].type == grid.fields[0].UINT8
    alert = example("monitor_alert")
    alert["level"] = "warning"
    log = _parse("foxglove.Log", fx.log_from_alert(alert))
    assert log.level == Log.Level.WARNING and alert["reason"] in log.message
