"""A real NMEA-only boat (B&G Zeus² log, 1 Hz GGA, 10 Hz HDG, no IMU) through fusion: the fused
track follows the fixes and is smoother than them."""

from __future__ import annotations

import numpy as np
from nmea_log import read

from schemas.registry import COMPASS, FUSED, GPS
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv.geo import GeoReference


def _second_difference(track: np.ndarray) -> float:
    """Mean size of the second difference: a straight, steady track scores 0."""
    return float(np.mean(np.linalg.norm(track[2:] - 2 * track[1:-1] + track[:-2], axis=1)))


def test_bundg_zeus_log_fused_track_is_smoother(shared) -> None:
    msgs = read(shared / "data/nmea/bundg_zeus_9.log")
    fixes = [m for t, m in msgs if t is GPS]
    assert len(fixes) > 100 and sum(t is COMPASS for t, _ in msgs) > 1000
    geo = GeoReference(500, 500, 4.0, fixes[0]["lat_deg"], fixes[0]["lon_deg"])
    eng = FusionEngine(FusionSettings(), geo)
    fused_at_fix: dict[int, np.ndarray] = {}
    n_fused = 0
    for topic, msg in msgs:
        for out_topic, out in eng.handle(topic, msg):
            if out_topic is FUSED:
                n_fused += 1
                if topic is GPS:
                    fused_at_fix[out["stamp_ns"]] = np.array([out["east_m"], out["north_m"]])
    assert not eng.rejected, eng.rejected
    assert eng.details()["mode"] == "cv"
    raw = np.array([geo.latlon_to_en(f["lat_deg"], f["lon_deg"]) for f in fixes])
    fused = np.array([fused_at_fix[f["stamp_ns"]] for f in fixes])
    assert n_fused > 8 * len(fixes)  # 10 Hz output from the compass-driven CV prediction
    # skip the filter's first seconds (velocity unknown at start)
    raw_sd, fused_sd = _second_difference(raw[10:]), _second_difference(fused[10:])
    rms_gap = float(np.sqrt(np.mean(np.sum((fused[10:] - raw[10:]) ** 2, axis=1))))
    print(f"second difference raw {raw_sd:.3f} m, fused {fused_sd:.3f} m; "
          f"fused-raw RMS {rms_gap:.2f} m")
    assert fused_sd < 0.7 * raw_sd
    assert rms_gap < 3.0  # smoother, not detached from the fixes
