"""``usv watch`` over a real router when the vessel falls silent: one nav_fused, then nothing.
It showed the old values as current ("GPS age 0.0 s") for as long as it ran."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from schemas.registry import FUSED, example
from usv import procs
from usv.bus import Bus
from usv.session import ZenohSettings, open_session


def test_watch_says_the_data_stopped(router: str) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("USV_")}
    watch = subprocess.Popen(
        [sys.executable, "-m", "usv", "watch", "-e", router, "--period", "0.5",
         "--duration", "9"], env={**env, "PYTHONPATH": str(procs.ROOT)},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with open_session(ZenohSettings(connect=[router])) as vessel:
        bus = Bus(vessel, "", "fusion")
        pub = bus.publisher(FUSED)
        time.sleep(3.5)  # the watch has started and subscribed (about 1 s)
        pub.put({**example("nav_fused"), "stamp_ns": 123 * 10**9, "gps_age_s": 0.0})
        bus.close()
    out, err = watch.communicate(timeout=30)
    assert watch.returncode == 0, err
    blocks = [b for b in out.split("\n\n") if b.strip()]
    shown = [b for b in blocks if "position 50.3574" in b]
    assert shown, out
    assert "STALE" not in shown[0] and "link         last message" in shown[0], out
    last = blocks[-1]  # about 5 s after the only message
    assert "GPS age 0.0 s  STALE" in last, last
    assert "link         STALE: no message for" in last, last
