"""When a receiver's clock jumps: the rule the NMEA and gpsd decoders share (docs/sensors.md,
*Stamping rule*). Fix stamps must increase; a fix behind the last one is refused, unless it is
the ``fixes``-th in a row behind it, each at most ``gap_ns`` after the one before: a receiver
running on normally after one wrong date or time. Then the last fix was the odd one out, and
the stamps start again from here. ``JumpCheck``: a time that moved more than TIME_JUMP_S more
or less than its receive time is off the time base until a later cycle confirms it.
Pure: stamps in, a verdict out.
"""

from __future__ import annotations

import datetime as dt

REANCHOR_FIXES = 5
REANCHOR_GAP_NS = 60 * 10**9
CYCLE_TOLERANCE_S = 0.01  # times of day closer than this are one cycle (gpsd's 10 ms)
# a timed sentence whose time moved this much more or less than its receive time since the
# time base's last sentence is off it: a jump, taken only once a later cycle confirms it
TIME_JUMP_S = 5.0


def iso(ns: int) -> str:
    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).isoformat(timespec="milliseconds")


class JumpCheck:
    """Is a receiver time on the time base, judged by its receive time? Shared by the NMEA
    decoder (its timed sentences) and the gpsd decoder (its TPVs)."""

    def __init__(self) -> None:
        self._jump: tuple[int, float] | None = None  # (stamp ns, receive s) off the time base
        self.count = 0  # times off the time base (a jump, or one confirming it)

    def check(self, ref: tuple[int, float] | None, ns: int, recv_s: float
              ) -> tuple[str | None, bool]:
        """(None, False) if a time ``ns`` received at ``recv_s`` is on the time base ``ref``
        (stamp ns, receive s of its last time: ``ns`` moved as the receive time did since,
        within TIME_JUMP_S); (None, True) if it confirms a jump (a later cycle on the time of
        the one that jumped: the time base moves to it); else (why it is off, False).
        One cycle of a receiver an hour off is then dropped, and neither its fix nor the
        headings after it are stamped an hour away (fusion would take them for a time gap)."""
        if ref is None:
            return None, False
        off_s = (ns - ref[0]) / 1e9 - (recv_s - ref[1])
        if abs(off_s) <= TIME_JUMP_S:
            self._jump = None
            return None, False
        j = self._jump
        if j is not None and (ns - j[0]) / 1e9 > CYCLE_TOLERANCE_S and abs(
                (ns - j[0]) / 1e9 - (recv_s - j[1])) <= TIME_JUMP_S:
            self._jump = None  # a second cycle on the new time: the receiver's time moved
            self.count += 1
            return None, True
        if j is None or abs((ns - j[0]) / 1e9) > CYCLE_TOLERANCE_S:
            self._jump = (ns, recv_s)
            self.count += 1
        return f"{off_s:+.1f} s off the receive clock since {iso(ref[0])}", False


class Reanchor:
    def __init__(self, fixes: int = REANCHOR_FIXES, gap_ns: int = REANCHOR_GAP_NS) -> None:
        self.fixes, self.gap_ns = fixes, gap_ns
        self._run: list[int] = []  # stamps of the consecutive fixes behind the last fix
        self.count = 0  # re-anchorings so far

    def confirmed(self) -> None:
        """The caller knows the time base moved (the NMEA decoder's confirmed time jump): the
        stamps start again from here at once."""
        self._run.clear()
        self.count += 1

    def ahead(self) -> None:
        """A fix after the last one: any run behind it is over."""
        self._run.clear()

    def behind(self, ns: int) -> bool:
        """A fix stamped ``ns`` is behind the last one: True if the stamps re-anchor on it."""
        run = self._run
        if run and not 0 < ns - run[-1] <= self.gap_ns:
            run.clear()
        run.append(ns)
        if len(run) < self.fixes:
            return False
        run.clear()
        self.count += 1
        return True
