"""Engine rules: outage CR decay and recovery, the gate, each bad-input rule (counted, no crash)."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from fusion_msgs import GEO, NS, compass, gps, imu

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv.codec import MessageError, decode
from usv.geo import wrap360


def _straight(eng: FusionEngine, t0: float, t1: float, *, gps_on=lambda t: True, imu_on=True,
              compass_on=True, offset=(0.0, 0.0), accel_bias=0.0, course=True,
              north=lambda t: 0.0, acc: float | None = 2.5) -> list:
    """Vessel heading 90° (east) at 2 m/s; IMU 50 Hz (reading ``accel_bias`` forward), compass
    10 Hz, GPS 1 Hz (with speed and course unless ``course`` is false; ``north``(t) added to
    the fix's north, ``acc`` its accuracy)."""
    out = []
    for k in range(round(t0 * 50), round(t1 * 50) + 1):
        t = k / 50
        if compass_on and k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        if imu_on:
            out += eng.handle(IMU, imu(t, accel_bias))
        if k % 50 == 0 and gps_on(t):
            vel = {"speed_mps": 2.0, "course_deg": 90.0} if course else {}
            out += eng.handle(GPS, gps(t, 2.0 * t + offset[0], offset[1] + north(t), acc,
                                       **vel))
    return out


def _crs(out: list) -> list[dict]:
    return [m for topic, m in out if topic is CR]


def test_outage_lowers_cr_and_fixes_restore_it() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    before = _crs(_straight(eng, 0, 30))
    during = _crs(_straight(eng, 30.02, 70, gps_on=lambda t: False))
    after = _crs(_straight(eng, 70.02, 90))
    assert all(m["mode"] == "update" for m in before)
    assert {m["mode"] for m in during} == {"outage"}
    seq = [m["cr_pct"] for m in during]
    assert all(b <= a for a, b in zip(seq, seq[1:], strict=False))  # never rises in an outage
    assert seq[-1] < seq[0] and seq[-1] == 20.0
    assert min(m["cr_pct"] for m in before[5:]) > seq[-1]
    assert [m["mode"] for m in after if m["mode"] != "outage"][0] == "update"
    assert after[-1]["mode"] == "update" and after[-1]["cr_pct"] > 80.0
    assert during[-1]["gps_age_s"] == pytest.approx(39.5, abs=0.6)
    assert len(during[-1]["components"]) == 1


def test_gated_fix_is_counted_and_lowers_cr_then_reset() -> None:
    eng = FusionEngine(FusionSettings(gate_sigma=5.0, gate_reset_after=3), GEO)
    good = _crs(_straight(eng, 0, 20))
    jumped = _crs(_straight(eng, 20.02, 30, offset=(60.0, 0.0)))
    assert jumped[0]["mode"] == "rejected" and jumped[0]["cr_pct"] < min(
        m["cr_pct"] for m in good[3:])
    assert eng.rejected["gps: gated"] == 2 and eng.events["gate_resets"] == 1
    # after the reset the filter follows the new position
    assert eng.kf.x[0, 0] == pytest.approx(2.0 * 30 + 60.0, abs=3.0)
    fused = [m for t, m in _straight(eng, 30.02, 31, offset=(60.0, 0.0))
             if t is FUSED][-1]
    assert fused["fixes_rejected"] == 2


def test_no_imu_runs_constant_velocity_with_compass() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    out = _straight(eng, 0, 20, imu_on=False)
    fused = [m for t, m in out if t is FUSED]
    assert len(fused) > 150  # 10 Hz from compass-driven predictions
    assert fused[-1]["heading_deg"] == pytest.approx(90.0)
    assert fused[-1]["vel_east_mps"] == pytest.approx(2.0, abs=0.2)
    assert eng.details()["mode"] == "cv"


def test_imu_that_stops_switches_to_cv_counted() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 10)
    assert eng.details()["mode"] == "imu"
    _straight(eng, 10.02, 15, imu_on=False)
    assert eng.details()["mode"] == "cv" and eng.rejected["imu: stopped"] == 1


