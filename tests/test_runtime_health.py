"""A service whose status callback returns what the health schema refuses still beats: degraded,
with the reason in place of its details, rather than silent (which reads as a lost service)."""

from __future__ import annotations

from schemas.registry import HEALTH
from tests.conftest import wait_until
from usv.bus import Bus
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings, open_session


def test_refused_details_are_published_as_degraded_with_the_reason(router) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    seen: list[dict] = []
    Bus(session, "").subscribe(HEALTH, lambda _t, m: seen.append(m))
    rt = ServiceRuntime("odd", ZenohSettings(connect=[router]), health_period_s=0.1,
                        handle_signals=False)
    try:
        with rt:
            rt.details = lambda: {"counts": {3: 1}}  # an int key: no decoder takes it back
            rt.ready()
            assert wait_until(lambda: any(m["service"] == "odd" for m in seen), 10)
            rt.details = lambda: {"counts": {"3": 1}}
            assert wait_until(lambda: seen and seen[-1]["state"] == "running", 10)
    finally:
        session.close()
    odd = next(m for m in seen if m["service"] == "odd")
    assert odd["state"] == "degraded"
    assert "/details/counts: map key 3 is not a string" in odd["details"]["health_error"]
    assert seen[-1]["details"] == {"counts": {"3": 1}}
