"""Message builders for the fusion tests (valid per schema; the codec checks them)."""

from __future__ import annotations

from usv.codec import validate
from usv.geo import GeoReference

GEO = GeoReference(500, 500, 4.0, 50.1, -4.5)
NS = 1_000_000_000


def gps(t_s: float, east: float, north: float, acc: float | None = 2.5, **kw) -> dict:
    lat, lon = GEO.en_to_latlon(east, north)
    msg = {"stamp_ns": round(t_s * NS), "source": "test.gps", "lat_deg": lat, "lon_deg": lon,
           "alt_m": None, "fix_quality": 1, "num_sats": 9, "hdop": 1.0, "accuracy_m": acc,
           "speed_mps": None, "course_deg": None, **kw}
    return validate("gps_fix", msg)


def imu(t_s: float, fwd: float = 0.0, stbd: float = 0.0) -> dict:
    return validate("imu_sample", {"stamp_ns": round(t_s * NS), "source": "test.imu",
                                   "accel_mps2": [fwd, stbd, 9.81], "gyro_radps": [0, 0, 0]})


def compass(t_s: float, heading: float, reference: str = "true",
            variation: float | None = None) -> dict:
    return validate("compass_heading", {"stamp_ns": round(t_s * NS), "source": "test.compass",
                                        "heading_deg": heading % 360.0, "reference": reference,
                                        "variation_deg": variation, "accuracy_deg": 1.0})


