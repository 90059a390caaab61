"""Shared fixtures: a real Zenoh router on a free loopback port (multicast off), and clients."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from usv import procs
from usv.procs import wait_until  # noqa: F401 - tests import it from here
from usv.session import ZenohSettings, open_session

# ../shared beside the repository; USV_SHARED_DIR overrides (e.g. from a git worktree elsewhere)
SHARED = Path(os.environ.get("USV_SHARED_DIR") or
              Path(__file__).resolve().parents[1].parent / "shared")


@pytest.fixture
def router(tmp_path: Path) -> Iterator[str]:
    """Endpoint of a router process started for this test."""
    port = procs.free_port()
    proc = procs.spawn_router(port, log=tmp_path / "router.log")
    try:
        procs.wait_for_port(port)
        yield procs.loopback_endpoint(port)
    finally:
        procs.stop(proc)


@pytest.fixture
def client(router: str):
    """A client session connected to the test's router."""
    session = open_session(ZenohSettings(connect=[router]))
    try:
        yield session
    finally:
        session.close()




@pytest.fixture
def shared() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is not beside the repository")
    return SHARED
