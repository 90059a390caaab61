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




def fused_at(geo, stamp_s: float, cell: tuple[float, float]) -> dict:
    """A nav_fused message of a vessel at rest at ``cell`` (grid cells) at ``stamp_s``."""
    e, n = geo.cell_to_en(*cell)
    lat, lon = geo.en_to_latlon(e, n)
    return {"stamp_ns": int(stamp_s * 1e9), "source": "test", "east_m": e, "north_m": n,
            "lat_deg": lat, "lon_deg": lon, "cell_xy": list(cell), "vel_east_mps": 0.0,
            "vel_north_mps": 0.0, "speed_mps": 0.0, "heading_deg": None,
            "covariance": [0.0] * 16, "fixes_used": 1, "fixes_rejected": 0, "predicts": 1,
            "gps_age_s": 0.0}


def far_side_alias(geo, east: float, north: float) -> tuple[float, float]:
    """The lat/lon on the far side of the Earth whose east/north on ``geo``'s enu_wgs84 plane,
    "up" dropped, are (east, north): where the vertical there leaves the ellipsoid again (up
    about -2R; Newton on up, dh/du = -1 there)."""
    import pymap3d

    up = -2.0 * 6378137.0
    for _ in range(8):
        lat, lon, h = pymap3d.enu2geodetic(east, north, up, geo.center_lat, geo.center_lon, 0.0)
        up += float(h)
    return float(lat), float(lon)


@pytest.fixture
def shared() -> Path:
    """The reference data (NMEA logs, Plymouth Sound, the paper): skipped without it, unless
    USV_REQUIRE_SHARED=1 (CI), which makes it missing a failure: those are the outside checks."""
    if not SHARED.is_dir():
        msg = f"{SHARED} is not there (USV_SHARED_DIR overrides ../shared beside the repository)"
        if os.environ.get("USV_REQUIRE_SHARED") == "1":
            pytest.fail("USV_REQUIRE_SHARED=1 but " + msg)
        pytest.skip(msg)
    return SHARED
