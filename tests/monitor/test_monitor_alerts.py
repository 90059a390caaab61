"""The alert rules on scripted sequences of CR, risk grades, stamps, liveliness and health."""

from __future__ import annotations

import pytest

from services.monitor.alerts import AlertConfig, AlertRules
from usv.codec import validate

S = 1_000_000_000


def rules(**kw) -> AlertRules:
    return AlertRules(AlertConfig(**kw), start_wall_s=0.0)


def test_risk_grade_up_and_down_each_change_once() -> None:
    r = rules()
    script = [0, 0, 1, 1, 2, 3, 3, 2, 1, 0, 0]
    got = []
    for i, ra in enumerate(script):
        for a in r.on_risk(i * S, ra):
            got.append((a.values["ra_from"], a.values["ra_to"], a.level, a.stamp_ns))
    assert got == [(0, 1, "warning", 2 * S), (1, 2, "warning", 4 * S), (2, 3, "error", 5 * S),
                   (3, 2, "info", 7 * S), (2, 1, "info", 8 * S), (1, 0, "info", 9 * S)]


def test_first_grade_above_zero_alerts() -> None:
    r = rules()
    [a] = r.on_risk(0, 2)
    assert (a.values["ra_from"], a.values["ra_to"]) == (0, 2)


def test_cr_below_a_then_back_with_hysteresis() -> None:
    r = rules(cr_tolerant_pct=75.0, cr_hysteresis_pct=2.0, cr_clear_s=0.0)
    script = [90, 80, 74.9, 60, 76, 74, 76.9, 77.0, 90, 70]
    got = []
    for i, cr in enumerate(script):
        got += [(i, a.level, a.values["cr_pct"]) for a in r.on_cr(i * S, cr)]
    # below A at 74.9; 76 and 76.9 are inside the hysteresis band; cleared at 77; low again at 70
    assert got == [(2, "warning", 74.9), (7, "info", 77.0), (9, "warning", 70)]


def test_a_cr_dipping_at_every_other_fix_is_one_episode() -> None:
    """Multipath near land: CR below A at every other 1 Hz fix for a minute, then good. One
    warning; cleared after 10 s of sensor time at A + 2 or above, summing the episode up."""
    r = rules(cr_tolerant_pct=75.0, cr_hysteresis_pct=2.0, cr_clear_s=10.0)
    script = [60.0 if i % 2 else 95.0 for i in range(60)] + [76.0] + [95.0] * 15
    got = []
    for i, cr in enumerate(script):
        got += [(i, a) for a in r.on_cr(i * S, cr)]
    assert [(i, a.level) for i, a in got] == [(1, "warning"), (71, "info")]  # 61 + 10 s
    assert got[1][1].values["below_a_count"] == 30 and got[1][1].values["min_cr_pct"] == 60.0
    assert "30 readings below it" in got[1][1].reason
    assert r.on_cr(80 * S, 70.0)[0].level == "warning"  # a new episode warns again


def test_a_is_configurable() -> None:
    r = rules(cr_tolerant_pct=50.0)
    assert r.on_cr(0, 60) == []
    [a] = r.on_cr(S, 49)
    assert a.values["a_pct"] == 50.0 and a.kind == "low_cr"


def test_a_cr_of_exactly_a_is_not_below_it() -> None:
    r = rules(cr_tolerant_pct=50.0, cr_clear_s=0.0)
    assert r.on_cr(0, 50.0) == []  # no episode starts at A
    r.on_cr(S, 49.0)
    assert r.on_cr(2 * S, 50.0) == []  # nor is A a reading below it within one
    [back] = r.on_cr(3 * S, 60.0)
    assert back.level == "info" and back.values["below_a_count"] == 1


def test_stale_fused_in_sensor_time_not_wall_time() -> None:
    r = rules(stale_fused_s=2.0, stale_plan_s=1000.0)
    out = []
    # sensor time advances 0.1 s per step; fused stops after 1 s of sensor time
    for i in range(40):
        t = i * S // 10
        out += r.on_sensor(t, wall_s=0.0)  # wall time does not move: only sensor time counts
        if t <= S:
            out += r.on_fused(t)
    stale = [a for a in out if a.kind == "stale"]
    assert len(stale) == 1 and stale[0].level == "warning"
    assert stale[0].values["stream"] == "fused"
    assert stale[0].stamp_ns == 31 * S // 10  # first sensor time more than 2 s after 1 s
    back = r.on_fused(4 * S)
    assert [(a.kind, a.level) for a in back] == [("stale", "info")]


