"""The planner's time base over its two input streams (fused, CR): which stamps are accepted,
which refused as behind or ahead, and when the time base restarts (pure; docs/planner.md,
*Time base*)."""

from __future__ import annotations

from enum import Enum


class Verdict(Enum):
    ACCEPTED = "accepted"
    BEHIND = "out of order"  # older than its stream's newest (beyond its tolerance)
    FUTURE = "future"  # further ahead of the newest accepted stamp than max_lead, unconfirmed
    REBASED = "rebased"  # accepted as the start of a new time base (the clock went back)


class TimeBase:
    """Stamps of ``streams`` judged against one time base, ``now``: the newest stamp accepted on
    any stream since the last re-base.

    - A message older than its own stream's newest accepted stamp by more than that stream's
      ``tolerance_ns`` is BEHIND. ``resync_after`` of them in a row (over all streams, nothing
      accepted between) restart the time base on the last one (REBASED): the source's clock went
      back for good (fusion's ``time: reset``), as fusion's and the monitor's resync_after.
    - A message more than ``max_lead_ns`` after ``now`` is FUTURE (0: never) unless it confirms
      the one refused so before it (within ``max_lead_ns`` of it, nothing accepted between):
      one bogus stamp far ahead cannot make every later message BEHIND, and after a real pause
      of fusion's output (a GPS-only boat's outage, every sensor silent, a restart) only its
      first message is refused. Both streams come from fusion's one clock, so the next message
      of either is evidence (fusion's own rule, about independent sensors, is another).
    """

    def __init__(self, tolerance_ns: dict[str, int], max_lead_ns: int, resync_after: int) -> None:
        self.tolerance_ns = tolerance_ns
        self.max_lead_ns = max_lead_ns
        self.resync_after = resync_after
        self.newest: dict[str, int] = {}  # per stream, accepted since the last re-base
        self.now: int | None = None
        self.jump_ns = 0  # the last re-base's step back: the new base minus the old (< 0)
        self._behind = 0  # consecutive BEHIND messages
        self._ahead: int | None = None  # the stamp refused as FUTURE since the last acceptance

    def judge(self, stream: str, stamp_ns: int) -> Verdict:
        newest = self.newest.get(stream)
        if newest is not None and stamp_ns < newest - self.tolerance_ns.get(stream, 0):
            self._behind += 1
            if self._behind >= self.resync_after:
                return self._rebase(stream, stamp_ns)
            return Verdict.BEHIND
        if self.now is not None and self.max_lead_ns > 0 and stamp_ns > self.now + self.max_lead_ns:
            ahead, self._ahead = self._ahead, stamp_ns
            if ahead is None or abs(stamp_ns - ahead) > self.max_lead_ns:
                return Verdict.FUTURE
        return self._accept(stream, stamp_ns)

    def _accept(self, stream: str, stamp_ns: int) -> Verdict:
        self.newest[stream] = max(stamp_ns, self.newest.get(stream, stamp_ns))
        self.now = max(stamp_ns, self.now if self.now is not None else stamp_ns)
        self._behind, self._ahead = 0, None
        return Verdict.ACCEPTED

    def _rebase(self, stream: str, stamp_ns: int) -> Verdict:
        # the other streams' newest stamps are on the old base: their next message starts anew
        self.jump_ns = stamp_ns - (self.now or 0)
        self.newest, self.now = {}, None
        self._accept(stream, stamp_ns)
        return Verdict.REBASED
