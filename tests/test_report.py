"""The report's pure parts on a small synthetic run, and the page it builds."""

from __future__ import annotations

import numpy as np
import pytest

from schemas.registry import example
from usv import chart as chart_mod
from usv.report.page import build
from usv.report.series import (
    Run,
    cr_vs_error,
    maps_at,
    points_on_land,
    position_error_m,
    table_iv,
    true_cells,
)

S = 1_000_000_000


def _msg(name: str, t_s: float, **kw) -> dict:
    return {**example(name), "stamp_ns": int(t_s * S), **kw}


@pytest.fixture
def run() -> Run:
    msgs = []
    for i in range(11):  # truth moves 1 m/s east; fused is 3 m north of it
        msgs.append(("truth", _msg("sim_truth", i, east_m=float(i), north_m=0.0,
                                   state="arrived" if i == 10 else "following")))
        msgs.append(("fused", _msg("nav_fused", i + 0.5, east_m=i + 0.5, north_m=3.0)))
        msgs.append(("cr", _msg("confidence_rate", i + 0.5, cr_pct=90.0 - i)))
    risk = {**example("plan_path")["risk"], "ra": 1, "alpha": 0.1, "w_cr": 0.2, "w_obs": 0.1}
    msgs.append(("path", _msg("plan_path", 2, risk=risk)))
    msgs.append(("path", _msg("plan_path", 1)))  # out of order on purpose
    msgs.append(("map", _msg("constrained_map", 1.5, alpha=0.1)))
    msgs.append(("map", _msg("constrained_map", 6, alpha=0.2)))
    msgs.append(("alerts", _msg("monitor_alert", 3)))
    return Run.from_messages(msgs)


def test_messages_are_sorted_by_stamp_into_their_series(run) -> None:
    assert [p["stamp_ns"] for p in run.paths] == [1 * S, 2 * S]
    assert len(run.truth) == len(run.fused) == len(run.cr) == 11 and len(run.alerts) == 1
    assert run.t0_ns == 0


def test_position_error_interpolates_the_truth(run) -> None:
    t, err = position_error_m(run.fused, run.truth)
    assert len(t) == 10  # the last fused state is after the last truth: left out
    assert np.allclose(err, 3.0)
    cr, e = cr_vs_error(run)
    assert len(cr) == len(e) == 10 and np.allclose(e, 3.0) and cr[0] == 90.0


def test_table_iv_rows_say_na_without_risk(run) -> None:
    first, second = table_iv(run.paths)
    assert first["ra"] == 0 and first["w_cr"] is None and first["w_obs"] is None
    assert second["ra"] == 1 and second["w_cr"] == 0.2 and second["alpha"] == 0.1


def test_maps_in_force_at_times(run) -> None:
    assert [m["alpha"] for m in maps_at(run.maps, [0.5, 2.0, 3.0, 7.0], run.t0_ns)] == [0.1, 0.2]


def test_points_on_land_and_off_map() -> None:
    free = np.ones((4, 4), np.uint8)
    free[1, 2] = 0
    track = np.array([[0.5, 0.5], [2.5, 1.5], [5.0, 1.0], [-0.1, 0.0]])
    assert points_on_land(track, free) == 3


def test_page_is_self_contained(run) -> None:
    chart = chart_mod.load("default")
    page = build(run, chart, "t", map_times_s=[2.0])
    assert "goal reached: <b>yes</b>" in page
    assert page.count("data:image/png;base64,") >= 4  # chart, one map, timelines, scatter
    assert "http" not in page.replace(chart.map_id, "")  # nothing fetched when opened
    assert len(true_cells(run.truth, chart.geo)) == 11


def test_files_of_several_runs_are_refused(tmp_path, capsys) -> None:
    from pathlib import Path

    from usv.report import cli

    assert cli.run_of(Path("logs/usv_20261212T120116Z_9307_001.mcap")) == \
        "usv_20261212T120116Z_9307"
    assert cli.run_of(Path("copy.mcap")) == "copy"
    files = [tmp_path / "a" / "usv_20261212T120116Z_9307_001.mcap",
             tmp_path / "b" / "usv_20261212T130000Z_9999_001.mcap"]
    with pytest.raises(SystemExit):
        cli.main([str(f) for f in files])
    err = capsys.readouterr().err
    assert "these files hold 2 runs" in err
    assert f"e.g. {tmp_path / 'b' / 'usv_20261212T130000Z_9999'}_*.mcap" in err  # its folder


