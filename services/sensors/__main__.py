"""usv sensors: run the sensors service."""

from __future__ import annotations

from collections.abc import Sequence

from services.sensors import service
from services.sensors.settings import SensorsSettings
from usv.entry import run_service


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(service.NAME, SensorsSettings, service.main, argv, service.__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
