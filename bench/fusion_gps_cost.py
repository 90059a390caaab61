"""The fusion engine's work per GPS fix, for one or more checkouts of the project, in one run:
the GPS messages of the default degraded scenario (seed 0, 600 s) through ``FusionEngine.handle``,
best of ``--repeat`` passes, in microseconds per fix, with each checkout's ratio to the first.

    python bench/fusion_gps_cost.py [--repo PATH ...] [--repeat 5]

Each checkout runs in its own interpreter (its own imports); without --repo, this one.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

# Run inside the checkout (cwd = its root, so its own modules and chart are used).
_CHILD = """
import sys, time
sys.path.insert(0, ".")
from schemas.registry import GPS, TRUTH
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from services.sensors.settings import SensorsSettings
from services.sensors.sim.offline import run
from usv import chart as chart_mod
ss = SensorsSettings(scenario="scenarios/degraded_default.toml", seed=0)
ch = chart_mod.load(ss.chart)
msgs = [(tp, m) for tp, m in run(ss, 600.0, chart=ch) if tp is not TRUTH]
best = None
for _ in range(int(sys.argv[1])):
    eng = FusionEngine(FusionSettings(), ch.geo)
    spent, n = 0.0, 0
    for tp, m in msgs:
        if tp is GPS:
            t0 = time.perf_counter()
            eng.handle(tp, m)
            spent += time.perf_counter() - t0
            n += 1
        else:
            eng.handle(tp, m)
    per_fix = spent / n * 1e6
    best = per_fix if best is None else min(best, per_fix)
print(f"{best:.2f} {n}")
"""


def measure(repo: Path, repeat: int) -> tuple[float, int]:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(repeat)], cwd=repo, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), int(out[1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repo", type=Path, action="append", help="a checkout (repeatable)")
    p.add_argument("--repeat", type=int, default=5, help="passes per checkout; the best counts")
    a = p.parse_args(argv)
    repos = a.repo or [HERE]
    base = None
    for repo in repos:
        us, n = measure(repo, a.repeat)
        base = base or us
        print(f"{str(repo):40} {us:8.1f} us per GPS fix ({n} fixes)  {us / base:5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
