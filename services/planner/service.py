"""Planner service: risk-assessed constrained FM* on a chart; publishes usv/plan/path and answers
plan queries on it.
"""

from __future__ import annotations

from services.planner.settings import PlannerSettings
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "planner"


def main(settings: PlannerSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        while not rt.wait(0.5):
            pass
    return 0
