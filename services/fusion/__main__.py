"""usv fusion: run the fusion service."""

from __future__ import annotations

from collections.abc import Sequence

from services.fusion import service
from services.fusion.settings import FusionSettings
from usv.entry import run_service


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(service.NAME, FusionSettings, service.main, argv, service.__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
