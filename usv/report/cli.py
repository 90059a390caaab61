"""``usv report LOG.mcap [--chart CHART] [-o report.html]``: write the run's HTML report."""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

from mcap.reader import make_reader

from schemas.registry import PUBLISHED
from usv import chart as chart_mod
from usv.report.page import build
from usv.report.series import Run

log = logging.getLogger(__name__)
_BY_KEY = {t.key: t.name for t in PUBLISHED}


def _name_of(topic: str) -> str | None:
    """Registry name of a recorded channel (our own JSON channels; namespaced keys too)."""
    for key, name in _BY_KEY.items():
        if topic == key or topic.endswith("/" + key):
            return name
    return None


def read_messages(paths: Sequence[Path]) -> Iterator[tuple[str, dict]]:
    for path in paths:
        with open(path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages():
                name = _name_of(channel.topic)
                if name and channel.message_encoding == "json":
                    yield name, json.loads(message.data)


def run_of(path: Path) -> str:
    """The run a recording belongs to: its name without the part number (the monitor names
    files <prefix>_<start>_<pid>_<part>.mcap); other names are a run of their own."""
    stem, _, part = path.stem.rpartition("_")
    return stem if stem and part.isdigit() else path.stem


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="usv report", description=__doc__)
    p.add_argument("logs", nargs="+", type=Path, help="MCAP file(s) of one run, in order")
    p.add_argument("--chart", default=None,
                   help="chart the run used (image with .json sidecar, or 'default'); may be "
                        "left out for runs on the default chart (the plans' map id says which)")
    p.add_argument("--map-times", default="", metavar="S1,S2,...",
                   help="simulation seconds at which to show the constrained map in force "
                        "(default: up to 6 spread over the run)")
    p.add_argument("-o", "--output", type=Path, default=None, help="HTML file to write")
    args = p.parse_args(argv)
    runs = sorted({run_of(path) for path in args.logs})
    if len(runs) > 1:  # e.g. logs/*.mcap after several runs into one directory
        p.error(f"these files hold {len(runs)} runs ({', '.join(runs)}): give one run's files, "
                f"e.g. {args.logs[0].parent / runs[-1]}_*.mcap")
    run = Run.from_messages(read_messages(args.logs))
    map_id = run.paths[0]["map_id"] if run.paths else None
    if args.chart is None and map_id and not map_id.startswith(chart_mod.DEFAULT + "-"):
        p.error(f"the run planned on map {map_id}: give its chart with --chart")
    chart = chart_mod.load(args.chart or chart_mod.DEFAULT)
    if map_id and map_id != chart.map_id:
        p.error(f"the run planned on map {map_id}, not {chart.map_id}: give the chart with "
                "--chart")
    try:
        times = [float(s) for s in args.map_times.split(",") if s.strip()]
    except ValueError:
        p.error(f"--map-times: not a list of seconds: {args.map_times!r}")
    out = args.output or args.logs[0].with_suffix(".html")
    out.write_text(build(run, chart, f"USV run {args.logs[0].name}", map_times_s=times))
    print(f"wrote {out}")
    return 0
