"""Text views of the shore tools, as pure functions of messages: the ``usv watch`` screen and
the ``usv status`` table. No Zenoh here."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from usv.shore.planfmt import RA_TEXT


@dataclass
class WatchState:
    """The latest message of each kind ``usv watch`` shows (message dicts as decoded)."""

    fused: dict | None = None
    cr: dict | None = None
    risk: dict | None = None
    path: dict | None = None
    alerts: list[dict] = field(default_factory=list)  # newest last
    max_alerts: int = 5

    def on(self, name: str, msg: dict) -> None:
        if name == "alerts":
            self.alerts = [*self.alerts, msg][-self.max_alerts:]
        else:
            setattr(self, name, msg)


def render_watch(s: WatchState) -> list[str]:
    f, cr, risk, path = s.fused, s.cr, s.risk, s.path
    out = []
    if f:
        hdg = "-" if f["heading_deg"] is None else f"{f['heading_deg']:.0f} deg"
        age = "-" if f["gps_age_s"] is None else f"{f['gps_age_s']:.1f} s"
        out.append(f"t {f['stamp_ns'] / 1e9:9.1f} s   position {f['lat_deg']:.6f},"
                   f"{f['lon_deg']:.6f}  cell ({f['cell_xy'][0]:.0f},{f['cell_xy'][1]:.0f})  "
                   f"{f['speed_mps']:.1f} m/s  heading {hdg}  GPS age {age}")
    else:
        out.append("position     waiting for usv/nav/fused")
    if cr:
        out.append(f"CR           {cr['cr_pct']:5.1f} %  ({cr['mode']})")
    else:
        out.append("CR           -")
    if risk:
        out.append(f"risk grade   RA {risk['ra']} ({RA_TEXT.get(risk['ra'], '?')})  "
                   f"alpha {risk['alpha']:.3f}  min d_obs {risk['min_dobs_cells']:.1f} / "
                   f"d_safe {risk['d_safe_cells']:.1f} cells")
    else:
        out.append("risk grade   -")
    if path:
        age = (f"{(f['stamp_ns'] - path['stamp_ns']) / 1e9:.0f} s old" if f else "")
        out.append(f"plan         #{path['plan_id']} ({path['reason']}) {path['length_m']:.0f} m "
                   f"{age}".rstrip())
    else:
        out.append("plan         -")
    out.append(f"alerts       {'none' if not s.alerts else ''}".rstrip())
    for a in reversed(s.alerts):
        out.append(f"  t {a['stamp_ns'] / 1e9:9.1f} s  {a['level']:<8} {a['kind']}: "
                   f"{a['reason']}")
    return out


@dataclass
class StatusRow:
    service: str
    alive: bool
    state: str  # from the latest health, "-" if none came
    uptime_s: float | None
    in_rate: float | None  # messages received per second, all kinds
    out_rate: float | None  # messages published per second, all kinds
    rejected: int
    reasons: list[tuple[str, int]]  # rejection reasons, most frequent first


def _total(counts: Mapping[str, int]) -> int:
    return int(sum(counts.values()))


def _rate(prev: dict | None, last: dict, what: str) -> float | None:
    """Messages/s from two heartbeats (their uptime difference), else the average since start."""
    if prev is not None:
        dt = last["uptime_s"] - prev["uptime_s"]
        if dt > 0:
            return max(0.0, (_total(last[what]) - _total(prev[what])) / dt)
    return _total(last[what]) / last["uptime_s"] if last["uptime_s"] > 0 else None


def status_rows(alive: Iterable[str], health: Mapping[str, Sequence[dict]]) -> list[StatusRow]:
    """One row per service seen by liveliness or health; ``health[name]`` is its heartbeats in
    arrival order (the last two are used)."""
    alive_set = set(alive)
    rows = []
    for name in sorted(alive_set | set(health)):
        beats = list(health.get(name, ()))
        if not beats:
            rows.append(StatusRow(name, name in alive_set, "-", None, None, None, 0, []))
            continue
        last, prev = beats[-1], (beats[-2] if len(beats) > 1 else None)
        reasons = sorted(last["rejected"].items(), key=lambda kv: (-kv[1], kv[0]))
        rows.append(StatusRow(name, name in alive_set, last["state"], last["uptime_s"],
                              _rate(prev, last, "received"), _rate(prev, last, "published"),
                              _total(last["rejected"]), reasons))
    return rows


def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def format_status(rows: Sequence[StatusRow], max_reasons: int = 2) -> str:
    if not rows:
        return "no service is alive and no health was received"
    head = ("service", "alive", "state", "up s", "in/s", "out/s", "rejected", "top reasons")
    table = [head]
    for r in rows:
        reasons = "; ".join(f"{k} x{n}" for k, n in r.reasons[:max_reasons])
        table.append((r.service, "yes" if r.alive else "NO", r.state, _num(r.uptime_s, ".0f"),
                      _num(r.in_rate, ".1f"), _num(r.out_rate, ".1f"), str(r.rejected),
                      reasons or "-"))
    widths = [max(len(row[i]) for row in table) for i in range(len(head) - 1)]
    lines = []
    for row in table:
        cells = [c.ljust(w) if i in (0, 1, 2) else c.rjust(w)
                 for i, (c, w) in enumerate(zip(row, widths, strict=False))]
        lines.append("  ".join([*cells, row[-1]]).rstrip())
    return "\n".join(lines)


def status_exit_code(rows: Sequence[StatusRow]) -> int:
    """0 when at least one service is alive and every live one reports running; 1 otherwise."""
    live = [r for r in rows if r.alive]
    return 0 if live and all(r.state == "running" for r in live) else 1


def details_of(health: Mapping[str, Sequence[dict]]) -> dict[str, Any]:
    """The latest service-specific details of each service (for ``usv status --json``)."""
    return {k: v[-1].get("details", {}) for k, v in health.items() if v}
