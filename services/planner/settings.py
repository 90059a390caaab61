"""Settings of the planner service; each field's comment is its documentation."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.registry import load_schema
from usv.settings import require, require_in

# the largest side a constrained_map image may have (its schema's bound)
MAP_SIDE_LIMIT = load_schema("constrained_map")["properties"]["width"]["maximum"]


@dataclass
class PlannerSettings:
    # Chart: "default" (the generated harbour) or an image path with a .json sidecar beside it.
    chart: str = "default"
    # Goal as grid cell (x, y); empty: lat/lon below, else the sidecar's default/paper goal.
    goal_cell: list[float] = field(default_factory=list)
    goal_lat_deg: float | None = None  # goal latitude, degrees (with goal_lon_deg)
    goal_lon_deg: float | None = None  # goal longitude, degrees
    heuristic_lambda: float = 1.0  # FM* heuristic weight lambda in [0, 1] (METHOD §5)
    a_pct: float = 75.0  # tolerant value A of the CR, percent (Table III)
    d_safe_far_cells: float = 40.0  # d_safe far from the goal, cells (Table III)
    d_safe_near_cells: float = 10.0  # d_safe near the goal, cells (Table III)
    near_goal_radius_cells: float = 50.0  # within this of the goal the near d_safe applies (ours)
    to_obs: float = 0.5  # threshold To_Obs on w(Obs) (Table III)
    to_cr: float = 0.5  # threshold To_CR on w(CR) (Table III)
    alpha_small: float = 0.5  # alpha of risk grade II (Table III)
    alpha_large: float = 0.8  # alpha of risk grade III (Table III)
    # D̂ = D / d_ref: "max" (d_ref = max(D), as FM² does) or "fixed_m" (d_ref = ref_distance_m).
    normalisation: str = "max"
    ref_distance_m: float = 0.0  # the fixed reference distance of "fixed_m", metres
    replan_interval_s: float = 5.0  # replan every this many seconds of SIMULATION time
    # Each risk grade assessed stays in force this long after it was last assessed (sensor
    # seconds): a higher one at once, a lower one when nothing higher came for this long. 0: the
    # paper's instantaneous grade (docs/planner.md, ours).
    grade_clear_s: float = 5.0
    initial_cr_pct: float = 100.0  # CR assumed until the first usv/nav/cr message, percent
    # A CR (or initial_cr_pct, counted from the first fused stamp) older than this, in sensor
    # seconds before the fused message being assessed, counts as 0 % (no confidence: the worst
    # grade the obstacle distance allows). 5 s is twice fusion's longest normal CR gap at 1 Hz
    # or faster (its outage rule starts 2.5 s after the last fix, then a CR every 1 s); a slower
    # receiver needs 1.5 fix periods + 1 s (docs/planner.md, *Stale CR*). 0: never stale.
    cr_max_age_s: float = 5.0
    # Time base (docs/planner.md): a fused or CR message stamped more than this after the newest
    # accepted stamp is refused ("future") unless it confirms the one refused just before it (a
    # pause of fusion's output costs one message, a bogus stamp only itself). 0: off.
    max_lead_s: float = 5.0
    # This many fused/CR messages in a row behind their stream restart the time base on them
    # (fusion's "time: reset", a replayed log restarted), as fusion's and the monitor's.
    resync_after: int = 50
    # A CR at most this older than the newest CR is taken as the CR in force, not refused:
    # fusion's late fix's CR is stamped with the fix's time (fusion's reorder_window_s).
    cr_reorder_s: float = 1.5
    # A vessel cell on land (a fix a few metres onto a quay) plans from the nearest water cell
    # within this distance, cells (replans, and queries without a start); queries with an
    # explicit start get start_on_land instead.
    start_snap_cells: float = 3.0
    simplify_tol_cells: float = 1.0  # waypoints stay within this of the descent path, cells
    descent_step_cells: float = 0.5  # gradient-descent step, cells
    map_max_side: int = 512  # usv/plan/map image is block-downsampled to at most this side
    query_queue: int = 32  # plan requests waiting for the query worker; more get "busy"
    # A plan request that waited longer than this in the queue (wall seconds) gets "busy" instead
    # of being planned: its caller has most likely timed out (usv plan waits 10 s). 0: no limit.
    query_deadline_s: float = 10.0

    def __post_init__(self) -> None:
        require(self, "positive", ("d_safe_far_cells", "d_safe_near_cells", "replan_interval_s"))
        require(self, "non-negative", (
            "near_goal_radius_cells", "cr_max_age_s", "start_snap_cells", "simplify_tol_cells",
            "query_deadline_s", "grade_clear_s", "ref_distance_m", "max_lead_s", "cr_reorder_s"))
        require(self, "count", ("map_max_side", "query_queue", "resync_after"))
        require_in(self, ("heuristic_lambda", "alpha_small", "alpha_large", "to_obs", "to_cr"),
                   0.0, 1.0)
        require_in(self, ("map_max_side",), 1, MAP_SIDE_LIMIT)
        require_in(self, ("initial_cr_pct",), 0.0, 100.0)
        require_in(self, ("a_pct",), 0.0, 100.0, low_open=True)
        require_in(self, ("descent_step_cells",), 0.0, 1.0, low_open=True)
        if self.normalisation == "fixed_m" and not self.ref_distance_m > 0:
            raise ValueError("ref_distance_m must be a positive number with normalisation "
                             f"'fixed_m', got {self.ref_distance_m!r}")
