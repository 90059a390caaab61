"""Fusion service: Kalman filter of GPS, IMU and compass into usv/nav/fused, and the paper's
confidence rate on usv/nav/cr.
"""

from __future__ import annotations

from services.fusion.settings import FusionSettings
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "fusion"


def main(settings: FusionSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        while not rt.wait(0.5):
            pass
    return 0
