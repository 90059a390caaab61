"""A receiver whose position output sticks (frozen_after_m): its repeated fixes are refused once
their own speed and course say the vessel moved that far, the CR falls as in an outage, and the
live fixes after it are fused. Never refused: a vessel at rest or moored (Doppler noise, a speed
glitch), a slow one with coarse positions, fixes without speed and course (the filter's own
speed would feed on the refusals: a review's case ran 3 km off at rest)."""

from __future__ import annotations

import math

import pytest
from fusion_msgs import GEO, compass, gps, imu
from test_fusion_nmea_log import read

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv.geo import GeoReference


def _run(eng: FusionEngine, t1: float, *, speed: float = 2.0, frozen=(30.0, 60.0),
         doppler: bool = True, resolution_m: float = 0.0, accel_bias: float = 0.0,
         sog=None) -> list:
    """Heading east at ``speed`` m/s; IMU 50 Hz (reading ``accel_bias`` forward), compass 10 Hz,
    GPS 1 Hz whose position repeats the last fix before ``frozen`` inside it (speed and course
    stay live). ``resolution_m``: positions rounded down to a multiple of it (a coarse
    receiver). ``sog(t)``: the fixes' reported speed instead of ``speed``."""
    out, last = [], None
    for k in range(round(t1 * 50) + 1):
        t = k / 50
        if k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        out += eng.handle(IMU, imu(t, accel_bias))
        if k % 50 == 0:
            east = speed * t
            if resolution_m:
                east = resolution_m * (east // resolution_m)
            vel = {"speed_mps": speed if sog is None else sog(t), "course_deg": 90.0} \
                if doppler else {}
            fix = gps(t, east, 0.0, **vel)
            if frozen[0] <= t < frozen[1] and last is not None:
                fix = {**fix, "lat_deg": last["lat_deg"], "lon_deg": last["lon_deg"]}
            else:
                last = fix
            out += eng.handle(GPS, fix)
    return out


def _at(out: list, topic, t0: float, t1: float) -> list[dict]:
    return [m for tp, m in out if tp is topic and t0 * 1e9 <= m["stamp_ns"] < t1 * 1e9]


def test_a_frozen_position_is_refused_and_the_cr_falls_as_in_an_outage() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    out = _run(eng, 90.0)
    # 30 repeats of the 29 s fix; at 2 m/s those at 30 s and 31 s (2, 4 m of motion) pass
    assert eng.rejected["gps: frozen"] == 28
    crs = _at(out, CR, 33.0, 60.0)
    assert crs and {m["mode"] for m in crs} == {"outage"} and crs[-1]["cr_pct"] == 20.0
    last = _at(out, FUSED, 59.0, 60.0)[-1]
    assert abs(last["east_m"] - 2.0 * last["stamp_ns"] / 1e9) < 10.0  # dead reckoned along
    after = _at(out, CR, 70.0, 91.0)
    assert all(m["mode"] == "update" for m in after) and after[-1]["cr_pct"] > 80.0
    assert eng.rejected["gps: frozen"] == 28  # the live fixes after it are not refused


def test_fixes_without_speed_and_course_are_never_refused() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _run(eng, 90.0, doppler=False)
    assert eng.rejected["gps: frozen"] == 0


@pytest.mark.parametrize("accel_bias", [0.0, 0.05])
def test_at_rest_without_speed_nothing_is_refused_and_nothing_runs_away(accel_bias) -> None:
    # a review's case: the filter's speed stood in for the fix's; with an IMU bias it was never
    # 0, the refusals left it uncorrected, and the estimate ran 8.7 km off in 600 s
    eng = FusionEngine(FusionSettings(), GEO)
    out = _run(eng, 300.0, speed=0.0, frozen=(0.0, 0.0), doppler=False, accel_bias=accel_bias)
    assert eng.rejected["gps: frozen"] == 0
    assert abs(_at(out, FUSED, 299.0, 301.0)[-1]["east_m"]) < 5.0  # the bias's lag, no more


@pytest.mark.parametrize("sog", [lambda t: 0.1, lambda t: 0.4 * abs(math.sin(t / 7)),
                                 lambda t: 99.0 if t == 50 else 0.0])
def test_a_moored_boat_is_not_refused(sog) -> None:
    # Doppler noise, surging at the mooring, a speed glitch (above max_speed_mps: not used)
    eng = FusionEngine(FusionSettings(), GEO)
    _run(eng, 300.0, speed=0.0, frozen=(0.0, 0.0), sog=sog)
    assert eng.rejected["gps: frozen"] == 0


def test_a_vessel_at_rest_repeating_its_position_is_not_refused() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    out = _run(eng, 60.0, speed=0.0, frozen=(0.0, 0.0), resolution_m=1.0)
    assert eng.rejected["gps: frozen"] == 0
    assert all(m["mode"] == "update" for m in _at(out, CR, 5.0, 61.0))


def test_a_coarse_receiver_on_a_slow_vessel_is_not_refused() -> None:
    # 0.5 m/s with positions on a 2 m grid: each repeats up to 4 times, 1.5 m of motion
    eng = FusionEngine(FusionSettings(), GEO)
    _run(eng, 60.0, speed=0.5, frozen=(0.0, 0.0), resolution_m=2.0)
    assert eng.rejected["gps: frozen"] == 0


def test_off_at_zero_and_configurable() -> None:
    eng = FusionEngine(FusionSettings(frozen_after_m=0.0), GEO)
    _run(eng, 70.0)
    assert eng.rejected["gps: frozen"] == 0
    eng = FusionEngine(FusionSettings(frozen_after_m=20.0), GEO)
    _run(eng, 70.0)
    assert eng.rejected["gps: frozen"] == 21  # from 20 m of motion (39 s) to the end (59 s)


def test_real_receivers_logs_have_no_frozen_fix(shared) -> None:
    # gps.log repeats its position 164 times in 1,201 fixes, gofree-merrimac.log 66 in 142,
    # skytraq-PX1172RH_DS.log 8 in 9: a vessel at rest or slow, none of them a stuck receiver
    repeats = 0
    for name in ("bundg_zeus_9.log", "gofree-merrimac.log", "gps.log", "rst39.log",
                 "skytraq-PX1172RH_DS.log"):
        msgs = read(shared / "data/nmea" / name)
        fixes = [m for t, m in msgs if t is GPS]
        repeats += sum((a["lat_deg"], a["lon_deg"]) == (b["lat_deg"], b["lon_deg"])
                       for a, b in zip(fixes, fixes[1:], strict=False))
        eng = FusionEngine(FusionSettings(), GeoReference(500, 500, 4.0, fixes[0]["lat_deg"],
                                                          fixes[0]["lon_deg"]))
        for topic, msg in msgs:
            eng.handle(topic, msg)
        assert eng.rejected["gps: frozen"] == 0, name
    assert repeats == 238
