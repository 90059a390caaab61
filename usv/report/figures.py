"""Matplotlib figures of a run (Agg backend, PNG bytes out); pure apart from rendering."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from services.monitor.foxglove_convert import decode_map_png  # noqa: E402
from usv.chart import Chart  # noqa: E402
from usv.report.series import (  # noqa: E402
    Run,
    cr_vs_error,
    maps_at,
    seconds,
    track_cells,
    true_cells,
)


def png(fig: plt.Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def paths_on_chart(run: Run, chart: Chart) -> bytes:
    """As the paper's Fig. 10 (a): offline path blue, replans red, track light blue."""
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(chart.free, cmap="gray", vmin=0, vmax=1, origin="upper")
    for i, p in enumerate(run.paths):
        c = np.array(p["cells"], dtype=float).reshape(-1, 2)  # the schema allows no cells
        first = i == 0
        ax.plot(c[:, 0], c[:, 1], color="tab:blue" if first else "tab:red",
                lw=2 if first else 0.8, alpha=1 if first else 0.6, zorder=4 if first else 2,
                label="offline path" if first else ("replanned paths" if i == 1 else None))
        ax.plot(*p["start_cell"], "o", color="black", ms=4,
                label="vessel at each replan" if i == 1 else None)
    track = track_cells(run.fused)
    if len(track):
        ax.plot(track[:, 0], track[:, 1], color="deepskyblue", lw=1.5, label="fused track")
    if run.truth:
        tc = true_cells(run.truth, chart.geo)
        ax.plot(tc[:, 0], tc[:, 1], color="green", lw=0.8, ls="--", label="true track")
    if run.paths:
        ax.plot(*run.paths[0]["start_cell"], "o", color="magenta", ms=9, label="start")
        ax.plot(*run.paths[0]["goal_cell"], "*", color="magenta", ms=14, label="goal")
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    ax.set_title(f"{chart.map_id}: {len(run.paths)} plans")
    if ax.get_legend_handles_labels()[0]:  # nothing drawn (no plan, no track): no legend warning
        ax.legend(loc="lower left", fontsize=7)
    return png(fig)


def constrained_maps(run: Run, limit: int = 6,
                     times_s: list[float] | None = None) -> list[tuple[str, bytes]]:
    """The constrained speed maps the planner published (as Fig. 10 (b), (d), ...): those in
    force at ``times_s`` (simulation seconds), else up to ``limit`` spread over the run."""
    out = []
    if times_s:
        picks = maps_at(run.maps, times_s, run.t0_ns)
    else:
        picks = run.maps if len(run.maps) <= limit else [
            run.maps[int(i)] for i in np.linspace(0, len(run.maps) - 1, limit)]
    for m in picks:
        try:  # the monitor's guarded decode: a small PNG claiming 16000² is not inflated
            img = decode_map_png(m)
        except ValueError:  # schema-valid, not its PNG: the monitor records such a map as sent
            continue
        fig, ax = plt.subplots(figsize=(3.2, 3.2))
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        t_s = (m["stamp_ns"] - run.t0_ns) / 1e9
        ax.set_title(f"t={t_s:.0f}s  alpha={m['alpha']:.3f}", fontsize=8)
        ax.axis("off")
        out.append((f"alpha {m['alpha']:.3f}", png(fig)))
    return out


def timelines(run: Run) -> bytes:
    t0 = run.t0_ns
    fig, axes = plt.subplots(5, 1, figsize=(8, 9), sharex=True)
    if run.cr:
        axes[0].plot(seconds(run.cr, t0), [m["cr_pct"] for m in run.cr], lw=0.8)
    if run.risk:
        rt = seconds(run.risk, t0)
        axes[0].step(rt, [m["cr_pct"] for m in run.risk], where="post", color="k", lw=1)
        axes[0].axhline(run.risk[0]["a_pct"], color="r", ls=":", lw=0.8, label="A")
        axes[1].step(rt, [m["w_cr"] for m in run.risk], where="post", label="w(CR)")
        axes[1].step(rt, [m["w_obs"] for m in run.risk], where="post", label="w(Obs)")
        axes[1].set_ylim(-1.05, 1.05)
        axes[2].step(rt, [m["min_dobs_cells"] for m in run.risk], where="post", label="min_dObs")
        axes[2].step(rt, [m["d_safe_cells"] for m in run.risk], where="post", label="d_safe")
        axes[3].step(rt, [m["ra"] for m in run.risk], where="post")
        axes[4].step(rt, [m["alpha"] for m in run.risk], where="post")
    for ax, label in zip(axes, ["CR (%)", "weights", "cells", "RA", "alpha"], strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("simulation time (s)")
    return png(fig)


def cr_error_scatter(run: Run) -> bytes | None:
    cr, err = cr_vs_error(run)
    if not len(cr):
        return None
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.scatter(err, cr, s=6, alpha=0.6)
    ax.set_xlabel("true position error of the fused state (m)")
    ax.set_ylabel("CR (%)")
    ax.grid(alpha=0.3)
    return png(fig)
