"""How far does the fusion filter say it can dead-reckon? Its own position and velocity sigma
(square roots of P's diagonal) after t seconds of IMU predicts without a fix, from the state a
run of 1 Hz fixes settled it in, per IMU rate. The numbers behind docs/fusion.md's note that
accel_noise_mps2 is per predict step, and behind the CR hold's argument in bench/RESULTS.md that
dead reckoning cannot keep a track apart from a 45 m jump for longer than about 40 s.

    python bench/fusion_dead_reckoning.py [--rates 50 100] [--at 30 50 60 85] [--accuracy 1.8]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.fusion.filter import PositionFilter  # noqa: E402
from services.fusion.settings import FusionSettings  # noqa: E402

NS = 1_000_000_000


def sigmas_after(rate_hz: int, at_s: list[float], accuracy_m: float, fs: FusionSettings,
                 settle_s: float = 120.0) -> list[tuple[float, float, float]]:
    """(t, position sigma per axis, velocity sigma per axis) at each ``at_s`` of dead reckoning
    after ``settle_s`` of fixes at 1 Hz (the vessel at rest: P does not depend on the motion)."""
    kf = PositionFilter()
    r = np.eye(2) * accuracy_m ** 2
    kf.init(np.zeros(2), r, np.zeros(2), fs.init_vel_std_mps)
    dt = NS // rate_hz
    for k in range(1, round(settle_s * rate_hz) + 1):
        kf.predict(dt, (0.0, 0.0), fs.accel_noise_mps2)
        if k % rate_hz == 0:
            kf.fix(np.zeros(2), r, 0.0)
    out = []
    done = 0
    for t in sorted(at_s):
        steps = round(t * rate_hz)
        for _ in range(steps - done):
            kf.predict(dt, (0.0, 0.0), fs.accel_noise_mps2)
        done = steps
        p = kf.P
        out.append((t, math.sqrt(p[0, 0]), math.sqrt(p[2, 2])))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rates", type=int, nargs="+", default=[50, 100], help="IMU rates, Hz")
    p.add_argument("--at", type=float, nargs="+", default=[30.0, 50.0, 60.0, 85.0],
                   help="seconds of dead reckoning")
    p.add_argument("--accuracy", type=float, default=1.8,
                   help="the fixes' 1-sigma per axis before the outage, m (the sim reports 1.8)")
    a = p.parse_args(argv)
    fs = FusionSettings()
    print(f"accel_noise_mps2 {fs.accel_noise_mps2} per predict step; fixes 1 Hz at "
          f"{a.accuracy} m before the outage")
    print(f"{'IMU Hz':>7}{'t s':>7}{'pos sigma m':>13}{'vel sigma m/s':>15}"
          f"{'gate m':>9}")
    for rate in a.rates:
        for t, sp, sv in sigmas_after(rate, a.at, a.accuracy, fs):
            gate = fs.gate_sigma * math.hypot(sp, a.accuracy)  # one axis: sqrt(P + R)
            print(f"{rate:>7}{t:>7.0f}{sp:>13.2f}{sv:>15.3f}{gate:>9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
