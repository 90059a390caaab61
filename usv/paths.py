"""Where the relative paths of settings (charts, scenarios) are found."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the repository (/app in the image)


def resolve(path: str | Path) -> Path:
    """A relative path is tried from the working directory, then from the repository root, so
    the project's own settings files (scenarios/*.toml: ``chart = "../shared/..."``) work from
    wherever ``usv up`` or a service is started."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return ROOT / p
