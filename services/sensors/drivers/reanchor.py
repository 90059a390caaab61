"""When a receiver's clock jumps: the rule the NMEA and gpsd decoders share (docs/sensors.md,
*Stamping rule*). Fix stamps must increase; a fix behind the last one is refused, unless it is
the ``fixes``-th in a row behind it, each at most ``gap_ns`` after the one before: a receiver
running on normally after one wrong date or time. Then the last fix was the odd one out, and
the stamps start again from here. Pure: stamps in, a verdict out.
"""

from __future__ import annotations

REANCHOR_FIXES = 5
REANCHOR_GAP_NS = 60 * 10**9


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
