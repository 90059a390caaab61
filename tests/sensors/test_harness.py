"""The test harness's emit goes the service's way (validate + msgpack), so a message the
service could not publish is not collected as good."""

from __future__ import annotations

from driver_harness import Collected

from schemas.registry import COMPASS
from services.sensors.settings import SensorsSettings


def test_harness_emit_refuses_what_the_service_could_not_pack() -> None:
    col = Collected(SensorsSettings())
    good = {"stamp_ns": 1, "source": "t", "heading_deg": 10.0, "reference": "true"}
    assert col.ctx.emit(COMPASS, good)
    # valid by the schema (no maximum on accuracy_deg), but past what msgpack can hold
    assert not col.ctx.emit(COMPASS, {**good, "stamp_ns": 2, "accuracy_deg": 2**70})
    assert col.of("compass") == [good]
    assert len(col.invalid) == 1 and "unencodable" in col.invalid[0]