def test_silent_compass_uses_course_then_counts() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 10)
    _straight(eng, 10.02, 20, compass_on=False)  # moving at 2 m/s: course stands in
    assert eng.rejected["imu: no heading"] == 0
    fused = [m for t, m in _straight(eng, 20.02, 21, compass_on=False) if t is FUSED]
    assert fused[-1]["heading_deg"] == pytest.approx(90.0, abs=3.0)
    # at rest and no compass: IMU cannot be rotated -> constant velocity, counted per sample
    eng2 = FusionEngine(FusionSettings(), GEO)
    eng2.handle(GPS, gps(0.0, 0.0, 0.0))
    for k in range(1, 11):
        eng2.handle(IMU, imu(k / 50, fwd=0.5))
    assert eng2.rejected["imu: no heading"] == 10
    assert eng2.kf.x[2, 0] == 0.0  # the unrotatable acceleration was not integrated


def test_late_beyond_window_rejected_and_clock_reset_restarts() -> None:
    eng = FusionEngine(FusionSettings(reorder_window_s=0.5, resync_after=5), GEO)
    _straight(eng, 0, 10)
    assert eng.handle(IMU, imu(8.0)) == []
    assert eng.rejected["imu: late"] == 1
    assert eng.handle(GPS, gps(5.0, 10.0, 0.0)) == []
    assert eng.rejected["gps: late"] == 1
    # the sensors' clock restarts at 0: after resync_after old messages the engine follows
    for k in range(5):
        eng.handle(COMPASS, compass(k / 10, 90.0))
    assert eng.events["time_reset"] == 1
    out = eng.handle(GPS, gps(1.0, 0.0, 0.0))
    assert out and out[0][1]["stamp_ns"] == 1 * NS


@pytest.mark.parametrize(("field", "value", "reason"), [
    ("accuracy_m", 500.0, "gps: accuracy"), ("fix_quality", 6, "gps: dead reckoning")])
def test_bad_fixes_counted(field: str, value, reason: str) -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 3)
    out = eng.handle(GPS, gps(3.5, 7.0, 0.0, **{field: value}))
    assert eng.rejected[reason] == 1
    # not fused: no CR of its own; the filter is brought to its stamp (the fused state, if due)
    assert [t for t, _ in out] in ([], [FUSED])
    assert eng.kf.initialized and eng.st.t_kf == int(3.5 * NS)


def test_duplicate_fix_and_impossible_imu_counted() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 3)
    assert eng.handle(GPS, gps(3.0, 6.0, 0.0)) == []
    assert eng.rejected["gps: duplicate"] == 1
    assert eng.handle(IMU, imu(3.1, fwd=200.0)) == []
    assert eng.rejected["imu: impossible"] == 1


def test_long_gap_restarts_from_next_fix() -> None:
    eng = FusionEngine(FusionSettings(reinit_gap_s=30), GEO)
    _straight(eng, 0, 5)
    out = eng.handle(GPS, gps(100.0, 500.0, 500.0))
    assert eng.events["gap_reinit"] == 1 and eng.events["reinits"] == 1
    assert out[0][1]["east_m"] == pytest.approx(500.0) and len(out) == 1


def test_magnetic_heading_corrected_by_variation() -> None:
    eng = FusionEngine(FusionSettings(magnetic_variation_deg=2.0), GEO)
    eng.handle(COMPASS, compass(0.0, 358.0, "magnetic", variation=3.0))
    assert eng.st.heading_deg == pytest.approx(1.0)
    eng.handle(COMPASS, compass(0.1, 10.0, "magnetic"))
    assert eng.st.heading_deg == pytest.approx(12.0)


def test_nan_and_impossible_values_never_reach_the_engine() -> None:
    """Left to the codec's schema validation (usv.codec): NaN, latitude > 90, negative accuracy."""
    base = gps(1.0, 0.0, 0.0)
    for patch in ({"lat_deg": math.nan}, {"lat_deg": 91.0}, {"accuracy_m": -1.0},
                  {"accuracy_m": 0.0}):
        with pytest.raises(MessageError):
            decode("gps_fix", msgpack.packb({**base, **patch}))