def test_a_lagging_stream_is_not_back_until_it_catches_up() -> None:
    r = rules(stale_fused_s=2.0, stale_plan_s=1000.0)
    r.on_fused(0)
    assert [a.kind for a in r.on_sensor(3 * S, wall_s=0.0)] == ["stale"]
    assert r.on_fused(int(1.5 * S)) == []  # still 1.5 s behind: more than half the limit
    assert [(a.kind, a.level) for a in r.on_fused(int(2.5 * S))] == [("stale", "info")]


def test_plan_never_seen_is_stale_from_first_sensor_stamp() -> None:
    r = rules(stale_plan_s=5.0, stale_fused_s=1000.0)
    out = []
    for i in range(100, 107):
        out += r.on_sensor(i * S, wall_s=0.0)
    [a] = out
    assert a.values == {"stream": "plan", "age_s": 6.0, "limit_s": 5.0, "never_seen": True}


def test_silence_watchdog_on_wall_clock() -> None:
    r = rules(silence_s=5.0)
    r.on_sensor(10 * S, wall_s=1.0)
    assert r.tick(5.9) == []
    [a] = r.tick(6.5)
    assert (a.kind, a.level, a.stamp_ns) == ("stale", "error", 10 * S)
    assert r.tick(20.0) == []  # once, not every tick
    [back] = r.on_sensor(11 * S, wall_s=21.0)
    assert (back.kind, back.level) == ("stale", "info")


def test_startup_has_its_own_silence_limit() -> None:
    # a vessel in lockstep is quiet until the planner is up: not an error at 5 s
    r = rules(silence_s=5.0, startup_silence_s=30.0)
    assert r.tick(29.0) == []
    [a] = r.tick(31.0)
    assert (a.reason, a.values["limit_s"]) == ("no sensor data since start 31.0 s of wall time",
                                               30.0)
    r.on_sensor(0, wall_s=32.0)
    assert r.tick(36.0) == []
    [b] = r.tick(37.5)  # after the first message, the normal limit
    assert b.values["limit_s"] == 5.0


def test_service_lost_and_back() -> None:
    r = rules()
    assert r.on_liveliness("fusion", True) == []
    [lost] = r.on_liveliness("fusion", False)
    assert (lost.kind, lost.level, lost.values) == ("service_lost", "error",
                                                    {"service": "fusion", "clean": False})
    assert lost.stamp_ns == 0  # before any sensor time: 0, which the report shows as "none"
    assert r.on_liveliness("fusion", False) == []
    [back] = r.on_liveliness("fusion", True)
    assert back.kind == "service_back"


def test_clean_shutdown_is_info_not_error() -> None:
    r = rules()
    r.on_liveliness("planner", True)
    r.on_health("planner", {}, 0.0, "running")
    r.on_health("planner", {}, 1.0, "stopping")  # the runtime's last heartbeat
    [a] = r.on_liveliness("planner", False)
    assert (a.kind, a.level, a.values["clean"]) == ("service_lost", "info", True)


def test_rejections_rising_rate_limited() -> None:
    r = rules(rejection_alert_interval_s=10.0, silence_s=1e9, startup_silence_s=1e9)
    w = 1000.0  # wall time well after the start (near 0, w - last and w + last look alike)
    old = {"compass: nan": 4}  # rejected before the baseline, never again: in no by_reason
    assert r.on_health("fusion", {"gps_fix: malformed": 3, **old}, wall_s=w) == []  # baseline
    assert r.on_health("fusion", {"gps_fix: malformed": 3, **old}, wall_s=w + 1.0) == []
    [a] = r.on_health("fusion", {"gps_fix: malformed": 5, **old}, wall_s=w + 2.0)
    assert a.values == {"service": "fusion", "new": 2, "total": 9,
                        "by_reason": {"gps_fix: malformed": 2}}
    # more within the interval: held back, then reported by tick with the accumulated count
    assert r.on_health("fusion", {"gps_fix: malformed": 6, "imu: late": 1, **old},
                       wall_s=w + 3.0) == []
    assert r.tick(w + 5.0) == [] and r.tick(w + 11.9) == []
    [b] = r.tick(w + 12.0)  # the interval after the last alert
    assert b.values["new"] == 2 and b.values["by_reason"] == {"gps_fix: malformed": 1,
                                                              "imu: late": 1}
    # a restart (counters fall) is a new baseline, not an alert
    assert r.on_health("fusion", {}, wall_s=w + 30.0) == []


def test_every_alert_is_a_valid_message() -> None:
    r = rules(stale_fused_s=0.5, silence_s=1.0)
    alerts = (r.on_risk(0, 3) + r.on_cr(0, 10.0) + r.on_sensor(0, 0.0) + r.on_sensor(S, 0.0)
              + r.tick(2.0) + r.on_liveliness("x", False)
              + r.on_health("x", {"a": 1}, 0.0) + r.on_health("x", {"a": 2}, 0.0))
    assert {a.kind for a in alerts} == {"risk_grade_change", "low_cr", "stale", "service_lost",
                                        "rejections"}
    for a in alerts:
        validate("monitor_alert", a.to_msg("monitor"))


