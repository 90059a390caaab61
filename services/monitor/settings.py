"""Settings of the monitor service; each field's comment is its documentation."""

from __future__ import annotations

from dataclasses import dataclass, field

from usv.settings import require, require_in


@dataclass
class MonitorSettings:
    # Folder the MCAP files go to (created if missing). `usv up` sets USV_MONITOR_LOG_DIR.
    log_dir: str = "logs"
    # File name prefix: <prefix>_<UTC start YYYYmmddTHHMMSSZ>_<pid>_<part>.mcap
    file_prefix: str = "usv"
    # Start a new file when the current one reaches this many MiB on disk.
    rotate_size_mib: float = 256.0
    # Start a new file after this many wall-clock seconds of recording (0: never by time).
    rotate_duration_s: float = 3600.0
    # Every message is on disk (its chunk closed, written, fsynced) within this many wall-clock
    # seconds of its receipt: the most a SIGKILL or power cut can lose. Must be <= 1.
    flush_period_s: float = 1.0
    # fsync the file at every flush, so a power cut loses no more than a SIGKILL does.
    fsync: bool = True
    # Chunk size before compression, KiB; a chunk is also closed at every flush.
    chunk_kib: int = 1024
    # Chunk compression: lz4 (fast), zstd (needs the zstandard package) or none.
    compression: str = "lz4"
    # Keys to record, as registry keys or Zenoh key expressions relative to the namespace;
    # empty: every published key (schemas/registry.py PUBLISHED).
    include: list[str] = field(default_factory=list)
    # Keys not to record (key expressions, relative to the namespace), e.g. usv/sensors/imu.
    exclude: list[str] = field(default_factory=list)
    # Write the Foxglove well-known channels (/foxglove/...) derived from our messages.
    foxglove: bool = True
    # Most often a foxglove.GeoJSON vessel marker is written, per second of sensor time (0: none).
    vessel_marker_hz: float = 2.0
    # Seconds to wait before trying to open a new file after a write error (full disk,
    # unwritable folder), wall clock.
    retry_s: float = 5.0
    # Messages buffered between Zenoh and the writer before new ones are dropped (counted).
    queue_max: int = 1_000_000

    # --- alerts ---
    # Tolerant value A of the confidence rate, percent (Table III): CR below it raises low_cr.
    cr_tolerant_pct: float = 75.0
    # CR must climb back to A + this before low_cr is cleared, percent (stops chatter).
    cr_hysteresis_pct: float = 2.0
    # ...and stay there this long in sensor time, seconds (0: at once): a CR dipping below A at
    # every other fix (multipath near land) is one low_cr episode, not an alert pair per fix.
    cr_clear_s: float = 30.0
    # No nav/fused for this long in sensor time (newest sensor stamp - newest fused stamp): stale.
    stale_fused_s: float = 5.0
    # No plan/path for this long in sensor time: stale.
    stale_plan_s: float = 60.0
    # No sensor message at all for this many wall-clock seconds: stale (total silence).
    silence_s: float = 5.0
    # The same limit before the first sensor message: a vessel starting up is quiet for a while
    # (in lockstep the simulation waits for the planner's kernels; a receiver for its first fix).
    startup_silence_s: float = 30.0
    # At most one rejections alert per service per this many wall-clock seconds.
    rejection_alert_interval_s: float = 10.0
    # This many sensor messages in a row more than stale_fused_s behind sensor time re-base it
    # (a sensor clock reset; fusion's resync_after); 0: never.
    resync_after: int = 50

    def __post_init__(self) -> None:
        require(self, "positive", (
            "rotate_size_mib", "flush_period_s", "retry_s", "stale_fused_s", "stale_plan_s",
            "silence_s", "startup_silence_s"))
        require(self, "non-negative", (
            "rotate_duration_s", "vessel_marker_hz", "cr_hysteresis_pct", "cr_clear_s",
            "rejection_alert_interval_s"))
        require(self, "count", ("chunk_kib", "queue_max"))
        require(self, "whole", ("resync_after",))
        require_in(self, ("cr_tolerant_pct",), 0.0, 100.0)
