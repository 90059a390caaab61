"""Settings of the fusion service; each field's comment is its documentation (docs/fusion.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from usv.settings import require, require_in

DISPATCH = ("gps_inline", "inbox", "callback")  # the service's dispatch modes (see `dispatch`)

# Defaults of the CR settings left None, per cr_profile (docs/fusion.md, "CR profiles").
CR_PROFILES: dict[str, dict[str, float | bool | None]] = {
    # METHOD §2 exactly (outage_k None: the same k as eq. 8)
    "paper": {"cr_k": 1.0, "cr_reset_hold_s": 0.0, "cr_hold_after_outage": False,
              "cr_release_on_return": False, "cr_window_s": 0.0, "outage_k": None,
              "cr_hold_needs_step": False, "cr_step_hold_to_return": False,
              "cr_release_by_step": False, "cr_scatter_pct": 0.0,
              "cr_tolerance_m": 0.0, "cr_offset_pct": 0.0},
    # k: Rayleigh 90 % quantile, sqrt(-2 ln(1 - 0.9)); hold and window: docs/fusion.md
    "calibrated": {"cr_k": math.sqrt(-2.0 * math.log(0.1)), "cr_reset_hold_s": 60.0,
                   "cr_hold_after_outage": False, "cr_release_on_return": True,
                   "cr_window_s": 5.0, "outage_k": 1.0,
                   "cr_hold_needs_step": False, "cr_step_hold_to_return": False,
                   "cr_release_by_step": True, "cr_scatter_pct": 10.0,
                   "cr_tolerance_m": 5.0, "cr_offset_pct": 20.0},
}


@dataclass
class FusionSettings:
    # Chart whose georeference is the datum of east/north and of grid cells: "default" (the
    # project's harbour) or a path to a chart image with its .json sidecar.
    chart: str = "default"

    # --- measurement noise R (METHOD §1) ---
    # GPS position noise, 1-sigma per axis, metres: R = gps_std_m² I when the fix gives no accuracy
    # (or use_fix_accuracy is false).
    gps_std_m: float = 2.5
    # Take R from each fix's accuracy_m (1-sigma per axis) when the receiver reports it.
    use_fix_accuracy: bool = True
    # Reported accuracies below this are raised to it (a receiver claiming millimetres), metres.
    min_accuracy_m: float = 0.05
    # Fixes reporting an accuracy above this are rejected (counted), metres.
    max_accuracy_m: float = 100.0

    # --- process noise Q = sigma_a² B Bᵀ (white acceleration noise through METHOD §1's B) ---
    # Error of the IMU's horizontal acceleration once rotated, 1-sigma, m/s²: Q when predicting
    # with IMU input. Per sample, so what it allows per second scales with the IMU period (the
    # velocity sigma grows as sigma_a * sqrt(T * dt): 0.49 m/s after 60 s at 50 Hz, 0.35 at
    # 100 Hz); chosen at 50 Hz: retune for another rate, or add process_noise_per_s. 0.45, not
    # 0.3: less overconfident, and a smaller fused error on all ten CR scenarios (RESULTS.md).
    accel_noise_mps2: float = 0.45
    # Unmodelled acceleration of the constant-velocity model (no IMU, or IMU unusable), m/s².
    cv_accel_noise_mps2: float = 0.15
    # Extra process noise as a spectral density Qs, added as Q += dt * Qs (robot_localization's
    # process_noise_covariance convention) for any Q beyond sigma_a's: 4 numbers (the diagonal,
    # state order east m²/s, north m²/s, v_east (m/s)²/s, v_north (m/s)²/s) or 16 (the symmetric
    # positive semi-definite matrix, row-major). None: METHOD §1's Q alone.
    process_noise_per_s: list[float] | None = None
    # Velocity uncertainty at initialisation (from the first fix), 1-sigma per axis, m/s.
    init_vel_std_mps: float = 2.0
    # A fix's speed above this is not taken as the initial velocity (counted, gps: speed), m/s.
    max_speed_mps: float = 30.0

    # --- innovation gate (robot_localization / ArduPilot style) ---
    # Mahalanobis distance above which a fix is rejected, sigmas; 0 or negative: gate off (a
    # distance that is not a number is gated all the same).
    gate_sigma: float = 5.0
    # After this many consecutive gated fixes the filter is re-anchored on the fix (ArduPilot's
    # reset to GPS): a real, persistent position jump must not be ignored forever. At least 1.
    gate_reset_after: int = 5
    # Whether a gate reset whose refused fixes began after a GPS outage (the first more than
    # the outage threshold, outage_after_s or more, after the last fused fix) restarts the
    # velocity from the fix's speed and course too (when it has them, the speed at most
    # max_speed_mps), not only the position: the dead-reckoned velocity is what drifted the
    # position off, and kept would drift it off again.
    reset_velocity_after_outage: bool = True

    # --- confidence rate (METHOD §2; reconstruction, all configurable) ---
    # Which defaults the CR settings left unset (None) take (docs/fusion.md, "CR profiles"):
    # "paper": METHOD §2 exactly (k = 1, no hold, no smoothing); "calibrated" (default): k from
    # the Rayleigh quantile, the gate-reset hold and the short smoothing window.
    cr_profile: str = "calibrated"
    # k of eq. (8): RE(i, j) = j * k * s_i. None: from cr_profile (paper 1; calibrated 2.146 =
    # sqrt(-2 ln 0.1), so a consistent filter's fix grades "good" on ΔS(1) 90 % of the time).
    cr_k: float | None = None
    # After a gate reset (re-anchoring on a fix the gate refused gate_reset_after times), the CR
    # is held at most at cr_worst_pct for this long, sensor seconds: the reset itself says the
    # track and the GPS disagreed and nothing in the filter can tell which was right; 0: off.
    # None: from cr_profile (paper 0; calibrated 60).
    cr_reset_hold_s: float | None = None
    # Whether a gate reset whose refused fixes began after a GPS outage (the first more than
    # the outage threshold after the last fused fix: the returning GPS correcting dead reckoning,
    # already reported by the outage CR) starts the hold too. None: from cr_profile (paper: no
    # hold at all; calibrated false).
    cr_hold_after_outage: bool | None = None
    # Whether a gate reset back onto the track a hold-starting reset left ends the holds since
    # (restoring the one before) instead of starting one: its shift (fix minus prediction)
    # cancels the sum of the shifts of the resets since, within gate_sigma of their summed
    # innovation covariances; the fixes came back, so that track was right and the fixes
    # between were the anomaly (docs/fusion.md). None: from cr_profile (paper false: no hold;
    # calibrated true).
    cr_release_on_return: bool | None = None
    # How long gate resets are kept for that, sensor seconds: a policy bounding how long the
    # track before a hold-starting reset is taken as the right one (docs/fusion.md).
    cr_return_window_s: float = 300.0
    # Whether a gate reset starts the hold only when a fix of its refused run stepped: moved
    # from the fix before it more than the filter's velocity explains, beyond gate_sigma of both
    # fixes' R and the velocity's spread. Fixes that crept away instead mean the filter drifted
    # (a compass error, a multipath excursion it followed) and the reset mended it. None: from
    # cr_profile (false in both).
    cr_hold_needs_step: bool | None = None
    # Whether a hold started by a step lasts until the fixes step back (cr_release_on_return)
    # or cr_return_window_s runs out, instead of cr_reset_hold_s: nothing the filter sees says
    # which of the two tracks is right until then (docs/fusion.md). None: from cr_profile
    # (false in both).
    cr_step_hold_to_return: bool | None = None
    # Whether cr_release_on_return compares the refused runs' fix-to-fix steps rather than the
    # resets' shifts (fix minus prediction), and also tests accepted fixes: a step holds the
    # GPS's jump alone, a shift also the filter's drift since (docs/fusion.md). None: from
    # cr_profile (paper false; calibrated true).
    cr_release_by_step: bool | None = None
    # The published CR of a fix is the mean of the per-fix METHOD §2 CRs of the fixes in the last
    # this many sensor seconds (the current one included); 0: off (each fix's own CR).
    # None: from cr_profile (paper 0; calibrated 5).
    cr_window_s: float | None = None
    # The fixes' scatter (docs/fusion.md): the CR is capped at 100 less this many points for each
    # unit of the scatter ratio above cr_scatter_free (the ratio of what the fixes moved over
    # cr_scatter_lag_s that their own speed and course do not explain, over the last
    # cr_scatter_window_s, or 3 fix periods if longer, to what their reported accuracy allows);
    # 0: off. None: from cr_profile (paper 0; calibrated 10).
    cr_scatter_pct: float | None = None
    cr_scatter_free: float = 0.5
    cr_scatter_lag_s: float = 5.0
    cr_scatter_window_s: float = 10.0
    # 1-sigma per axis of a fix's velocity (speed and course over ground), m/s: its integral over
    # the lag is part of what the fixes may scatter by (an RTK receiver's 2 cm fixes would
    # otherwise be judged against its Doppler's noise).
    cr_scatter_speed_std_mps: float = 0.1
    # The estimate's own spread (docs/fusion.md): the CR is capped at the probability (percent)
    # that its position error, by its covariance, is within this many metres horizontally (not
    # below cr_worst_pct); 0: off. None: from cr_profile (paper 0; calibrated 5, about twice a
    # healthy GPS fix's horizontal error).
    cr_tolerance_m: float | None = None
    # ...with the estimate's spread taken as at least this fraction of the last fused fix's
    # reported 1-sigma: the filter's own σ at 1 Hz is 0.28-0.47 of it, and shrinks at faster
    # rates as if the fixes' errors were independent, which they rarely are (docs/fusion.md).
    cr_spread_floor: float = 1.0 / 3.0
    # The estimate's offset from its fixes' level (docs/fusion.md): the CR is capped at 100 less
    # this many points for each cr_tolerance_m of distance between the estimate and where its
    # fixes, carried along their own speed and course, have been: their mean over their run,
    # exponential with time constant cr_offset_window_s once the run is that old (a bias b of
    # their velocity shows as an offset of b x cr_offset_window_s). A run breaks at a gap beyond
    # the outage threshold or a step beyond gate_sigma (gate_sigma <= 0: at a gap only). 0: off,
    # as is cr_tolerance_m = 0. None: from cr_profile (paper 0; calibrated 20).
    cr_offset_pct: float | None = None
    # 60 s: the velocity's errors enter the level as a random walk over the window, and a bias as
    # b x window; 120 s ranks the simulated scenarios up to 0.013 better and gives up twice as
    # much to either (bench/RESULTS.md, nineteenth session).
    cr_offset_window_s: float = 60.0
    # ...from fixes at least this fast only (a slower one is left out of the level, so a vessel
    # that stops for longer than the outage threshold breaks its run): below it a receiver's
    # course, and so its velocity, is mostly noise that the level would integrate, m/s.
    cr_offset_min_speed_mps: float = 0.5
    # Weights w_i of CR(1..3); normalised to sum 1.
    cr_weights: list[float] = field(default_factory=lambda: [1 / 3, 1 / 3, 1 / 3])
    # Fig. 5 bands: CR at RE(i,1) (= min(re_g) of Table III), at RE(i,2), and the flat worst
    # value (= max(re_f) of Table III), percent.
    cr_good_min_pct: float = 95.0
    cr_normal_min_pct: float = 70.0
    cr_worst_pct: float = 20.0
    # GPS outage: after this long (sensor time) without a fix, CR is re-published in "outage"
    # mode, decaying with the predicted covariance (docs/fusion.md), seconds; also what
    # "after an outage" means to the step, scatter and reset rules. Above a 1 Hz receiver's
    # period plus its latency (fixes arrive up to 0.9 s late on the Zeus² log). The least
    # threshold: a slower receiver raises it (outage_period_factor).
    outage_after_s: float = 2.5
    # The outage threshold in force is max(outage_after_s, this x the median of the last
    # outage_period_intervals intervals between fixes' stamps, once there are 3), so a receiver
    # slower than 1 Hz (0.2 Hz: 7.5 s) does not have every fix come "after an outage" (the CR
    # saw-toothing between fixes, the step and scatter rules never running). Once a period is
    # known, an interval longer than this x the period (a lost fix, an outage) is left out. At
    # 1 Hz and faster it stays outage_after_s (up to a median of outage_after_s / this). 0: off.
    outage_period_factor: float = 1.5
    # How many of the latest intervals between fixes the median is taken over; at least 1.
    outage_period_intervals: int = 9
    # Whose spread scales the outage boundaries RE(1, j): "measurement" (σ of the last fix's R)
    # or "fused" (σ of the fused covariance after the last fix: falls sooner; the default, see
    # bench/RESULTS.md).
    outage_reference: str = "fused"
    # k of the outage boundaries RE(1, j) = j * k * σ(Σref). None: from cr_profile (paper: cr_k,
    # as METHOD has one k; calibrated 1: the outage rule grades a 1-sigma spread, not a sample of
    # the Rayleigh distribution that cr_k's quantile is chosen for).
    outage_k: float | None = None
    # Period of outage-mode CR messages, sensor seconds.
    outage_cr_period_s: float = 1.0

    # --- time base and bad input ---
    # Messages up to this much older than the newest processed one are fused in time order by
    # rewinding to a checkpoint and replaying; older ones are rejected (counted), sensor seconds.
    # An NMEA receiver's fix is complete only when its cycle ends: on the B&G Zeus² log fixes
    # arrive 0.6-0.9 s after their own time, behind the headings; 1.5 s covers a 1 Hz cycle.
    reorder_window_s: float = 1.5
    # A message stamped more than this ahead of the newest stamp of every other topic accepted
    # since this topic's last accepted message is rejected (<topic>: future), so one sensor whose
    # clock runs ahead cannot make the correct ones late; sensor seconds, 0: off. Must exceed a
    # sensor's period plus another's latency (Zeus² log: 0.1 s compass period + 0.9 s fix).
    max_lead_s: float = 2.0
    # This many consecutive too-old messages mean the sensors' clock was reset: the filter is
    # restarted on the new time base (counted). At least 1.
    resync_after: int = 50
    # A gap in sensor time longer than this (no message at all) restarts the filter from the next
    # fix instead of predicting across it, seconds (> 0; inf: never).
    reinit_gap_s: float = 30.0
    # No IMU sample for this long: predict with the constant-velocity model, sensor seconds.
    imu_timeout_s: float = 0.5
    # No compass heading for this long: the heading is stale; the course from the fused velocity
    # replaces it when fast enough, else IMU samples cannot be rotated (CV model), sensor seconds.
    compass_timeout_s: float = 2.0
    # Minimum fused speed for the velocity's course to stand in for a silent compass, m/s.
    min_course_speed_mps: float = 0.5
    # A fix repeating the last fix's latitude and longitude exactly, when the fixes' own speed
    # and course (Doppler) say the vessel moved this far since that position first came, is
    # rejected (gps: frozen) until the position changes: the receiver's position output stuck
    # while its Doppler did not. Above the position's resolution, the step of its last digit
    # (NMEA with 4 decimals of a minute: 0.19 m; 3: 1.9 m; 2: 18 m, where 25 m would do);
    # metres, 0: off. Fixes without speed and course are never refused.
    frozen_after_m: float = 5.0
    # Only fixes at least this fast count towards frozen_after_m; a slower one starts the sum
    # afresh (a boat at its mooring: Doppler noise, surging), m/s.
    frozen_min_speed_mps: float = 0.5
    # Horizontal specific force above this is not a boat's: the IMU sample is rejected, m/s².
    max_accel_mps2: float = 30.0
    # Magnetic variation applied to magnetic headings that do not carry their own, degrees east,
    # within ±180.
    magnetic_variation_deg: float = 0.0

    # --- output ---
    # usv/nav/fused rate between fixes (every fix is published at once as well), sensor Hz;
    # at most 1000.
    fused_rate_hz: float = 10.0
    # Name put in the "source" field of published messages.
    source: str = "fusion"
    # Where messages are handled, always in arrival order: "gps_inline" (a GPS fix on Zenoh's
    # delivering thread, after the messages queued ahead of it, when the main thread is idle and
    # at most 32 are queued; everything else queued to the main thread: no hand-off on the
    # GPS -> fused path, and the IMU stream holds up Zenoh's reading only for the samples a fix
    # waits for anyway), "inbox" (all queued to the main thread, the foundation's pattern) or
    # "callback" (all on Zenoh's thread). Latencies of each: bench/RESULTS.md.
    dispatch: str = "gps_inline"
    # Python's GIL switch interval in the service process (sys.setswitchinterval), wall seconds:
    # bounds how long a fix waits for the GIL behind the loop (Python's default is 0.005).
    switch_interval_s: float = 0.0005

    def __post_init__(self) -> None:
        if len(self.cr_weights) != 3 or any(
                not (math.isfinite(w) and w >= 0) for w in self.cr_weights) or not (
                sum(self.cr_weights) > 0):
            raise ValueError("cr_weights: three finite non-negative numbers, not all zero")
        total = sum(self.cr_weights)
        self.cr_weights = [w / total for w in self.cr_weights]
        if not 0 <= self.cr_worst_pct <= self.cr_normal_min_pct <= self.cr_good_min_pct <= 100:
            raise ValueError("need 0 <= cr_worst_pct <= cr_normal_min_pct <= cr_good_min_pct"
                             " <= 100")
        if self.cr_profile not in CR_PROFILES:
            raise ValueError(f"cr_profile: one of {sorted(CR_PROFILES)}")
        for name, v in CR_PROFILES[self.cr_profile].items():
            if getattr(self, name) is None:
                setattr(self, name, v)
        if self.outage_k is None:
            self.outage_k = self.cr_k
        if self.dispatch not in DISPATCH:
            raise ValueError(f"dispatch: one of {', '.join(DISPATCH)}")
        if self.outage_reference not in ("measurement", "fused"):
            raise ValueError("outage_reference: 'measurement' or 'fused'")
        self._check_process_noise()
        require(self, "positive", (
            "gps_std_m", "min_accuracy_m", "max_accuracy_m", "init_vel_std_mps", "max_speed_mps",
            "cr_k", "outage_k", "outage_cr_period_s", "switch_interval_s",
            "cr_scatter_lag_s", "cr_scatter_window_s", "cr_offset_window_s", "max_accel_mps2"))
        require(self, "non-negative", (
            "accel_noise_mps2", "cv_accel_noise_mps2", "reorder_window_s", "max_lead_s",
            "imu_timeout_s", "compass_timeout_s", "outage_after_s", "outage_period_factor",
            "min_course_speed_mps", "frozen_after_m", "frozen_min_speed_mps", "cr_scatter_pct",
            "cr_offset_min_speed_mps",
            "cr_scatter_free", "cr_tolerance_m", "cr_scatter_speed_std_mps", "cr_spread_floor",
            "cr_reset_hold_s", "cr_window_s", "cr_return_window_s", "cr_offset_pct"))
        require(self, "count", ("resync_after", "gate_reset_after"))  # 0: act on every message
        require(self, "count", ("outage_period_intervals",))
        require_in(self, ("magnetic_variation_deg",), -180.0, 180.0)
        require_in(self, ("fused_rate_hz",), 0.0, 1000.0, low_open=True)  # a period of >= 1 ms
        require_in(self, ("reinit_gap_s",), 0.0, math.inf, low_open=True)  # inf: never
        if self.min_accuracy_m > self.max_accuracy_m:
            raise ValueError(f"min_accuracy_m ({self.min_accuracy_m}) must not exceed "
                             f"max_accuracy_m ({self.max_accuracy_m})")
        if not math.isfinite(self.gate_sigma):  # NaN would pass every fix (d > NaN is False)
            raise ValueError(f"gate_sigma must be a number (<= 0: gate off), got "
                             f"{self.gate_sigma!r}")

    def _check_process_noise(self) -> None:
        q = self.process_noise_per_s
        if q is None:
            return
        if len(q) not in (4, 16) or not all(math.isfinite(v) for v in q):
            raise ValueError("process_noise_per_s: 4 (diagonal) or 16 (4x4 row-major) finite "
                             "numbers")
        m = np.diag(q) if len(q) == 4 else np.array(q, dtype=float).reshape(4, 4)
        if not np.allclose(m, m.T, rtol=0, atol=1e-12):
            raise ValueError("process_noise_per_s: the matrix must be symmetric")
        if np.linalg.eigvalsh(m).min() < -1e-12:
            raise ValueError("process_noise_per_s: the matrix must be positive semi-definite")
        self.process_noise_per_s = [float(v) for v in m.reshape(-1)]

    def q_density(self) -> tuple[float, ...] | None:
        """Qs as 16 numbers, row-major (None: none)."""
        q = self.process_noise_per_s
        return None if q is None else tuple(q)