def test_a_fix_far_from_an_enu_chart_is_refused_not_fused() -> None:
    """enu_wgs84 drops "up": a fix on the far side of the Earth came out on the chart, here on
    the boat's own track, and was fused (elsewhere on the chart, gate_reset_after of them reset
    the filter there). usv.geo's FarFromChart refuses it, counted, with its reason."""
    import pymap3d

    from tests.conftest import far_side_alias
    from usv.codec import validate
    from usv.geo import GeoReference

    geo = GeoReference(500, 500, 4.0, 50.1, -4.5, "enu_wgs84")
    reasons: list[tuple[str, str]] = []
    eng = FusionEngine(FusionSettings(gate_reset_after=3), geo,
                       on_reject=lambda what, why: reasons.append((what, why)))

    def fix(t_s: float, lat: float, lon: float) -> dict:
        return validate("gps_fix", {
            "stamp_ns": round(t_s * NS), "source": "test.gps", "lat_deg": lat, "lon_deg": lon,
            "alt_m": None, "fix_quality": 1, "num_sats": 9, "hdop": 1.0, "accuracy_m": 2.5,
            "speed_mps": 2.0, "course_deg": 90.0})

    far = far_side_alias(geo, 0.0, 0.0)
    eng.handle(GPS, fix(0.0, *far))
    assert not eng.kf.initialized and eng.fixes_rejected == 1  # no start there
    for k in range(1, 11):
        eng.handle(GPS, fix(float(k), *geo.en_to_latlon(2.0 * k, 0.0)))
    used = eng.st.fixes_used
    x = eng.kf.x.copy()
    for k in range(11, 16):  # five fixes on the track's continuation, as up-dropped east/north
        lat, lon = far_side_alias(geo, 2.0 * k, 0.0)
        e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, 50.1, -4.5, 0.0)
        assert (float(e), float(n)) == pytest.approx((2.0 * k, 0.0), abs=1e-6)  # as it was
        out = eng.handle(GPS, fix(float(k), lat, lon))
        # brought to its stamp (dead-reckoned), not fused: no CR of a fix
        assert [m["mode"] for t, m in out if t is CR] in ([], ["outage"]), out
    lat, lon = _geodesic_end(50.1, -4.5, 5_000_000.0, 30.0)  # 5000 km away: refused too
    eng.handle(GPS, fix(16.0, lat, lon))
    assert eng.rejected["gps: far from chart"] == 7 and eng.fixes_rejected == 7
    assert eng.st.fixes_used == used and eng.events["gate_resets"] == 0
    assert eng.kf.x[0, 0] == pytest.approx(x[0, 0] + 2.0 * 6, abs=1.0)  # dead-reckoned on
    what, why = reasons[-2]
    assert what == "gps: far from chart" and "on the far side of the Earth" in why
    assert "is about 5,0" in reasons[-1][1] or "is about 4,9" in reasons[-1][1]
    eng.handle(GPS, fix(17.0, *geo.en_to_latlon(34.0, 0.0)))  # back on the chart: fused
    assert eng.st.fixes_used == used + 1


def _geodesic_end(lat0: float, lon0: float, dist_m: float, az_deg: float) -> tuple[float, float]:
    from pymap3d.vincenty import vreckon

    lat, lon = vreckon(lat0, lon0, dist_m, az_deg)
    return float(lat), (float(lon) + 180.0) % 360.0 - 180.0


def test_heading_wraps_into_schema_range() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    eng.handle(COMPASS, compass(0.0, 1.0, "magnetic", variation=-1.0 - 1e-15))
    assert 0.0 <= eng.st.heading_deg < 360.0
    assert wrap360(-1e-17) == 0.0 and wrap360(-90.0) == 270.0


