"""A Zenoh router run by zenoh-python itself, so a local vessel needs nothing but this package.

    usv router --listen tcp/127.0.0.1:7447 [--zenoh-config FILE] [--shore-config FILE]

``--shore-config`` (a file from ``usv shore-keys``) adds the shore endpoint: a gateway router
with TLS, user/password and access control, linked to this router (usv/shore/gateway.py). Without
it the router is the plain local one.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import threading
from collections.abc import Sequence

import zenoh

from usv import procs
from usv.entry import log_level, setup_logging
from usv.session import DEFAULT_ROUTER, close_session, exit_process
from usv.signals import stop_on_signals

log = logging.getLogger(__name__)


def router_config(listen: Sequence[str], config_file: str | None = None) -> zenoh.Config:
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="usv router", description=__doc__)
    p.add_argument("-l", "--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER})")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file")
    p.add_argument("--shore-config", metavar="FILE",
                   help="also serve the shore endpoint (TLS, user/password, ACL) from this "
                        "file, written by `usv shore-keys` (env USV_SHORE_ROUTER_CONFIG)")
    p.add_argument("--log-level", default="INFO", type=log_level)
    args = p.parse_args(argv)
    setup_logging(args.log_level)
    listen = args.listen or ([] if args.zenoh_config else [DEFAULT_ROUTER])
    stop = threading.Event()
    stop_on_signals(stop)
    procs.exit_with_parent(stop)
    try:  # a bad --zenoh-config or --listen fails in router_config: one line too
        conf = router_config(listen, args.zenoh_config)
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # most often the port is taken: one line, not a traceback
        log.error("router not started on %s: %s", ", ".join(listen) or "(from config)", exc)
        return 2
    log.info("router listening on %s", ", ".join(listen) or "(from config)")
    gateway = None
    shore_config = args.shore_config or os.environ.get("USV_SHORE_ROUTER_CONFIG")
    try:
        if shore_config:
            from usv.shore.gateway import open_gateway  # only a shore-enabled router needs it

            vessel_listen = json.loads(conf.get_json("listen/endpoints") or "[]")
            if isinstance(vessel_listen, dict):  # Zenoh's per-mode form
                vessel_listen = vessel_listen.get("router") or []
            try:
                gateway = open_gateway(shore_config, session, vessel_listen)
            except (ValueError, zenoh.ZError) as exc:
                log.error("shore endpoint not started: %s", exc)
                return 2
        stop.wait()
    finally:
        if gateway is not None:
            close_session(gateway)
        close_session(session)
    log.info("router stopped")
    return exit_process(0)


if __name__ == "__main__":
    raise SystemExit(main())
