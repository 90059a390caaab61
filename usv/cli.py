"""``usv``: one command for the whole system.

    usv up [--settings FILE]     router + all four services on loopback, with a live status line
    usv router                   a Zenoh router
    usv sensors|fusion|planner|monitor [flags]   one service
    usv shore-keys DIR           keys and configs of the shore endpoint (docs/shore.md)
    usv plan|watch|status        shore tools
    usv <command> --help         its flags
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from usv.signals import exit_on_signals_while_starting

# command -> (module with a ``main(argv)``, one-line help). Each tool adds its line here.
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("usv.up", "run router and all services locally, with a live status line"),
    "router": ("usv.router", "run a Zenoh router"),
    "sensors": ("services.sensors.__main__", "run the sensors service"),
    "fusion": ("services.fusion.__main__", "run the fusion service"),
    "planner": ("services.planner.__main__", "run the planner service"),
    "monitor": ("services.monitor.__main__", "run the monitor service"),
    "report": ("usv.report.cli", "write an HTML report of a recorded run (MCAP)"),
    "log": ("services.monitor.logtool", "summary, replay and recovery of MCAP recordings"),
    "shore-keys": ("usv.shore.keys", "make the shore link's CA, certificate, passwords, configs"),
    "plan": ("usv.shore.plan", "ask the vessel's planner for a path (shore tool)"),
    "watch": ("usv.shore.watch", "live view of position, CR, risk grade, alerts (shore tool)"),
    "status": ("usv.shore.status", "which services are alive, their rates and rejections"),
}


# the tools a user runs at a prompt (the rest are services and the router)
TOOLS = frozenset({"report", "log", "shore-keys", "plan", "watch", "status"})
# what a container runs as its main process (PID 1): the router and the services
CONTAINED = frozenset({"router", *(n for n, (m, _) in COMMANDS.items() if m.endswith(".__main__"))})


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    return "usage: usv COMMAND [ARGS]\n\ncommands:\n" + "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        sys.stdout.write(usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        sys.stderr.write(f"usv: unknown command {name!r}\n\n" + usage())
        return 2
    if name in CONTAINED:  # maybe a container's PID 1
        exit_on_signals_while_starting(name)
    module = importlib.import_module(COMMANDS[name][0])
    if name not in TOOLS:  # a service: its own runtime handles signals and logs its errors
        return int(module.main(rest) or 0)
    try:
        return int(module.main(rest) or 0)
    except KeyboardInterrupt:  # Ctrl-C on a tool: stop, no traceback
        return 130
    except OSError as exc:  # a missing or unreadable file, a file that exists already...
        sys.stderr.write(f"usv {name}: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