def test_a_cut_off_recording_is_reported_up_to_the_cut(tmp_path, capsys) -> None:
    # a review: after a SIGKILL of the monitor the report stopped with a traceback
    # (RecordLengthLimitExceeded) although `usv log summary` read the file
    import json

    from services.monitor.recorder import Recorder, RecorderConfig
    from services.monitor.service import schema_body
    from usv.report import cli

    rec = Recorder(RecorderConfig(log_dir=str(tmp_path), chunk_bytes=4096), schema_body,
                   {"namespace": ""})
    assert rec.open()
    for i in range(400):
        for key, name in (("usv/sim/truth", "sim_truth"), ("usv/nav/fused", "nav_fused")):
            m = _msg(name, i * 0.1)
            rec.write(key, f"usv.{name}", json.dumps(m).encode(), 10**18 + i, m["stamp_ns"])
    rec.close()
    whole = rec.files[0].read_bytes()
    cut = tmp_path / "usv_20261212T120116Z_9307_001.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])
    out = tmp_path / "r.html"
    assert cli.main([str(cut), "-o", str(out)]) == 0
    assert "is cut off: the report covers it up to the cut" in capsys.readouterr().err
    assert out.stat().st_size > 10_000
    for bad, why in ((tmp_path / "none.mcap", "no such file"), (out, "not an MCAP recording"),
                     (tmp_path, "a folder: give its .mcap files")):
        with pytest.raises(SystemExit):
            cli.main([str(bad)])
        assert why in capsys.readouterr().err
    for times in ("nan", "10,inf"):  # no map was shown, without a word
        with pytest.raises(SystemExit):
            cli.main([str(cut), "--map-times", times, "-o", str(out)])
        assert "--map-times: not a list of seconds" in capsys.readouterr().err


def test_messages_the_schemas_refuse_are_left_out_and_counted(tmp_path, capsys) -> None:
    # an audit: a message that is not JSON, or lacks its stamp, was a traceback
    # (JSONDecodeError, KeyError: 'stamp_ns'); the recorder validates, another writer may not
    import json

    from mcap.writer import Writer

    from usv.report import cli

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("usv.nav_fused", "jsonschema", b"{}")
        ch = w.register_channel("usv/nav/fused", "json", sid)
        for i, data in enumerate([json.dumps(_msg("nav_fused", 1)).encode(), b"\xffnot json",
                                  b'{"east_m": 1.0}', b'{"stamp_ns": 5, "east_m": NaN}']):
            w.add_message(ch, i, data, i)
        w.finish()
    out = tmp_path / "r.html"
    assert cli.main([str(path), "-o", str(out)]) == 0
    assert "left out 3 message(s) on usv/nav/fused that its schema refuses" in \
        capsys.readouterr().err
    assert "1 fused states" in out.read_text()


def test_a_map_whose_png_cannot_be_decoded_is_left_out(run) -> None:
    # an audit: schema-valid (the monitor records it raw), and the report was a TypeError
    import base64

    from usv.report import figures

    run.maps.append(_msg("constrained_map", 7, alpha=0.3,
                         png_b64=base64.b64encode(b"not a png").decode()))
    run.maps.append(_msg("constrained_map", 8, alpha=0.4, png_b64=""))
    assert [a for a, _ in figures.constrained_maps(run)] == ["alpha 0.100", "alpha 0.200"]
    assert "Constrained maps" in build(run, chart_mod.load("default"), "t")


def test_a_path_without_cells_is_drawn_without_a_line(run) -> None:
    # an audit: cells [] is schema-valid, and the figure was an IndexError
    run.paths.append(_msg("plan_path", 9, cells=[]))
    assert "3 plans" in build(run, chart_mod.load("default"), "t")


def test_table_and_alert_times_count_from_the_runs_start_as_the_timelines() -> None:
    # an audit: the table and the alerts printed raw stamps (1.7e9 s on a receiver's clock)
    # while the timelines and maps count from the run's first stamp
    t0 = 1_700_000_000.0
    run = Run.from_messages([("truth", _msg("sim_truth", t0)), ("path", _msg("plan_path", t0 + 5)),
                             ("alerts", _msg("monitor_alert", t0 + 7))])
    assert table_iv(run.paths, t0_ns=run.t0_ns)[0]["t_s"] == 5.0
    page = build(run, chart_mod.load("default"), "t")
    assert "<tr><td>1</td><td>5.0</td>" in page and "<tr><td>7.000</td>" in page


def test_an_alert_raised_before_any_sensor_time_reads_none_not_minus_the_epoch() -> None:
    # the monitor stamps such an alert 0; counted from a receiver clock's first stamp it read
    # -1700000000.0 s (usv log summary says 'none'); in a simulated run from 0 it is t=0.0
    t0 = 1_700_000_000.0
    run = Run.from_messages([("truth", _msg("sim_truth", t0)), ("alerts", _msg("monitor_alert", 0)),
                             ("alerts", _msg("monitor_alert", t0 + 7))])
    page = build(run, chart_mod.load("default"), "t")
    assert "<tr><td>none</td>" in page and "<tr><td>7.000</td>" in page
    assert "-1700000000" not in page
    sim = Run.from_messages([("truth", _msg("sim_truth", 0)), ("alerts", _msg("monitor_alert", 0))])
    assert "<tr><td>0.000</td>" in build(sim, chart_mod.load("default"), "t")


def test_a_run_without_plans_or_track_draws_its_chart_without_a_legend_warning() -> None:
    # matplotlib warned "No artists with labels found to put in legend" on stderr
    import warnings

    from usv import chart as chart_mod
    from usv.report.figures import paths_on_chart
    from usv.report.series import Run

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert paths_on_chart(Run(), chart_mod.load("default")).startswith(b"\x89PNG")


