"""A fix's satellite count and HDOP: an invalid one is published as null and counted, by the
NMEA and the gpsd decoders alike (nmea_decode.sats_or_none, hdop_or_none); the fix is kept."""

from __future__ import annotations

import datetime as dt
import json

import pytest

from schemas.registry import GPS
from services.sensors.drivers.gpsd_decode import GpsdDecoder
from services.sensors.drivers.nmea_decode import NmeaDecoder
from usv.codec import encode


def _nmea(body: str) -> str:
    x = 0
    for ch in body[1:]:
        x ^= ord(ch)
    return f"{body}*{x:02X}"


@pytest.mark.parametrize("sats, hdop, want", [
    ("08", "0.9", (8, 0.9)), ("", "", (None, None)),
    ("-1", "0.9", (None, 0.9)), ("x", "0.9", (None, 0.9)), ("7.5", "0.9", (None, 0.9)),
    ("99999999999999999999", "-1.0", (None, None)), ("08", "nan", (8, None))])
def test_nmea_gga_with_a_bad_satellite_count_keeps_its_fix(sats, hdop, want) -> None:
    # were: "-1" lost the fix to the schema (num_sats >= 0), "x" to "nmea: corrupt GGA", a
    # 20-digit count to msgpack; a bad HDOP was null but not counted
    rejected: list[str] = []
    d = NmeaDecoder(reject=lambda what, _why: rejected.append(what),
                    fallback_date=dt.date(2024, 5, 1), date_wait_s=0.0)
    out = d.feed(_nmea(f"$GPGGA,120000.00,5000.0,N,00400.0,W,1,{sats},{hdop},5.0,M,,M,,"), 0.0)
    out += d.flush()
    [(topic, fix)] = out
    encode(GPS.schema, fix)  # the service's path: schema and msgpack
    assert (fix["num_sats"], fix["hdop"]) == want
    bad = [w for w in ("nmea: bad satellites", "nmea: bad hdop") if w in rejected]
    assert rejected == bad and len(bad) == (want[0] is None and sats != "") + (
        want[1] is None and hdop != "")


@pytest.mark.parametrize("sky, want, counted", [
    ({"uSat": -1, "hdop": 0.9}, (None, 0.9), ["gpsd: bad satellites"]),
    ({"uSat": "x", "hdop": -2.0}, (None, None), ["gpsd: bad hdop", "gpsd: bad satellites"]),
    ({"uSat": 9, "hdop": "x"}, (9, None), ["gpsd: bad hdop"]),
    ({"satellites": [{"used": True}, {"used": False}]}, (1, None), [])])
def test_gpsd_sky_with_a_bad_satellite_count_is_null_and_counted(sky, want, counted) -> None:
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    d.feed(json.dumps({"class": "SKY", **sky}), 0.0)
    [(_, fix)] = d.feed(json.dumps({"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01Z",
                                    "lat": 50.0, "lon": -4.0}), 0.1)
    encode(GPS.schema, fix)
    assert (fix["num_sats"], fix["hdop"]) == want and rejected == counted
