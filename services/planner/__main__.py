"""usv planner: run the planner service."""

from __future__ import annotations

from collections.abc import Sequence

from services.planner import service
from services.planner.settings import PlannerSettings
from usv.entry import run_service


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(service.NAME, PlannerSettings, service.main, argv, service.__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
