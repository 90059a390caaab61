"""Assemble the report's HTML: one file, images inlined, no network needed to open it."""

from __future__ import annotations

import base64
import html

from services.monitor.logfiles import alert_time
from usv.chart import Chart
from usv.report import figures
from usv.report.series import Run, cr_vs_error, points_on_land, table_iv, track_cells, true_cells


def _img(data: bytes, alt: str) -> str:
    b64 = base64.b64encode(data).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


def _fmt(v: object, nd: int = 3) -> str:
    if v is None:
        return "N/A"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return html.escape(str(v))


def build(run: Run, chart: Chart, title: str, map_times_s: list[float] | None = None) -> str:
    rows = table_iv(run.paths, t0_ns=run.t0_ns)  # the timelines' time axis, not raw stamps
    cr, err = cr_vs_error(run)
    # the true track when the run was simulated, else the fused one
    track, which = ((true_cells(run.truth, chart.geo), "true") if run.truth
                    else (track_cells(run.fused), "fused"))
    on_land = points_on_land(track, chart.free)
    arrived = bool(run.truth) and run.truth[-1].get("state") == "arrived"
    parts = [f"<!doctype html><meta charset=utf-8><title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;"
             "text-align:right}img{max-width:100%}</style>",
             f"<h1>{html.escape(title)}</h1>",
             f"<p>map <code>{html.escape(chart.map_id)}</code>; {len(run.paths)} plans, "
             f"{len(run.fused)} fused states, {len(run.cr)} CR values, {len(run.alerts)} alerts; "
             f"goal reached: <b>{'yes' if arrived else 'no'}</b>; {which} track points on land: "
             f"<b>{on_land}</b>.</p>",
             "<h2>Paths and track (as the paper's Fig. 10)</h2>",
             _img(figures.paths_on_chart(run, chart), "paths")]
    maps = figures.constrained_maps(run, times_s=map_times_s)
    if maps:
        parts.append("<h2>Constrained maps</h2><p>" + "".join(_img(b, a) for a, b in maps) + "</p>")
    parts += ["<h2>Risk timelines</h2>", _img(figures.timelines(run), "timelines"),
              "<h2>Plans (as the paper's Table IV)</h2><table><tr>"
              + "".join(f"<th>{h}</th>" for h in ("step", "t (s)", "reason", "CR %", "w(CR)",
                                                  "min_dObs", "d_safe", "w(Obs)", "RA", "α",
                                                  "length m"))
              + "</tr>"]
    for r in rows:
        parts.append("<tr>" + "".join(f"<td>{_fmt(r[k], nd)}</td>" for k, nd in (
            ("step", 0), ("t_s", 1), ("reason", 0), ("cr_pct", 2), ("w_cr", 4),
            ("min_dobs", 3), ("d_safe", 0), ("w_obs", 4), ("ra", 0), ("alpha", 4),
            ("length_m", 1))) + "</tr>")
    parts.append("</table>")
    scatter = figures.cr_error_scatter(run)
    if scatter:
        parts += ["<h2>Confidence rate against the true position error</h2>",
                  f"<p>{len(cr)} CR values; mean true error {err.mean():.2f} m.</p>",
                  _img(scatter, "cr vs error")]
    if run.alerts:
        parts.append("<h2>Alerts</h2><table><tr><th>t (s)</th><th>level</th><th>kind</th>"
                     "<th>reason</th></tr>")
        for a in run.alerts:
            # as `usv log summary` shows it ('none' for one raised before any sensor time;
            # from a receiver's clock it read -1.7e9 s)
            parts.append(f"<tr><td>{alert_time(a['stamp_ns'], run.t0_ns)}</td>"
                         f"<td>{_fmt(a['level'])}</td>"
                         f"<td>{_fmt(a['kind'])}</td><td style='text-align:left'>"
                         f"{_fmt(a['reason'])}</td></tr>")
        parts.append("</table>")
    return "\n".join(parts) + "\n"
