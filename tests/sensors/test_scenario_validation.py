"""Degradation episodes and scenario files are refused, with the file and field named, when
they are malformed: no traceback, no silently disabled GPS, no "degraded" run without episodes."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from services.sensors.settings import SensorsSettings
from services.sensors.sim.scenario import episodes
from usv import procs

NAN, INF = math.nan, math.inf


@pytest.mark.parametrize(("table", "field"), [
    ({"kind": "outage", "region_xy": 5}, "region_xy"),  # was TypeError
    ({"kind": "outage", "region_xy": [0, 0, NAN, 10]}, "region_xy"),
    ({"kind": "outage", "start_s": [1]}, "start_s"),  # was TypeError
    ({"kind": "outage", "start_s": "10"}, "start_s"),  # was read as 10
    ({"kind": "outage", "start_s": True}, "start_s"),  # was read as 1
    ({"kind": "outage", "start_s": NAN, "end_s": 10.0}, "start_s"),  # was never active
    ({"kind": "outage", "start_s": -100.0, "end_s": -50.0}, "start_s"),
    ({"kind": "outage", "end_s": NAN}, "end_s"),
    ({"kind": "multipath", "extra_m": NAN}, "extra_m"),  # was: every GPS fix rejected
    ({"kind": "multipath", "extra_m": -5.0}, "extra_m"),
    ({"kind": "multipath", "range_m": NAN}, "range_m"),
    ({"kind": "outage", "within_m": NAN}, "within_m"),
    ({"kind": "outage", "within_m": -1.0}, "within_m"),
    ({"kind": "jump", "offset_en_m": [NAN, 0.0]}, "offset_en_m"),
    ({"kind": "jump", "offset_en_m": {"a": 1, "b": 2}}, "offset_en_m"),
    ({"kind": "compass", "offset_deg": INF}, "offset_deg"),
    ({"kind": "compass", "noise_deg": -3.0}, "noise_deg"),
    ({"kind": "outage", "report": "no"}, "report"),  # was read as True
    ({"kind": "outage", "name": 5}, "name"),
    ({"kind": "outage", "offset_deg": 3.0}, "known: .*start_s"),  # unknown key: the known ones
    # not read as start_s, as a [sensors] key would be: an episode's field has no flag
    ({"kind": "outage", "start-s": 10.0}, "unknown fields \\['start-s'\\]"),
    ("outage", "a table"),  # was AttributeError
])
def test_a_bad_field_is_refused_by_name(table: object, field: str) -> None:
    with pytest.raises(ValueError, match=rf"\[\[sensors.degradation\]\] #2: .*{field}"):
        episodes(SensorsSettings(degradation=[{"kind": "freeze"}, table]))


@pytest.mark.parametrize(("text", "what"), [
    ("[degradation]\nkind = 'outage'\n", r"\[\[degradation\]\] must be an array of tables"),
    ("[[sensors]]\nseed = 1\n", r"\[sensors\] must be a table"),
    ("[[sensors.degradaton]]\nkind = 'outage'\n", "unknown 'degradaton'; known: .*degradation"),
    ("[[degradaton]]\nkind = 'outage'\n", "unknown 'degradaton'; known: degradation"),
    ("[[degradation]]\nkind = 'outage'\nstart_s = 'x'\n", r"\[\[degradation\]\] #1: .*start_s"),
    ("[[degradation]\n", "Expected"),  # TOML syntax: the file named too
])
def test_a_malformed_scenario_file_is_refused_naming_it(tmp_path: Path, text: str,
                                                        what: str) -> None:
    f = tmp_path / "scn.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=rf"scenario {f}.*{what}"):
        episodes(SensorsSettings(scenario=str(f)))


def test_overlapping_outages_are_taken_they_combine() -> None:
    # one near land and one timed can only be written as two (the review of the first version)
    near = {"kind": "outage", "start_s": 0.0, "within_m": 10.0}
    assert len(episodes(SensorsSettings(degradation=[
        near, {"kind": "outage", "start_s": 5.0, "end_s": 9.0}]))) == 2


def test_the_edges_of_each_fields_rule_are_taken() -> None:
    # the rules' edges (usv/settings.py's check): 0 and inf where they mean something
    ep, = episodes(SensorsSettings(degradation=[
        {"kind": "compass", "start_s": 0, "end_s": INF, "offset_deg": -20, "noise_deg": 0.0,
         "within_m": 1e-3, "region_xy": [5, 6, -1, 0], "report": False, "name": ""}]))
    assert (ep.start_s, ep.end_s, ep.offset_deg, ep.region_xy) == (0.0, INF, -20.0,
                                                                  (-1.0, 0.0, 5.0, 6.0))
    assert isinstance(ep.start_s, float) and isinstance(ep.region_xy[0], float)


def test_hyphenated_sensors_keys_in_a_scenario_file_are_taken(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[sensors]\ngps-noise-m = 2.0\n[[sensors.degradation]]\nkind = "outage"\n')
    assert [ep.kind for ep in episodes(SensorsSettings(scenario=str(f)))] == ["outage"]


def test_an_episode_after_the_duration_is_refused() -> None:
    late = {"kind": "outage", "start_s": 100.5, "end_s": 200.0}
    with pytest.raises(ValueError, match="start_s = 100.5, after duration_s = 100"):
        episodes(SensorsSettings(duration_s=100.0, degradation=[late]))
    # one at the duration is in force at the last step (plymouth.toml's compass at 600 s)
    assert episodes(SensorsSettings(duration_s=100.5, degradation=[late]))
    assert episodes(SensorsSettings(degradation=[late]))  # 0: runs for ever


def test_the_service_exits_2_with_one_line_for_a_bad_episode(router, tmp_path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[[sensors.degradation]]\nkind = 'outage'\nregion_xy = 5\n")
    log = tmp_path / "sensors.log"
    p = procs.spawn_service("sensors", router, extra=["--settings", str(f)], log=log)
    try:
        assert p.wait(30) == 2, log.read_text()
    finally:
        procs.stop(p)
    text = log.read_text()
    assert "Traceback" not in text and "region_xy must be [x0, y0, x1, y1]" in text, text