def test_report_and_log_summary_give_an_alert_the_same_time(tmp_path, capsys) -> None:
    # a review: the report counted from the first truth/fused/path stamp (here the first fused,
    # 0.5 s late: 4.5), the summary from the first sensor stamp (5.000); one rule now
    # (logfiles.RunStart: the first stamp of any message, a service's stamp 0 aside)
    import json
    import re

    from services.monitor.recorder import Recorder, RecorderConfig
    from services.monitor.service import schema_body
    from usv import cli as usv_cli
    from usv.report import cli

    t0 = 1_700_000_000.0  # a receiver's clock
    rec = Recorder(RecorderConfig(log_dir=str(tmp_path)), schema_body, {"namespace": ""})
    assert rec.open()
    msgs = [("usv/health/fusion", _msg("service_health", 0)),  # before any sensor time
            ("usv/sensors/gps", _msg("gps_fix", t0)),
            ("usv/nav/fused", _msg("nav_fused", t0 + 0.5)),
            ("usv/monitor/alerts", _msg("monitor_alert", 0)),
            ("usv/monitor/alerts", _msg("monitor_alert", t0 + 5.25))]
    for i, (key, m) in enumerate(msgs):
        schema = {"fusion": "service_health", "gps": "gps_fix", "fused": "nav_fused",
                  "alerts": "monitor_alert"}[key.rsplit("/", 1)[1]]
        rec.write(key, f"usv.{schema}", json.dumps(m).encode(), 10**18 + i, m["stamp_ns"])
    rec.close()
    path = rec.files[0]
    out = tmp_path / "r.html"
    assert cli.main([str(path), "-o", str(out)]) == 0
    page = out.read_text()
    reported = re.findall(r"<tr><td>([^<]*)</td><td>(?:info|warning|error)</td>", page)
    capsys.readouterr()
    assert usv_cli.main(["log", "summary", str(path)]) == 0
    summary = re.findall(r"^  t=\s*(\S+)", capsys.readouterr().out, re.M)
    assert reported == summary == ["none", "5.250"]


def test_a_file_holding_two_runs_is_reported_for_its_first_run_with_a_warning(tmp_path,
                                                                              capsys) -> None:
    # a review: two runs in one file (simulation time restarting, e.g. a monitor that stayed
    # up across two runs) were read as one: their series interleaved, without a word
    import json

    from services.monitor.recorder import Recorder, RecorderConfig
    from services.monitor.service import schema_body
    from usv.report import cli

    rec = Recorder(RecorderConfig(log_dir=str(tmp_path)), schema_body, {"namespace": ""})
    assert rec.open()
    n = 0
    for steps in (11, 6):  # 0..10 s, then from 0 again
        for i in range(steps):
            for key, name in (("usv/sim/truth", "sim_truth"), ("usv/nav/fused", "nav_fused")):
                m = _msg(name, i + (0.5 if name == "nav_fused" else 0))
                rec.write(key, f"usv.{name}", json.dumps(m).encode(), 10**18 + n, m["stamp_ns"])
                n += 1
    rec.close()
    out = tmp_path / "r.html"
    assert cli.main([str(rec.files[0]), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"{rec.files[0]}: usv/sim/truth stamp_ns 0 after {10 * S}: time goes back" in err
    assert "the report covers the first run only" in err
    page = out.read_text()
    assert "11 fused states" in page and "its first run only" in page
    # usv log summary names it too (the same rule, logfiles.RunBreak): it summed both runs
    # without a word
    from usv import cli as usv_cli

    assert usv_cli.main(["log", "summary", str(rec.files[0])]) == 0
    out = capsys.readouterr().out
    assert (f"more than one run: a second begins at {rec.files[0]}: usv/sim/truth stamp_ns 0 "
            f"after {10 * S}") in out


def test_a_fusion_clock_reset_in_a_receiver_run_is_read_whole(tmp_path, capsys) -> None:
    # a review: fused stamps going back (fusion's `time: reset`, a receiver's clock reset) cut
    # the report at the reset as if a second simulation had begun: 11 of 31 states
    import json

    from services.monitor.recorder import Recorder, RecorderConfig
    from services.monitor.service import schema_body
    from usv.report import cli

    rec = Recorder(RecorderConfig(log_dir=str(tmp_path)), schema_body, {"namespace": ""})
    assert rec.open()
    stamps = [1000.0 + i for i in range(11)] + [500.0 + i for i in range(20)]
    for n, t in enumerate(stamps):
        m = _msg("nav_fused", t)
        rec.write("usv/nav/fused", "usv.nav_fused", json.dumps(m).encode(), 10**18 + n,
                  m["stamp_ns"])
    rec.close()
    out = tmp_path / "r.html"
    assert cli.main([str(rec.files[0]), "-o", str(out)]) == 0
    assert "time goes back" not in capsys.readouterr().err
    page = out.read_text()
    assert "31 fused states" in page and "first run only" not in page
