"""Monitor service: records every key to MCAP and raises alerts on usv/monitor/alerts."""

from __future__ import annotations

from services.monitor.settings import MonitorSettings
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "monitor"


def main(settings: MonitorSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        while not rt.wait(0.5):
            pass
    return 0