def test_sensor_clock_ahead_is_rejected_as_future_and_the_others_keep_being_fused() -> None:
    """A compass running 5 s ahead from t = 30 s must not make the IMU and GPS late."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 30)
    used = eng.st.fixes_used
    for k in range(round(30.02 * 50), round(60 * 50) + 1):
        t = k / 50
        if k % 5 == 0:
            eng.handle(COMPASS, compass(t + 5.0, 90.0))
        eng.handle(IMU, imu(t))
        if k % 50 == 0:
            eng.handle(GPS, gps(t, 2.0 * t, 0.0, speed_mps=2.0, course_deg=90.0))
    assert eng.rejected["compass: future"] == 300
    assert eng.rejected["imu: late"] == 0 and eng.rejected["gps: late"] == 0
    assert eng.st.fixes_used == used + 30
    assert eng.time_ns == 60 * NS and eng.events["time_reset"] == 0
    assert eng.kf.x[0, 0] == pytest.approx(120.0, abs=3.0)
    # IMU and compass stop: other topics going silent is no evidence, GPS alone is fused
    out = []
    for k in range(61, 81):
        out += eng.handle(GPS, gps(float(k), 2.0 * k, 0.0))
    assert eng.st.fixes_used == used + 50
    assert [m["mode"] for topic, m in out if topic is CR] == ["update"] * 20
    assert eng.rejected["gps: future"] == 0


def test_after_a_pause_of_every_sensor_the_ones_that_return_are_fused() -> None:
    """IMU, compass and GPS for 30 s, all quiet for 10 s, then compass and GPS only: the IMU's
    last message is no evidence against them for ever; at most max_lead_s of their own time is
    refused while fusion waits for the others."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 30)
    eng.handle(IMU, imu(30.02))  # the last word before the pause is the IMU's, which never returns
    out = []
    for k in range(400, 1001):  # 40.0 .. 100.0 s, compass 10 Hz, GPS 1 Hz
        t = k / 10
        out += eng.handle(COMPASS, compass(t, 90.0))
        if k % 10 == 0:
            out += eng.handle(GPS, gps(t, 2.0 * t, 0.0))
    refused = eng.rejected["compass: future"] + eng.rejected["gps: future"]
    assert 0 < refused <= 2 * 10 + 2  # at most max_lead_s (2 s) of each
    assert eng.time_ns == 100 * NS
    assert sum(topic is FUSED for topic, _ in out) > 500
    assert eng.kf.x[0, 0] == pytest.approx(200.0, abs=5.0)


def test_an_nmea_boat_keeps_its_headings_after_a_link_gap() -> None:
    """Compass 10 Hz and GPS 1 Hz (no IMU), a 10 s gap, then headings only (no fix): they are
    fused after at most max_lead_s, and the outage CR reports the missing fixes."""
    eng = FusionEngine(FusionSettings(), GEO)
    for k in range(0, 301):
        t = k / 10
        eng.handle(COMPASS, compass(t, 90.0))
        if k % 10 == 0:
            eng.handle(GPS, gps(t, 2.0 * t, 0.0, speed_mps=2.0, course_deg=90.0))
    out = []
    for k in range(400, 701):
        out += eng.handle(COMPASS, compass(k / 10, 90.0))
    assert 0 < eng.rejected["compass: future"] <= 20
    assert eng.time_ns == 70 * NS
    assert any(topic is CR and m["mode"] == "outage" for topic, m in out)


# sigma_a small enough for dead reckoning to drift past the gate, sure of itself (the default
# until the eleventh session; with 0.45 the returning fixes are let in without a reset)
SURE_OF_DRIFT = 0.3


def _moored(eng: FusionEngine, t0: float, t1: float) -> list:
    """A moored boat at the datum: IMU 50 Hz and compass 10 Hz at rest, GPS 1 Hz, speed 0."""
    out = []
    for k in range(round(t0 * 50), round(t1 * 50) + 1):
        t = k / 50
        if k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        out += eng.handle(IMU, imu(t))
        if k % 50 == 0:
            out += eng.handle(GPS, gps(t, 0.0, 0.0, speed_mps=0.0, course_deg=0.0))
    return out


@pytest.mark.parametrize("speed", [50.0, 25.0])
def test_wrong_first_speed_does_not_keep_the_filter_resetting(speed: float) -> None:
    """First fix says 50 m/s (above max_speed_mps: ignored, counted) or 25 m/s (plausible, so
    taken): a reset that follows another with no fix accepted in between re-initialises the
    velocity from the fix, and the filter recovers."""
    eng = FusionEngine(FusionSettings(), GEO)
    eng.handle(GPS, gps(0.0, 0.0, 0.0, speed_mps=speed, course_deg=90.0))
    assert eng.rejected["gps: speed"] == (1 if speed > 30 else 0)
    crs = _crs(_moored(eng, 0.02, 120))
    assert abs(eng.kf.x[2, 0]) < 0.5 and abs(eng.kf.x[3, 0]) < 0.5
    assert eng.events["gate_resets"] <= 2
    assert eng.events["velocity_resets"] == (0 if speed > 30 else 1)
    assert crs[-1]["mode"] == "update" and crs[-1]["cr_pct"] > 80.0


