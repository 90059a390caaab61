"""Which keys the monitor records (include / exclude) and which registry topic a key is."""

from __future__ import annotations

from schemas.registry import HEALTH, IMU
from services.monitor.service import KeyFilter, all_keys_pattern, topic_for_key


def test_key_filter_and_topic_lookup() -> None:
    f = KeyFilter([], ["usv/sensors/imu", "foxglove/**"])
    assert f("usv/sensors/gps") and f("usv/health/fusion")
    assert not f("usv/sensors/imu") and not f("/foxglove/map")
    g = KeyFilter(["usv/nav/**", "usv/health/*"], ["usv/health/monitor"])
    assert g("usv/nav/fused") and g("usv/health/fusion")
    assert not g("usv/health/monitor") and not g("usv/sensors/gps")
    assert topic_for_key("usv/sensors/imu") is IMU
    assert topic_for_key("usv/health/planner") is HEALTH
    assert topic_for_key("usv/nothing/here") is None


def test_one_pattern_covers_every_published_key() -> None:
    import zenoh

    from schemas.registry import PUBLISHED

    pat = zenoh.KeyExpr(all_keys_pattern())
    assert all(pat.includes(zenoh.KeyExpr(t.pattern)) for t in PUBLISHED)
    assert all_keys_pattern() == "usv/**"
