"""Settings of the monitor service; each field's comment is its documentation."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class MonitorSettings:
    pass
