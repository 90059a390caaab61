"""Sensors service: GPS, IMU and compass on usv/sensors/* (a simulated vessel by default; NMEA 0183
and gpsd drivers by configuration).
"""

from __future__ import annotations

from services.sensors.settings import SensorsSettings
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "sensors"


def main(settings: SensorsSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        while not rt.wait(0.5):
            pass
    return 0
