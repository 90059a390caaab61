"""Sensors that go quiet and come back, fixes refused before the update, late messages around a
silence: the CR keeps saying what the data are worth, the prediction does not integrate a
silence, and once-only rejections are counted once (docs/fusion.md, *Bad input*)."""

from __future__ import annotations

import pytest
from fusion_msgs import GEO, NS, compass, gps, imu

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings


def _run(eng: FusionEngine, t0: float, t1: float, *, imu_on: bool = True,
         compass_until: float = 1e9, gps_until: float = 1e9, fwd: float = 0.0,
         east_mps: float = 2.0) -> list:
    """IMU 50 Hz, compass 10 Hz, GPS 1 Hz of a vessel going east at east_mps, [t0, t1)."""
    out = []
    for k in range(round(t0 * 50), round(t1 * 50)):
        t = k / 50
        if k % 5 == 0 and t <= compass_until:
            out += eng.handle(COMPASS, compass(t, 90.0))
        if imu_on:
            out += eng.handle(IMU, imu(t, fwd))
        if k % 50 == 0 and t <= gps_until:
            out += eng.handle(GPS, gps(t, east_mps * t, 0.0, speed_mps=east_mps,
                                       course_deg=90.0))
    return out


def test_a_late_fix_after_a_compass_silence_does_not_count_it_again() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _run(eng, 0, 10.12, compass_until=8.0, gps_until=9.5)
    assert eng.rejected["compass: silent"] == 1
    eng.handle(GPS, gps(10.01, 20.02, 0.0, speed_mps=2.0, course_deg=90.0))  # 0.11 s late
    assert eng.events["replays"] == 1
    assert eng.rejected["compass: silent"] == 1


def test_a_compass_silence_only_a_late_fix_reveals_is_counted() -> None:
    # headings every 0.5 s with a gap 2.9-5.5 s; only the fix at 5 s (arriving after the
    # heading at 5.5) sees it: in order it is counted once, so it must be on arrival too
    fixes = [(float(k), GPS, gps(k, 2.0 * k, 0.0, speed_mps=2.0, course_deg=90.0))
             for k in range(11)]
    headings = [(t, COMPASS, compass(t, 90.0)) for t in
                (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 2.9, 5.5, 6.0, 6.5, 7.0, 7.5, 8.0, 8.5, 9.0)]
    stream = sorted(fixes + headings, key=lambda e: e[0])
    late = [e for e in stream if e[0] != 5.0]
    late.insert(late.index(headings[7]) + 1, fixes[5])
    counts = []
    for order in (stream, late):
        eng = FusionEngine(FusionSettings(), GEO)
        for _, topic, m in order:
            eng.handle(topic, m)
        counts.append((eng.rejected["compass: silent"], eng.events["replays"]))
    assert counts == [(1, 0), (1, 1)]


def test_a_late_fix_after_the_imu_stopped_does_not_count_it_again() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _run(eng, 0, 10.02, gps_until=10.0)  # the IMU's last sample and the last fix at 10.0
    _run(eng, 10.02, 10.72, imu_on=False)  # the compass notices at 10.6: imu: stopped
    assert eng.rejected["imu: stopped"] == 1
    eng.handle(GPS, gps(10.55, 21.1, 0.0, speed_mps=2.0, course_deg=90.0))  # late, noticing too
    assert eng.events["replays"] == 1
    assert eng.rejected["imu: stopped"] == 1


def test_a_late_message_just_after_a_gap_does_not_count_the_gap_again() -> None:
    eng = FusionEngine(FusionSettings(max_lead_s=0), GEO)
    for k in range(11):
        eng.handle(GPS, gps(k, 2.0 * k, 0.0))
        eng.handle(COMPASS, compass(k + 0.5, 90.0))
    eng.handle(COMPASS, compass(45.0, 90.0))  # 34.5 s without any message: a gap
    assert eng.rejected["time: gap"] == 1
    eng.handle(GPS, gps(44.9, 89.8, 0.0))  # late, replayed from before the gap
    assert eng.events["replays"] == 1
    assert eng.rejected["time: gap"] == 1 and eng.events["gap_reinit"] == 1


