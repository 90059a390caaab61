"""Benchmark 4: peak memory (VmHWM) of the planner at 4000², beside the scikit-fmm pipeline's.

Three processes, each measured by its own peak resident set (Linux /proc/<pid>/status VmHWM):
1. the planner service on a real router, after its initial plan on the scaled route and a few
   plan queries (so both workspaces — replan loop and query worker — exist);
2. our pipeline alone in a bare process (chart, one workspace, a λ = 1 plan, a full field);
3. the scikit-fmm pipeline alone (chart, ``distance``, speed map, ``travel_time``, descent).
The chart itself (image, grid, distance map) is in all three.

    python -m bench.planner_memory [--size 4000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bench import planner_common as pc


def vm_hwm_mb(pid: int | str = "self") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM")


def child(kind: str, size: int) -> None:
    chart = pc.load(size)
    s, g = pc.routes(chart)["scaled"]
    base = vm_hwm_mb()
    if kind == "skfmm":
        pc.skfmm_pipeline(chart.free, 0.14, s, g)
    else:
        from services.planner import fmstar, planning

        planning.warm_up()
        pl = planning.Planner(chart)
        pl.plan(pc.centre(s), pc.centre(g), 0.14, 1.0)
        fmstar.march(pl.ws, pl.distance, 1.0, g, None, 0.0)
    print(f"{vm_hwm_mb():.0f} {base:.0f}")


def run_child(kind: str, size: int) -> tuple[float, float]:
    out = subprocess.run([sys.executable, "-m", "bench.planner_memory", "--child", kind,
                          "--size", str(size)], capture_output=True, text=True, check=True,
                         cwd=pc.ROOT)
    peak, base = out.stdout.split()[-2:]
    return float(peak), float(base)


def service_peak(size: int) -> float:
    from schemas.registry import PATH
    from usv.codec import encode

    with pc.live_planner(size, "scaled", 300.0) as lp:
        req = encode("plan_request", {"stamp_ns": 0, "source": "bench",
                                      "goal": {"cell": list(lp.goal)}, "alpha": 0.14})
        for _ in range(3):
            replies = list(lp.session.get(PATH.key, payload=req, timeout=60.0))
            assert replies and replies[0].ok is not None
        return vm_hwm_mb(lp.proc.pid)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=4000)
    ap.add_argument("--child", choices=["ours", "skfmm"])
    a = ap.parse_args()
    if a.child:
        child(a.child, a.size)
        return
    print(pc.load_line())
    svc = service_peak(a.size)
    ours, ours_base = run_child("ours", a.size)
    sk, sk_base = run_child("skfmm", a.size)
    print(f"\nplymouth_{a.size}: peak resident memory (VmHWM), MB\n")
    print("| process | peak MB | peak while loading the chart |")
    print("|---|---|---|")
    print(f"| planner service (2 workspaces, Zenoh, after plans and queries) | {svc:.0f} | – |")
    print(f"| our pipeline alone (1 workspace, λ = 1 plan + full field) | {ours:.0f} | "
          f"{ours_base:.0f} |")
    print(f"| scikit-fmm pipeline alone (distance + travel_time + descent) | {sk:.0f} | "
          f"{sk_base:.0f} |")


if __name__ == "__main__":
    main()