def test_sensor_time_rebases_after_a_clock_reset() -> None:
    # a review's NMEA feed: one GPS cycle an hour ahead, then the receiver's right time again;
    # sensor time stayed an hour ahead and "no fused state for 3600 s" never cleared
    r = rules(stale_fused_s=5.0, stale_plan_s=1e6, resync_after=50)
    out: list = []
    for i in range(50):
        t = i * S // 10
        out += r.on_sensor(t, wall_s=0.0) + r.on_fused(t)
    out += r.on_sensor(3600 * S, wall_s=0.0)  # the odd one
    assert [(a.kind, a.level) for a in out] == [("stale", "warning")]
    out = []
    for i in range(50, 150):
        t = i * S // 10
        out += r.on_sensor(t, wall_s=0.0) + r.on_fused(t)
    assert [(a.kind, a.level, a.values["stream"]) for a in out] == [
        ("stale", "info", "sensors"), ("stale", "info", "fused")]
    assert out[0].values["back_s"] == pytest.approx(3600 - 9.9) and r.now_ns == 149 * S // 10
    validate("monitor_alert", out[0].to_msg("monitor"))
    out = [a for i in range(150, 250) for a in r.on_sensor(i * S // 10, wall_s=0.0)]
    assert [(a.kind, a.values["stream"]) for a in out] == [("stale", "fused")]  # stale again


def test_one_lagging_sensor_does_not_rebase_sensor_time() -> None:
    r = rules(stale_fused_s=5.0, stale_plan_s=1e6, resync_after=50)
    out: list = []
    for i in range(1000):  # a compass 10 s behind at 10 Hz, beside a 1 Hz GPS on time
        t = i * S // 10
        out += r.on_sensor(t - 10 * S, wall_s=0.0) + r.on_fused(t)
        if i % 10 == 0:
            out += r.on_sensor(t, wall_s=0.0)
    assert out == [] and r.now_ns == 990 * S // 10


def test_messages_a_little_behind_do_not_rebase_sensor_time() -> None:
    # "more than stale_fused_s behind" (a clock reset), not any message behind: a sensor 1 s
    # behind the others, for more than resync_after messages in a row, is only late
    r = rules(stale_fused_s=5.0, stale_plan_s=1e6, resync_after=50)
    r.on_sensor(100 * S, wall_s=0.0)
    out = [a for i in range(200) for a in r.on_sensor(99 * S + i, wall_s=0.0)]
    assert out == [] and r.now_ns == 100 * S


def test_resync_after_0_never_rebases() -> None:
    r = rules(stale_fused_s=5.0, stale_plan_s=1e6, resync_after=0)  # settings.py: "0: never"
    r.on_sensor(3600 * S, wall_s=0.0)
    out = [a for i in range(200) for a in r.on_sensor(i * S // 10, wall_s=0.0)]
    assert out == [] and r.now_ns == 3600 * S


def test_a_fused_or_plan_stamp_far_ahead_does_not_blind_the_stale_rule() -> None:
    # one fused and one path stamped 10 years ahead of sensor time (a bad clock), then both
    # streams stop: each is stale once its limit of sensor time has passed without it (the
    # future stamp made its age negative for 10 years: never stale); the far stamp counts as
    # seen at the next sensor time, 1.1 s
    r = rules(stale_fused_s=2.0, stale_plan_s=3.0)
    ahead = 10 * 365 * 86400 * S
    out = []
    for i in range(60):
        t = i * S // 10
        out += r.on_sensor(t, wall_s=0.0)
        if i <= 10:
            out += r.on_fused(t + ahead if i == 10 else t)
            out += r.on_plan(t + ahead if i == 10 else t)
    stale = [(a.values["stream"], a.stamp_ns) for a in out if a.level == "warning"]
    assert stale == [("fused", 32 * S // 10), ("plan", 42 * S // 10)]


def test_low_cr_clears_after_a_clock_reset() -> None:
    # low at 1000 s of sensor time, good again from 1001 s; then the clock restarts at 0 (a
    # simulation restarted, a receiver's clock reset) with CR good: cleared after cr_clear_s of
    # the new clock, not once it passes 1031 s (17 minutes later)
    r = rules(cr_clear_s=30.0)
    out = r.on_cr(1000 * S, 50.0) + r.on_cr(1001 * S, 90.0)
    for t in range(100):
        out += r.on_cr(t * S, 90.0)
    assert [(a.level, a.stamp_ns) for a in out] == [("warning", 1000 * S), ("info", 30 * S)]