def test_the_first_imu_sample_after_a_silence_is_not_integrated_over_it() -> None:
    # every sensor quiet for 5 s (below reinit_gap_s), then the IMU alone, reading 0.3 m/s²
    # forward (east): that acceleration is not what the vessel did during the silence
    eng = FusionEngine(FusionSettings(max_lead_s=0), GEO)
    _run(eng, 0, 10.02)
    v0 = float(eng.kf.x[2, 0])
    eng.handle(IMU, imu(15.0, fwd=0.3))
    assert abs(float(eng.kf.x[2, 0]) - v0) < 1e-9  # constant velocity across the silence
    assert eng.rejected["imu: stopped"] == 1  # no other sensor was there to notice it
    eng.handle(IMU, imu(15.02, fwd=0.3))  # from here on, its acceleration counts
    assert float(eng.kf.x[2, 0]) - v0 == pytest.approx(0.3 * 0.02, rel=1e-6)


def test_while_waiting_to_restart_after_a_gap_the_cr_is_the_worst() -> None:
    s = FusionSettings(max_lead_s=0)
    eng = FusionEngine(s, GEO)
    _run(eng, 0, 30.0)
    out = _run(eng, 61.0, 71.0, gps_until=0)  # a 31 s gap, then IMU and compass, no fix
    crs = [m for t, m in out if t is CR]
    assert eng.rejected["time: gap"] == 1
    assert not [m for t, m in out if t is FUSED]  # no estimate until a fix restarts it
    assert [m["cr_pct"] for m in crs] == [s.cr_worst_pct] * len(crs)
    assert {m["mode"] for m in crs} == {"outage"} and len(crs) == 10  # outage_cr_period_s 1
    assert crs[0]["stamp_ns"] == 61 * NS and crs[0]["gps_age_s"] > 31
    out = eng.handle(GPS, gps(71.0, 142.0, 0.0, speed_mps=2.0, course_deg=90.0))
    assert [t for t, _ in out] == [FUSED] and eng.events["reinits"] == 1
    _run(eng, 71.02, 73.0)
    assert "imu: stopped" not in eng.rejected  # the IMU never stopped: only the filter waited


def test_refused_fixes_while_waiting_to_restart_give_the_worst_cr() -> None:
    s = FusionSettings(max_lead_s=0)
    eng = FusionEngine(s, GEO)
    for k in range(30):
        eng.handle(GPS, gps(k, 2.0 * k, 0.0, speed_mps=2.0, course_deg=90.0))
    out = []
    for k in range(70, 80):  # a 41 s gap, then fixes it refuses: a GPS-only boat
        out += eng.handle(GPS, gps(k, 2.0 * k, 0.0, fix_quality=6))
    assert eng.rejected["time: gap"] == 1
    assert [(t, m["cr_pct"], m["mode"]) for t, m in out] == [(CR, s.cr_worst_pct, "outage")] * 10


def test_refused_fixes_on_a_gps_only_boat_let_the_cr_fall() -> None:
    # no IMU, no compass: only the fixes bring the filter forward; fixes it refuses must still
    # do that, or the CR of the last fused fix would stand for as long as they are refused
    eng = FusionEngine(FusionSettings(), GEO)
    for k in range(30):
        eng.handle(GPS, gps(k, 2.0 * k, 0.0, speed_mps=2.0, course_deg=90.0))
    out = []
    for k in range(30, 60):
        out += eng.handle(GPS, gps(k, 2.0 * k, 0.0, fix_quality=6))
    crs = [m for t, m in out if t is CR]
    assert eng.rejected["gps: dead reckoning"] == 30
    assert crs and {m["mode"] for m in crs} == {"outage"}
    assert crs[-1]["cr_pct"] < crs[0]["cr_pct"] and crs[-1]["gps_age_s"] >= 29
    assert [m for t, m in out if t is FUSED][-1]["stamp_ns"] == 59 * NS
