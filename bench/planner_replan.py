"""Benchmark 2: our full replan against the scikit-fmm pipeline, in the same run.

Ours (what the service does per replan): risk assessment at the vessel → constrained map (the
gain of F = min(D̂/α, 1); F itself is evaluated lazily inside the march) → FM* at λ = 1 →
gradient descent → waypoints. The baseline: scikit-fmm ``distance`` → F → ``travel_time``
(first order, as ours; second order also timed) → the same descent and simplification.
Also: FM* at λ = 1 alone, and a full field at λ = 0 (no stop at the vessel).

Goals (issue 5): 500²: FM* λ = 1 ≤ 2 ms median, full replan ≥ 20× faster than the scikit-fmm
pipeline; 4000²: FM* λ = 1 ≤ 150 ms, full field λ = 0 ≤ 0.8 s.

    python -m bench.planner_replan [--sizes 500 1500 4000] [--alpha 0.14]
"""

from __future__ import annotations

import argparse
import time

from bench import planner_common as pc
from services.planner import constrained_map as cm
from services.planner import descent, fmstar, planning, risk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(pc.SIZES))
    ap.add_argument("--alpha", type=float, default=None,
                    help="force alpha; default: the risk assessment's at CR 60 %")
    ap.add_argument("--cr", type=float, default=60.0, help="CR for the risk assessment, %")
    a = ap.parse_args()
    planning.warm_up()
    params = risk.RiskParams()
    print(pc.load_line())
    print("\n| map | route | α | FM* λ=1 ms | full replan ms | scikit-fmm pipeline ms (distance"
          " + travel_time + descent) | speed-up | scikit-fmm order 2 ms | full field λ=0 ms | "
          "scikit-fmm travel_time ms | path ours / scikit-fmm, cells |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for size in a.sizes:
        chart = pc.load(size)
        pl = planning.Planner(chart)
        n = {500: 21, 1500: 7}.get(size, 3)
        nb = {500: 5, 1500: 3}.get(size, 1)
        for route, (s, g) in pc.routes(chart).items():
            if size == 500 and route == "scaled":
                continue  # identical to "paper" on plymouth_500
            start, goal = pc.centre(s), pc.centre(g)
            march, full = [], []
            for _ in range(n):
                t0 = time.perf_counter()
                r = risk.assess(a.cr, chart.distance_at(*start), 40.0, params)  # risk, §3
                # --alpha forces α; RA 0 at this spot: time the α = 0.14 map anyway
                alpha = a.alpha if a.alpha is not None else (r.alpha or 0.14)
                p = pl.plan(start, goal, alpha, 1.0)  # constrained map gain, FM*, descent
                full.append((time.perf_counter() - t0) * 1e3)
                march.append(p.march_ms)
            # A service replans on the same workspace: the median of 3+ marches is the steady
            # state; the first is also printed (its pages of the entry pool become resident).
            field = [fmstar.march(pl.ws, pl.distance, cm.gain(alpha, pl.d_ref), g, None,
                                  0.0).compute_ms for _ in range(max(3, n // 3))]
            sk, sk2, sk_tt = [], [], []
            for _ in range(nb):
                wp, t = pc.skfmm_pipeline(pl.free, alpha, s, g, order=1)
                sk.append(t["total"])
                sk_tt.append(t["travel_time"])
            _, t2 = pc.skfmm_pipeline(pl.free, alpha, s, g, order=2)
            sk2.append(t2["total"])
            print(f"| {size}² | {route} | {alpha:.3f} | {pc.median(march):.2f} | "
                  f"{pc.median(full):.2f} | {pc.median(sk):.1f} | "
                  f"{pc.median(sk) / pc.median(full):.1f}× | {pc.median(sk2):.1f} | "
                  f"{pc.median(field):.1f} ({field[0]:.0f}) | {pc.median(sk_tt):.1f} | "
                  f"{p.length_cells:.1f} / {descent.length(wp):.1f} |", flush=True)
        del pl, chart


if __name__ == "__main__":
    main()
