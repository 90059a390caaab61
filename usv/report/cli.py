"""``usv report LOG.mcap [--chart CHART] [-o report.html]``: write the run's HTML report."""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections import Counter
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path

from mcap.writer import MCAP0_MAGIC

from schemas.registry import PUBLISHED
from services.monitor.logfiles import LogReader, RunBreak, RunStart
from usv import chart as chart_mod
from usv.codec import validate
from usv.report.page import build
from usv.report.series import BUCKETS, Run

log = logging.getLogger(__name__)
_BY_KEY = {t.key: t.name for t in PUBLISHED}
_SCHEMA = {t.name: t.schema for t in PUBLISHED}


def _name_of(topic: str) -> str | None:
    """Registry name of a recorded channel (our own JSON channels; namespaced keys too)."""
    for key, name in _BY_KEY.items():
        if topic == key or topic.endswith("/" + key):
            return name
    return None


def read_messages(paths: Sequence[Path], cut: list[str] | None = None,
                  refused: Counter[str] | None = None, names: Collection[str] | None = None,
                  start: RunStart | None = None, restart: list[str] | None = None
                  ) -> Iterator[tuple[str, dict]]:
    """The recorded bus messages (of ``names`` if given), in file order, each valid for its
    schema; a file cut off by a crash is read up to the cut (its path and why go to ``cut``),
    a message the schema refuses is left out (counted by topic in ``refused``); ``start`` sees
    every message's stamp (the run's start, as ``usv log summary`` finds it). Reading ends
    where a second run begins (``RunBreak``: simulation time restarted); where and how goes to
    ``restart``."""
    runs = RunBreak()
    for path in paths:
        reader = LogReader(path)
        for rec in reader.records():
            if where := runs.see(rec.topic, rec.publish_time, path):
                if restart is not None:
                    restart.append(where)
                return
            name = _name_of(rec.topic)
            if start is not None:
                start.see(rec.topic, rec.publish_time)
            if not name or (names is not None and name not in names):
                continue
            try:  # another tool's file, or a hand-edited one: not JSON, or not the message
                msg = validate(_SCHEMA[name], rec.json())
            except ValueError:  # MessageError, JSONDecodeError, UnicodeDecodeError
                if refused is not None:
                    refused[rec.topic] += 1
                continue
            yield name, msg
        if reader.error and cut is not None:
            cut.append(f"{path} ({reader.error})")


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
        last = next(path for path in args.logs if run_of(path) == runs[-1])
        p.error(f"these files hold {len(runs)} runs ({', '.join(runs)}): give one run's files, "
                f"e.g. {last.parent / runs[-1]}_*.mcap")
    for path in args.logs:
        if path.is_dir():  # "no such file" for a folder was misleading
            p.error(f"{path}: a folder: give its .mcap files of one run, e.g. {path}/*.mcap")
        if not path.is_file():
            p.error(f"{path}: no such file")
        with open(path, "rb") as f:
            if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
                p.error(f"{path}: not an MCAP recording")
    cut: list[str] = []
    refused: Counter[str] = Counter()
    start = RunStart()
    restart: list[str] = []
    run = Run.from_messages(read_messages(args.logs, cut, refused, BUCKETS.keys(), start,
                                          restart))
    run.start_ns = start.ns  # known once every message was read
    title = f"USV run {args.logs[0].name}"
    for where in restart:  # interleaved, the runs' series made no sense: the first one alone
        sys.stderr.write(f"usv report: {where}: time goes back, a second run begins there "
                         "(simulation time restarted); the report covers the first run only, "
                         "up to there\n")
        title += " (its first run only: a second one follows)"
    for topic, n in sorted(refused.items()):
        sys.stderr.write(f"usv report: left out {n} message(s) on {topic} that its schema "
                         "refuses\n")
    for what in cut:  # a crash's recording: the report covers what was written
        sys.stderr.write(f"usv report: {what} is cut off: the report covers it up to the cut "
                         "(`usv log recover` rewrites it as a complete file)\n")
    map_id = run.paths[0]["map_id"] if run.paths else None
    if args.chart is None and map_id and not map_id.startswith(chart_mod.DEFAULT + "-"):
        p.error(f"the run planned on map {map_id}: give its chart with --chart")
    try:
        chart = chart_mod.load(args.chart or chart_mod.DEFAULT)
    except (OSError, ValueError) as exc:
        p.error(f"--chart {args.chart}: {exc}")
    if map_id and map_id != chart.map_id:
        p.error(f"the run planned on map {map_id}, not {chart.map_id}: give the chart with "
                "--chart")
    try:
        times = [float(s) for s in args.map_times.split(",") if s.strip()]
        if not all(math.isfinite(t) for t in times):  # nan or inf: no map was shown, no word
            raise ValueError
    except ValueError:
        p.error(f"--map-times: not a list of seconds: {args.map_times!r}")
    out = args.output or args.logs[0].with_suffix(".html")
    out.write_text(build(run, chart, title, map_times_s=times))
    print(f"wrote {out}")
    return 0
