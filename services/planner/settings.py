"""Settings of the planner service; each field's comment is its documentation."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PlannerSettings:
    pass
