"""Benchmark 3: a plan query's round trip through a real router, from another process.

Starts a router and the planner service (chart plymouth_500 by default) as processes on
loopback, publishes one fused position at the paper's start, waits for the initial plan, then
times ``session.get`` on usv/plan/path from this process: queries without payload (the latest
path) and plan requests (a new plan from the vessel to the paper's goal at λ = 1, RA 0 map, and
with α = 0.14). Beside it, in this process: the scikit-fmm pipeline for the same plan.
Goal (issue 5): median ≤ 10 ms at 500².

    python -m bench.planner_query [--size 500] [-n 100]
"""

from __future__ import annotations

import argparse
import time

from bench import planner_common as pc
from schemas.registry import PATH
from usv.codec import decode, encode


def timed_get(session, payload: bytes | None) -> tuple[float, bool]:
    kw = {} if payload is None else {"payload": payload}
    t0 = time.perf_counter()
    replies = list(session.get(PATH.key, timeout=10.0, **kw))
    dt = (time.perf_counter() - t0) * 1e3
    ok = len(replies) == 1 and replies[0].ok is not None
    if ok:
        decode(PATH.schema, replies[0].ok.payload.to_bytes())
    return dt, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=500)
    ap.add_argument("-n", type=int, default=100)
    a = ap.parse_args()
    with pc.live_planner(a.size, "paper", 120.0) as lp:
        session, chart, s, g, ep = lp.session, lp.chart, lp.start, lp.goal, lp.endpoint
        print(pc.load_line())
        req = {"stamp_ns": 0, "source": "bench", "goal": {"cell": list(g)}, "lambda": 1.0}
        cases = {"latest (no payload)": None,
                 "new plan, RA 0 map": encode("plan_request", req),
                 "new plan, α = 0.14": encode("plan_request", {**req, "alpha": 0.14})}
        print(f"\nplanner on plymouth_{a.size}, {a.n} queries each, from this process through "
              f"the router ({ep})\n")
        print("| query | median ms | p90 ms | max ms | failures |")
        print("|---|---|---|---|---|")
        for name, payload in cases.items():
            for _ in range(5):  # warm the route
                timed_get(session, payload)
            ts, fails = [], 0
            for _ in range(a.n):
                dt, ok = timed_get(session, payload)
                ts.append(dt)
                fails += not ok
            ts.sort()
            print(f"| {name} | {pc.median(ts):.2f} | {ts[int(0.9 * len(ts))]:.2f} | "
                  f"{ts[-1]:.2f} | {fails} |")
        sk = [pc.skfmm_pipeline(chart.free, 0.14, s, g)[1]["total"] for _ in range(5)]
        print(f"\nbeside it, in this process: the scikit-fmm pipeline for the α = 0.14 plan: "
              f"{pc.median(sk):.1f} ms median (no messaging)")


if __name__ == "__main__":
    main()