def test_the_reset_after_an_outage_keeps_the_velocity_when_the_fix_speed_is_a_glitch() -> None:
    eng = FusionEngine(FusionSettings(accel_noise_mps2=SURE_OF_DRIFT), GEO)
    _straight(eng, 0, 30)
    _straight(eng, 30.02, 90, gps_on=lambda t: False, accel_bias=0.05)
    for k in range(91, 97):  # back, but each fix says 50 m/s (above max_speed_mps)
        eng.handle(GPS, gps(k, 2.0 * k, 0.0, speed_mps=50.0, course_deg=90.0))
    assert eng.events["gate_resets"] == 1 and eng.events["velocity_resets"] == 0
    assert eng.kf.x[2, 0] > 3.0  # dead reckoning's, not the glitch's 0


@pytest.mark.parametrize(("rule", "course"), [(True, True), (False, True), (True, False)])
def test_the_reset_after_an_outage_restarts_the_velocity_from_the_fix(rule, course) -> None:
    """60 s without GPS while the IMU reads 0.05 m/s^2 too much forward: dead reckoning ends
    ~90 m ahead at 5 m/s, its velocity claimed to 0.36 m/s. The returning fixes are gated, then
    the filter is reset on one; with the rule (and a course in the fix) its velocity is the fix's
    2 m/s and the next fixes agree at once; kept, the 5 m/s drifts the estimate off again (on the
    simulated vessel, past the gate: a second reset, and its CR hold, on a healthy estimate)."""
    eng = FusionEngine(FusionSettings(reset_velocity_after_outage=rule,
                                      accel_noise_mps2=SURE_OF_DRIFT), GEO)
    _straight(eng, 0, 30, course=course)
    _straight(eng, 30.02, 90, gps_on=lambda t: False, accel_bias=0.05, course=course)
    assert eng.kf.x[2, 0] > 4.5 and eng.kf.P[2, 2] ** 0.5 < 0.5  # drifted, and sure of it
    crs = _crs(_straight(eng, 90.02, 100, course=course))
    assert eng.events["gate_resets"] == 1
    after = [c["mahalanobis"] for c in crs if c["stamp_ns"] > 95 * NS and c["mode"] == "update"]
    if rule and course:
        assert eng.events["velocity_resets"] == 1 and abs(eng.kf.x[2, 0] - 2.0) < 0.3
        assert max(after) < 0.5  # 96-100 s
    else:
        assert eng.events["velocity_resets"] == 0 and eng.kf.x[2, 0] > 3.0
        assert max(after) > 1.5


def test_a_single_gate_reset_keeps_the_velocity() -> None:
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 23, offset=(60.0, 0.0))
    assert eng.events["gate_resets"] == 1 and eng.events["velocity_resets"] == 0
    assert eng.kf.x[2, 0] == pytest.approx(2.0, abs=0.3)


def test_fixes_rejected_never_goes_down_after_a_replay() -> None:
    """A fix older than the window is counted outside the checkpoints: the next in-window replay
    restores a checkpoint taken before it and must not lose it."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 10)
    assert eng.handle(GPS, gps(5.0, 10.0, 0.0)) == []
    out = eng.handle(IMU, imu(9.95))  # inside the window: rewinds, replays
    assert eng.events["replays"] == 1
    assert [m for topic, m in out if topic is FUSED][-1]["fixes_rejected"] == 1
    assert eng.details()["fixes_rejected"] == 1


def test_silent_compass_counted_once_and_heading_source_shown() -> None:
    """No IMU, moving at 2 m/s: the compass stops, the course stands in; counted once, replays
    included; at rest there is no heading at all."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 10, imu_on=False)
    assert eng.details()["heading_source"] == "compass"
    _straight(eng, 10.02, 20, imu_on=False, compass_on=False)
    assert eng.rejected["compass: silent"] == 1
    assert eng.details()["heading_source"] == "course"
    eng.handle(GPS, gps(19.5, 39.0, 0.0))  # late, inside the window: replayed quietly
    assert eng.events["replays"] == 1 and eng.rejected["compass: silent"] == 1
    _straight(eng, 20.02, 25, imu_on=False)  # back, then silent again: counted again
    _straight(eng, 25.02, 30, imu_on=False, compass_on=False)
    assert eng.rejected["compass: silent"] == 2
    rest = FusionEngine(FusionSettings(), GEO)
    rest.handle(COMPASS, compass(0.0, 90.0))
    for k in range(10):
        rest.handle(GPS, gps(float(k), 0.0, 0.0))
    assert rest.rejected["compass: silent"] == 1 and rest.details()["heading_source"] == "none"


