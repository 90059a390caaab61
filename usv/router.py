"""A Zenoh router run by zenoh-python itself, so a local vessel needs nothing but this package.

    usv router --listen tcp/127.0.0.1:7447 [--zenoh-config FILE]
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
from collections.abc import Sequence
from typing import Any

import zenoh

from usv.entry import setup_logging
from usv.session import DEFAULT_ROUTER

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
    p.add_argument("--log-level", default="INFO")
    args = p.parse_args(argv)
    setup_logging(args.log_level)
    listen = args.listen or ([] if args.zenoh_config else [DEFAULT_ROUTER])
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    session = zenoh.open(router_config(listen, args.zenoh_config))
    log.info("router listening on %s", ", ".join(listen) or "(from config)")
    try:
        stop.wait()
    finally:
        session.close()
    log.info("router stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
