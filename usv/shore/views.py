"""Text views of the shore tools, as pure functions of messages: the ``usv watch`` screen and
the ``usv status`` table. No Zenoh here."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from schemas.registry import CR, FUSED
from usv.shore.planfmt import RA_TEXT

# A kind with a nominal rate is STALE after 3 of its periods without a message, never sooner
# than 1 s (a shore link's jitter): fused (10 Hz) 1 s, CR (1 Hz) 3 s. The screen is STALE when
# nothing at all came for the longest of these. Kinds sent on events have no such deadline.
STALE_PERIODS, MIN_STALE_S = 3.0, 1.0
STALE_AFTER_S = {t.name: max(STALE_PERIODS / t.rate_hz, MIN_STALE_S)
                 for t in (FUSED, CR) if t.rate_hz}
LINK_STALE_S = max(STALE_AFTER_S.values())


@dataclass
class WatchState:
    """The latest message of each kind ``usv watch`` shows (message dicts as decoded), and
    when each arrived on this computer (``time.monotonic()``, passed in: the views stay pure)."""

    fused: dict | None = None
    cr: dict | None = None
    risk: dict | None = None
    path: dict | None = None
    alerts: list[dict] = field(default_factory=list)  # newest last
    max_alerts: int = 5
    started: float = 0.0  # monotonic time the watch began
    arrived: dict[str, float] = field(default_factory=dict)  # kind -> monotonic arrival

    def on(self, name: str, msg: dict, at: float) -> None:
        self.arrived[name] = at
        if name == "alerts":  # [-0:] would keep them all
            self.alerts = [*self.alerts, msg][-self.max_alerts:] if self.max_alerts > 0 else []
        else:
            setattr(self, name, msg)


def _link_line(s: WatchState, now: float) -> str:
    """How long since anything arrived, in wall time here: the message stamps are sensor time
    on the vessel, and a link that went silent leaves them (and "GPS age") frozen."""
    if not s.arrived:
        return f"link         nothing received yet ({now - s.started:.1f} s, wall clock)"
    age = now - max(s.arrived.values())
    if age > LINK_STALE_S:
        return (f"link         STALE: no message for {age:.1f} s (wall clock); below: the last "
                f"received")
    return f"link         last message {age:.1f} s ago (wall clock)"


def _stale(s: WatchState, name: str, now: float) -> str:
    """`` STALE n s`` after a block whose kind is overdue, else nothing."""
    limit, at = STALE_AFTER_S.get(name), s.arrived.get(name)
    if limit is None or at is None or now - at <= limit:
        return ""
    return f"  STALE {now - at:.1f} s"


def render_watch(s: WatchState, now: float) -> list[str]:
    """The screen at monotonic time ``now``; every value but the link ages from the messages."""
    f, cr, risk, path = s.fused, s.cr, s.risk, s.path
    out = [_link_line(s, now)]
    if f:
        hdg = "-" if f["heading_deg"] is None else f"{f['heading_deg']:.0f} deg"
        age = "-" if f["gps_age_s"] is None else f"{f['gps_age_s']:.1f} s"
        out.append(f"t {f['stamp_ns'] / 1e9:9.1f} s   position {f['lat_deg']:.6f},"
                   f"{f['lon_deg']:.6f}  cell ({f['cell_xy'][0]:.0f},{f['cell_xy'][1]:.0f})  "
                   f"{f['speed_mps']:.1f} m/s  heading {hdg}  GPS age {age}"
                   f"{_stale(s, FUSED.name, now)}")
    else:
        out.append(f"position     waiting for {FUSED.key}")
    if cr:
        out.append(f"CR           {cr['cr_pct']:5.1f} %  ({cr['mode']}){_stale(s, CR.name, now)}")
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


# Why a shore user may see nothing: the ACL of ``usv shore-keys --strict-acl`` hides both.
NOTHING_SEEN = ("no service is alive and no health was received (vessel down, wrong --namespace, "
                "or a shore ACL made with --strict-acl)")


def format_status(rows: Sequence[StatusRow], max_reasons: int = 2) -> str:
    if not rows:
        return NOTHING_SEEN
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
