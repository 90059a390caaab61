"""The shore tools as a shore user runs them (``python -m usv plan|status|watch`` with the client
config from ``usv shore-keys``), through the shore endpoint, against the real planner, fusion and
monitor processes on the vessel's internal endpoint."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import cv2
import gpxpy
import numpy as np

from schemas.registry import CR, FUSED, GPS
from tests.conftest import fused_at as fused
from tests.conftest import wait_until
from usv import chart as chart_mod
from usv import procs
from usv.bus import Bus

from .conftest import ShoreRouter


def island_chart(path) -> chart_mod.Chart:
    """A 120 x 120 chart of 5 m cells: open water with a square island in the middle."""
    img = np.full((120, 120), 60, dtype=np.uint8)  # water: dark
    img[50:71, 50:71] = 210  # land: bright
    cv2.imwrite(str(path), img)
    path.with_suffix(".json").write_text(json.dumps({
        "width": 120, "height": 120, "cell_m": 5.0, "center_lat": 50.35, "center_lon": -4.15,
        "default_start_xy": [10, 10], "default_goal_xy": [110, 110]}))
    return chart_mod.load(path)


def usv(r: ShoreRouter, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(procs.ROOT), "USV_SHORE_CONFIG": str(r.client_file)}
    return subprocess.run([sys.executable, "-m", "usv", *args], env=env, capture_output=True,
                          text=True, timeout=timeout, cwd=procs.ROOT)




def test_shore_tools_against_real_planner(shore_router: ShoreRouter, vessel, tmp_path) -> None:
    chart = island_chart(tmp_path / "island.png")
    geo = chart.geo
    logs = {n: tmp_path / f"{n}.log" for n in ("planner", "fusion", "monitor")}
    planner = procs.spawn_service("planner", shore_router.internal, log=logs["planner"],
                                  extra=["--chart", str(tmp_path / "island.png")])
    fusion = procs.spawn_service("fusion", shore_router.internal, log=logs["fusion"])
    monitor = procs.spawn_service("monitor", shore_router.internal, log=logs["monitor"],
                                  env={"USV_MONITOR_LOG_DIR": str(tmp_path / "rec")})
    vbus = Bus(vessel)
    try:
        services = {"planner", "fusion", "monitor"}
        assert wait_until(lambda: services <= set(vbus.alive_services(0.5)), 90), (
            logs["planner"].read_text() + logs["monitor"].read_text())

        # a rejection to count: malformed payloads on a sensor key, from inside the vessel
        for _ in range(3):
            vessel.put(GPS.key, b"not msgpack")
        # usv status, over the shore endpoint: every service alive and running, with its rates
        # (from two heartbeats) and its rejections
        st = usv(shore_router, "status", "--wait", "2.5")
        head, *lines = st.stdout.splitlines()
        assert head.split()[3:7] == ["up", "s", "in/s", "out/s"], st.stdout
        rows = {ln.split()[0]: ln.split(maxsplit=7) for ln in lines}
        assert services <= set(rows), st.stdout + st.stderr
        for name in services:
            _, alive, state, _up, in_rate, out_rate, rejected, _reasons = rows[name]
            assert (alive, state) == ("yes", "running"), st.stdout
            assert float(in_rate) >= 0.0, st.stdout
            assert float(out_rate) >= 0.5, st.stdout  # its own 1 Hz heartbeat at least
            assert int(rejected) >= 0, st.stdout
        assert float(rows["monitor"][4]) > 0.5, st.stdout  # it records the others' heartbeats
        # fusion and the monitor (which records every key) both counted exactly those three
        for name in ("fusion", "monitor"):
            assert rows[name][6:] == ["3", "gps_fix: malformed x3"], st.stdout
        assert rows["planner"][6:] == ["0", "-"], st.stdout
        assert st.returncode == 0, st.stdout + st.stderr

        # usv plan: a path from a given start around the island, with GeoJSON and GPX
        start, goal = geo.cell_to_latlon(10.5, 10.5), geo.cell_to_latlon(110.5, 110.5)
        gj, gpx = tmp_path / "p.geojson", tmp_path / "p.gpx"
        res = usv(shore_router, "plan", "--from", f"{start[0]},{start[1]}",
                  "--to", f"{goal[0]},{goal[1]}", "--lambda", "0.5",
                  "--geojson", str(gj), "--gpx", str(gpx))
        assert res.returncode == 0, res.stdout + res.stderr
        assert "(query) on map" in res.stdout and "lambda      0.5" in res.stdout
        line = json.loads(gj.read_text())["features"][0]
        coords = line["geometry"]["coordinates"]
        assert abs(coords[0][0] - start[1]) < 1e-4 and abs(coords[0][1] - start[0]) < 1e-4
        assert abs(coords[-1][0] - goal[1]) < 1e-4 and abs(coords[-1][1] - goal[0]) < 1e-4
        for lon, lat in coords:  # every waypoint is on water
            assert chart.is_free(*geo.latlon_to_cell(lat, lon))
        (route,) = gpxpy.parse(gpx.read_text()).routes
        assert len(route.points) == len(coords)

        # the planner's errors, shown plainly, non-zero exit
        land = geo.cell_to_latlon(60.5, 60.5)
        res = usv(shore_router, "plan", "--from", f"{start[0]},{start[1]}",
                  "--to", f"{land[0]},{land[1]}")
        assert res.returncode == 3, res.stdout + res.stderr
        assert "planner refused the request:" in res.stderr and "[goal_on_land]" in res.stderr
        res = usv(shore_router, "plan", "--to", f"{goal[0]},{goal[1]}")  # no fused position yet
        assert res.returncode == 3 and "[no_position]" in res.stderr, res.stderr

        # usv watch: the vessel's position, the planner's initial plan and the monitor's alert
        # on a CR below A reach the shore view
        watch = subprocess.Popen(
            [sys.executable, "-m", "usv", "watch", "--duration", "6", "--period", "0.5"],
            env={**os.environ, "PYTHONPATH": str(procs.ROOT),
                 "USV_SHORE_CONFIG": str(shore_router.client_file)},
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=procs.ROOT)
        time.sleep(2.0)
        vbus.publisher(CR).put({"stamp_ns": 500_000_000, "source": "test", "cr_pct": 50.0,
                                "mode": "update", "components": [],
                                "weights": [1 / 3, 1 / 3, 1 / 3], "gps_age_s": 0.0})
        vbus.publisher(FUSED).put(fused(geo, 1.0, (10.5, 10.5)))
        out, err = watch.communicate(timeout=30)
        assert watch.returncode == 0, err
        last = out.strip().split("\n\n")[-1]
        assert "position 50.35" in last and "50.0 %  (update)" in last, out
        assert "warning  low_cr: CR 50.0% below A = 75%" in last, out
        assert "plan         #" in last and "(initial)" in last, out
        assert "risk grade   RA" in last, out

        # a watch started now shows the plan in force at once (it asks the planner), although
        # no new plan is published while it runs (no fused message comes)
        res = usv(shore_router, "watch", "--duration", "2", "--period", "0.5")
        assert res.returncode == 0, res.stderr
        assert "plan         #" in res.stdout.strip().split("\n\n")[-1], res.stdout

        # now that the vessel has a position, a plan without --from starts there
        res = usv(shore_router, "plan", "--to", f"{goal[0]},{goal[1]}", "--no-waypoints")
        assert res.returncode == 0, res.stderr
        assert "cell (10.5, 10.5)" in res.stdout and "lat_deg" not in res.stdout
    finally:
        for proc in (planner, fusion, monitor):
            procs.stop(proc)
        vbus.close()


def test_tools_fail_plainly_without_access(shore_router: ShoreRouter, tmp_path) -> None:
    bad = tmp_path / "pw"
    bad.write_text("wrong\n")
    for tool in (["status"], ["plan", "--to", "50.35,-4.15"], ["watch", "--duration", "1"]):
        res = usv(shore_router, *tool, "--password-file", str(bad))
        assert res.returncode == 5, (tool, res.stderr)
        assert "cannot connect to" in res.stderr and "Traceback" not in res.stderr
    res = usv(shore_router, "plan", "--to", "north,west")
    assert res.returncode == 2 and "LAT and LON must be numbers" in res.stderr
