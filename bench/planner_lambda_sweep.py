"""Benchmark 1: the λ sweep of FM* (paper Fig. 6 and 7), side by side with scikit-fmm.

For each chart and λ = 0, 0.1, …, 1: median march time, cells visited (touched), memory saved
= 1 − visited(λ) / visited(0), path length; the same plan (plain grid, α = 0, and the
constrained map at α = 0.14) by scikit-fmm's ``travel_time`` (full field; it has no heuristic)
in the same run. Prints a Markdown table and writes bench/out/planner_lambda_sweep.png.

    python bench/planner_lambda_sweep.py [--sizes 500 1500 4000] [--route scaled] [--repeat N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench import planner_common as pc
from services.planner import constrained_map as cm
from services.planner import planning


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=list(pc.SIZES))
    ap.add_argument("--route", choices=["scaled", "paper"], default="scaled")
    ap.add_argument("--alpha", type=float, default=0.0)
    ap.add_argument("--repeat", type=int, default=0, help="0: 7 / 5 / 3 by size")
    a = ap.parse_args()
    planning.warm_up()
    lams = [round(0.1 * i, 1) for i in range(11)]
    rows, curves = [], {}
    print(pc.load_line())
    for size in a.sizes:
        chart = pc.load(size)
        s, g = pc.routes(chart)[a.route]
        pl = planning.Planner(chart)
        n = a.repeat or {500: 7, 1500: 5}.get(size, 3)
        speed = cm.speed_map(pl.distance, a.alpha, pl.d_ref)
        sk = []
        for _ in range(n):
            t0 = time.perf_counter()
            pc.skfmm_times(pl.free, speed, g)
            sk.append((time.perf_counter() - t0) * 1e3)
        sk_ms = pc.median(sk)
        reachable = int(np.count_nonzero(np.isfinite(pc.skfmm_times(pl.free, speed, g))))
        base = None
        for lam in lams:
            times = []
            for _ in range(n):
                p = pl.plan(pc.centre(s), pc.centre(g), a.alpha, lam)
                times.append(p.march_ms)
            base = base or p.cells_visited
            rows.append((size, lam, pc.median(times), p.cells_visited,
                         1 - p.cells_visited / base, p.length_cells, sk_ms, reachable))
            curves.setdefault(size, []).append((lam, pc.median(times), p.cells_visited / base))
        del pl, chart
    print(f"\nroute {a.route}, alpha {a.alpha}; times are medians; scikit-fmm travel_time "
          f"(order 1, full field) on the same speed map\n")
    print("| map | λ | FM* ms | cells visited | memory saved | path cells | scikit-fmm ms | "
          "scikit-fmm cells | FM*/scikit-fmm time |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size, lam, ms, vis, saved, length, sk_ms, reach in rows:
        print(f"| {size}² | {lam:.1f} | {ms:.2f} | {vis} | {100 * saved:.1f}% | {length:.1f} | "
              f"{sk_ms:.1f} | {reach} | {ms / sk_ms:.3f} |")
    _plot(curves, a)


def _plot(curves: dict, a: argparse.Namespace) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no plot)")
        return
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for size, pts in curves.items():
        lam, ms, frac = zip(*pts, strict=True)
        ax1.plot(lam, np.array(ms) / ms[0], marker="o", label=f"{size}²")
        ax2.plot(lam, 100 * (1 - np.array(frac)), marker="o", label=f"{size}²")
    ax1.set(xlabel="λ", ylabel="time / time at λ = 0", title="FM* time (cf. paper Fig. 7)")
    ax2.set(xlabel="λ", ylabel="memory saved, %", title="cells visited (cf. paper Fig. 6)")
    for ax in (ax1, ax2):
        ax.grid(True)
        ax.legend()
    pc.OUT.mkdir(parents=True, exist_ok=True)
    out = pc.OUT / "planner_lambda_sweep.png"
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"\nplot: {out}")


if __name__ == "__main__":
    main()
