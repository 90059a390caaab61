"""The one command-line entry every service shares: Zenoh flags, a settings file, the service's
own settings as flags, logging; then ``service.main(settings, zenoh_settings)``."""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from usv import settings as settings_mod
from usv.session import ZenohSettings, add_zenoh_args, exit_process, zenoh_settings_from_args

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")



def seconds(minimum: float = 0.0, *, above: bool = False, maximum: float = math.inf
            ) -> Callable[[str], float]:
    """An argparse type: seconds at least (``above``: more than) ``minimum`` and at most
    ``maximum``; nan is refused, like any value outside."""
    def parse(text: str) -> float:
        try:
            val = float(text)
        except ValueError:
            val = math.nan
        if (val > minimum if above else val >= minimum) and val <= maximum:
            return val
        raise argparse.ArgumentTypeError(
            f"must be {'above' if above else 'at least'} {minimum:g} and at most {maximum:g} "
            f"seconds, got {text!r}")
    return parse


def count(text: str) -> int:
    """An argparse type: a whole number, 0 or more."""
    try:
        val = int(text)
    except ValueError:
        val = -1
    if val < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number, 0 or more, got {text!r}")
    return val

def log_level(text: str) -> str:
    """An argparse type for ``--log-level``: a level's name, any case. A typo (``--log-level
    debgu``) was taken as INFO without a word. The other names logging has (WARN, FATAL,
    NOTSET) are taken too, as they were before the check."""
    if text.upper() not in logging.getLevelNamesMapping():
        raise argparse.ArgumentTypeError(f"one of {', '.join(LOG_LEVELS)} (any case), "
                                         f"got {text!r}")
    return text.upper()


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")

def run_service(name: str, settings_cls: type, main: Callable[[Any, ZenohSettings], int | None],
                argv: Sequence[str] | None = None, description: str = "") -> int:
    p = argparse.ArgumentParser(prog=f"usv {name}", description=description)
    p.add_argument("--settings", metavar="FILE",
                   help=f"TOML file; its [{name}] table overrides the defaults (env: USV_SETTINGS)")
    p.add_argument("--log-level", default="INFO", type=log_level)
    add_zenoh_args(p)
    settings_mod.add_flags(p, settings_cls)
    args = p.parse_args(argv)
    setup_logging(args.log_level)

    file = args.settings or os.environ.get("USV_SETTINGS")
    try:
        s = settings_mod.load(settings_cls, name, file=file,
                              flags=settings_mod.flags_of(args, settings_cls))
        zs = zenoh_settings_from_args(args)
        zs.check()  # here, not as zenoh.open's error: that one reads as no router there
    except (ValueError, OSError) as exc:
        p.error(str(exc))
    return exit_process(int(main(s, zs) or 0))
