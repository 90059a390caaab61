"""Fixtures of the shore tests: keys made for the test, and a real router process with the
shore endpoint (TLS + user/password + ACL) beside its plain internal endpoint, on free loopback
ports."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from usv import procs
from usv.session import ZenohSettings, open_session
from usv.shore import keys
from usv.shore.connect import ShoreSettings


@dataclass
class ShoreRouter:
    internal: str  # tcp/127.0.0.1:P, the vessel's own endpoint
    shore: str  # tls/localhost:Q, the shore endpoint
    shore_port: int
    keydir: Path
    user: str
    password: str
    log: Path

    @property
    def client_file(self) -> Path:
        return self.keydir / f"shore-{self.user}.json5"

    def shore_settings(self, **over) -> ShoreSettings:
        s = ShoreSettings(config_file=str(self.client_file))
        for k, v in over.items():
            setattr(s, k, v)
        return s


def make_keys(keydir: Path, port: int, namespaces: list[str] | None = None) -> tuple[str, str]:
    keys.generate(keydir, hosts=["localhost", "127.0.0.1"], users=["skipper"],
                  listen=f"tls/127.0.0.1:{port}", connect=f"tls/localhost:{port}",
                  namespaces=namespaces or [""], router_dir=str(keydir),
                  client_dir=str(keydir))
    user, password = (keydir / "shore-users.txt").read_text().strip().split(":", 1)
    return user, password


def start_shore_router(tmp_path: Path, namespaces: list[str] | None = None,
                       unlisted: dict[str, str] | None = None) -> tuple[ShoreRouter, object]:
    """``unlisted``: users added to the password dictionary but not to the ACL."""
    port, shore_port = procs.free_port(), procs.free_port()
    keydir = tmp_path / "keys"
    user, password = make_keys(keydir, shore_port, namespaces)
    if unlisted:
        with open(keydir / "shore-users.txt", "a") as f:
            f.write("".join(f"{u}:{p}\n" for u, p in unlisted.items()))
    log = tmp_path / "router.log"
    proc = procs.spawn_router(port, extra=["--shore-config", str(keydir / "router-shore.json5")],
                              log=log)
    try:
        procs.wait_for_port(port)
        procs.wait_for_port(shore_port)
    except TimeoutError:
        procs.stop(proc)
        raise AssertionError(log.read_text()) from None
    return ShoreRouter(procs.loopback_endpoint(port), f"tls/localhost:{shore_port}", shore_port,
                       keydir, user, password, log), proc


@pytest.fixture
def shore_router(tmp_path: Path) -> Iterator[ShoreRouter]:
    r, proc = start_shore_router(tmp_path)
    try:
        yield r
    finally:
        procs.stop(proc)


@pytest.fixture
def vessel(shore_router: ShoreRouter):
    """A client session on the vessel's internal endpoint (what the services use)."""
    s = open_session(ZenohSettings(connect=[shore_router.internal]))
    try:
        yield s
    finally:
        s.close()
