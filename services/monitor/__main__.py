"""usv monitor: run the monitor service."""

from __future__ import annotations

from collections.abc import Sequence

from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv.entry import run_service


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(service.NAME, MonitorSettings, service.main, argv, service.__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