@pytest.mark.parametrize(("name", "value"), [
    ("magnetic_variation_deg", math.nan), ("magnetic_variation_deg", 200.0),
    ("gate_sigma", math.nan), ("gate_sigma", math.inf), ("max_accel_mps2", math.nan),
    ("max_accel_mps2", 0.0), ("min_course_speed_mps", math.nan), ("min_course_speed_mps", -1.0),
    ("resync_after", 0), ("gate_reset_after", 0), ("max_lead_s", math.inf),
    # infinite windows and holds overflowed in every fix's handling (an engine error per fix)
    ("cr_window_s", math.inf), ("cr_reset_hold_s", math.inf), ("cr_return_window_s", math.inf),
    ("cr_window_s", -1.0), ("cr_weights", [math.inf, 1.0, 1.0]),
    ("cr_weights", [math.nan, 1.0, 1.0])])
def test_settings_out_of_range_refused(name: str, value) -> None:
    with pytest.raises(ValueError, match=name):
        FusionSettings(**{name: value})


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy reports the overflow
def test_a_predict_that_overflows_is_never_published_and_restarts() -> None:
    """A velocity variance near the float limit: the next predict overflows P; nothing from that
    state is published, it is counted, and the next fix restarts the filter."""
    eng = FusionEngine(FusionSettings(init_vel_std_mps=1e154), GEO)
    eng.handle(GPS, gps(0.0, 0.0, 0.0))
    assert eng.handle(IMU, imu(2.0)) == []  # a fused message was due
    assert eng.rejected["filter: non-finite state"] == 1
    assert eng.handle(IMU, imu(2.1)) == []  # waiting for a fix, quietly
    assert eng.rejected["filter: non-finite state"] == 1
    out = eng.handle(GPS, gps(3.0, 1.0, 0.0))
    assert eng.events["reinits"] == 1 and out[0][1]["east_m"] == pytest.approx(1.0)
    assert np.isfinite(eng.kf.P).all()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy reports the overflow
def test_a_fix_after_an_overflowing_predict_restarts_the_filter_on_it() -> None:
    eng = FusionEngine(FusionSettings(init_vel_std_mps=1e154), GEO)
    eng.handle(GPS, gps(0.0, 0.0, 0.0))
    out = eng.handle(GPS, gps(2.0, 1.0, 0.0))  # no IMU: the predict to the fix overflows
    assert eng.rejected["filter: non-finite state"] == 1 and eng.events["reinits"] == 1
    assert out[0][1]["east_m"] == pytest.approx(1.0) and np.isfinite(eng.kf.P).all()


def test_cr_messages_carry_what_checks_each_delta() -> None:
    """update and rejected CR messages: from μp, μm, μf and σp, σm alone a reader recomputes
    ΔS(1..3) and their scales (METHOD eq. 7); every message validates against its schema."""
    from usv.codec import validate
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    crs = _crs(_straight(eng, 0, 20)) + _crs(_straight(eng, 20.02, 25, offset=(60.0, 0.0)))
    crs += _crs(_straight(eng, 25.02, 35, gps_on=lambda t: False))
    assert {m["mode"] for m in crs} == {"update", "rejected", "outage"}
    for m in crs:
        validate("confidence_rate", m)
        if m["mode"] == "outage":
            assert "predicted_m" not in m
            continue
        p, z, f = (np.array(m[k]) for k in ("predicted_m", "measured_m", "fused_m"))
        sp, sm = m["sigma_p_m"], m["sigma_m_m"]
        deltas = [np.hypot(*(p - z)), np.hypot(*(p - f)), np.hypot(*(z - f))]
        assert [c["delta_m"] for c in m["components"]] == pytest.approx(deltas, abs=1e-9)
        assert [c["scale_m"] for c in m["components"]] == pytest.approx(
            [math.hypot(sp, sm), sp, sm], abs=1e-9)
        if m["mode"] == "rejected":
            assert m["mahalanobis"] > 5.0
        elif m["mahalanobis"] > 5.0:  # the gate reset: re-anchored on the fix
            assert (f == z).all()
