"""The fusion service as a process on a real router: sensor messages in over Zenoh, usv/nav/fused
and usv/nav/cr out; a late message shows up as a counted rejection in its health."""

from __future__ import annotations

import time

import pytest
from fusion_msgs import compass, gps, imu

from schemas.registry import COMPASS, CR, FUSED, GPS, HEALTH, IMU
from usv import procs
from usv.bus import Bus
from usv.procs import wait_until


@pytest.mark.parametrize("dispatch", ["gps_inline", "inbox", "callback"])
def test_service_fuses_messages_over_zenoh(router, client, tmp_path, dispatch) -> None:
    log = tmp_path / "fusion.log"
    bus = Bus(client)
    fused, crs, health = [], [], {}
    bus.subscribe(FUSED, lambda _t, m: fused.append(m))
    bus.subscribe(CR, lambda _t, m: crs.append(m))
    bus.subscribe(HEALTH, lambda _t, m: health.__setitem__(m["service"], m))
    pub = {t.name: bus.publisher(t) for t in (GPS, IMU, COMPASS)}
    p = procs.spawn_service("fusion", router, extra=["--dispatch", dispatch], log=log)
    try:
        assert wait_until(lambda: "fusion" in health, 20), log.read_text()
        time.sleep(0.3)  # let its subscriptions reach the router
        t = 0.0
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (len(crs) >= 3 and len(fused) >= 20):
            for k in range(50):  # one sensor second: IMU 50 Hz, compass 10 Hz, GPS 1 Hz
                ts = t + k / 50
                if k == 0:
                    pub["gps"].put(gps(ts, 2.0 * ts, 0.0))
                if k % 5 == 0:
                    pub["compass"].put(compass(ts, 90.0))
                pub["imu"].put(imu(ts))
            t += 1.0
            time.sleep(0.05)
        assert len(crs) >= 3 and len(fused) >= 20, log.read_text()
        # fixes exactly on the track the IMU and compass describe: high confidence
        assert crs[-1]["mode"] == "update" and crs[-1]["cr_pct"] >= 90
        assert len(crs[-1]["components"]) == 3
        last = fused[-1]
        assert last["fixes_used"] >= 3 and len(last["covariance"]) == 16
        assert abs(last["east_m"] - 2.0 * last["stamp_ns"] / 1e9) < 5.0
        # a message far older than what was processed: rejected, counted, published in health
        pub["imu"].put(imu(0.0))
        assert wait_until(lambda: health["fusion"]["rejected"].get("imu: late", 0) >= 1, 5)
        assert health["fusion"]["details"]["fixes_used"] >= 3
        lat = health["fusion"]["details"]["gps_latency"]  # its own arrival -> output times
        assert lat["n"] >= 3 and 0 < lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]
        assert wait_until(lambda: health["fusion"]["details"]["input_silent_s"] > 0.5, 5)
        h = health["fusion"]
        inlined, fixes = h["details"]["inline_handled"], h["received"]["gps_fix"]
        assert h["details"]["handler_errors"] == 0
        if dispatch == "inbox":
            assert inlined == 0
        elif dispatch == "gps_inline":  # only fixes (each put after a pause: the loop idle)
            assert 0 < inlined <= fixes
        else:
            assert inlined >= fixes
    finally:
        procs.stop(p)


def test_a_chart_that_cannot_be_read_is_one_line_and_exit_2(router, tmp_path) -> None:
    # it was a FileNotFoundError traceback (the sensors and the planner say "cannot start")
    log = tmp_path / "fusion.log"
    bad = tmp_path / "nothing.png"
    p = procs.spawn_service("fusion", router, extra=["--chart", str(bad)], log=log)
    try:
        assert p.wait(timeout=20) == 2, log.read_text()
    finally:
        procs.stop(p)
    text = log.read_text()
    assert "Traceback" not in text
    assert f"fusion: cannot start: chart {bad}: no chart image at {bad}" in text
