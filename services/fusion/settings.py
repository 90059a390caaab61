"""Settings of the fusion service; each field's comment is its documentation."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FusionSettings:
    pass
