from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from services.fusion.settings import FusionSettings
from services.monitor.settings import MonitorSettings
from services.planner.settings import PlannerSettings
from services.sensors.settings import SensorsSettings
from usv import settings
from usv.session import ZenohSettings


@dataclass
class Demo:
    rate_hz: float = 1.0
    name: str = "a"
    enabled: bool = False
    cells: list[int] = field(default_factory=lambda: [1, 2])
    limit: float | None = None


@dataclass
class Typed:
    count: int = 1
    rate_hz: float = 1.0
    name: str = "a"
    enabled: bool = False
    cells: list[int] = field(default_factory=list)
    names: list[str] = field(default_factory=list)


def test_layers_file_then_env_then_flags(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[demo]\nrate_hz = 5.0\nname = "file"\ncells = [3, 4]\n')
    assert settings.load(Demo, "demo", file=f, env={}) == Demo(5.0, "file", False, [3, 4])
    env = {"USV_DEMO_NAME": "env", "USV_DEMO_ENABLED": "yes", "USV_DEMO_LIMIT": "2.5"}
    s = settings.load(Demo, "demo", file=f, env=env, flags={"rate_hz": "7", "name": None})
    assert s == Demo(7.0, "env", True, [3, 4], 2.5)


def test_unknown_or_bad_settings_are_errors(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text("[demo]\nspeed = 1\n")
    with pytest.raises(ValueError, match="no setting"):
        settings.load(Demo, "demo", file=f, env={})
    with pytest.raises(ValueError, match="USV_DEMO_RATE_HZ"):
        settings.load(Demo, "demo", env={"USV_DEMO_RATE_HZ": "fast"})
    with pytest.raises(ValueError, match="rate_hzz: demo has no such setting"):
        settings.load(Demo, "demo", env={}, flags={"rate_hzz": "7"})  # a caller's typo


@pytest.mark.parametrize(("key", "value"), [
    ("count", "2.7"), ("count", "true"), ("count", "inf"), ("rate_hz", "true"),
    ("rate_hz", "[1.0]"), ("name", "{a = 1}"), ("name", "5"), ("enabled", "1"),
    ("cells", "2.5"), ("cells", "{a = 1}"), ("names", "1979-05-27"),
    # a number or a bool in quotes was read as the environment's text is: "5" as 5, "no" false
    ("count", '"5"'), ("rate_hz", '"2.5"'), ("enabled", '"no"'), ("cells", '"3,4"')])
def test_a_settings_file_value_of_the_wrong_type_is_an_error(tmp_path, key: str,
                                                            value: str) -> None:
    # it was cast: 2.7 became 2, true 1.0, a table the string "{'a': 1}", inf an OverflowError
    f = tmp_path / "s.toml"
    f.write_text(f"[typed]\n{key} = {value}\n")
    with pytest.raises(ValueError, match=f"{key}: "):
        settings.load(Typed, "typed", file=f, env={})


def test_a_settings_file_value_of_the_right_type_is_taken(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[typed]\ncount = 64.0\nrate_hz = 2\nname = "b"\nenabled = true\n'
                 'cells = 7\nnames = "x,y"\n')
    assert settings.load(Typed, "typed", file=f, env={}) == Typed(64, 2.0, "b", True, [7],
                                                                  ["x", "y"])


def test_an_optional_setting_is_unset_by_none_in_a_file(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[demo]\nlimit = "none"\n')  # TOML has no null
    assert settings.load(Demo, "demo", file=f, env={}).limit is None
    f.write_text('[demo]\nlimit = 2\n')
    assert settings.load(Demo, "demo", file=f, env={}).limit == 2.0


def test_zenoh_settings_from_env() -> None:
    s = ZenohSettings.from_env({"USV_ZENOH_CONNECT": "tcp/127.0.0.1:1,tcp/127.0.0.1:2",
                                "USV_NAMESPACE": "/boat1/"})
    assert s.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"] and s.namespace == "boat1"
    assert ZenohSettings.from_env({}).connect == ["tcp/127.0.0.1:7447"]


def test_vessel_table_applies_to_every_service_below_its_own(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[vessel]\nname = "shared"\nrate_hz = 2.0\nunknown_elsewhere = 1\n'
                 '[demo]\nrate_hz = 3.0\n')
    assert settings.load(Demo, "demo", file=f, env={}) == Demo(3.0, "shared")
    assert settings.load(Demo, "demo", file=f, env={"USV_VESSEL_NAME": "env"}).name == "env"


@dataclass
class WithTables:
    options: dict[str, int] = field(default_factory=dict)
    episodes: list[dict[str, float]] = field(default_factory=list)
    names: list[str] = field(default_factory=list)


def test_tables_are_settings_file_only(tmp_path) -> None:
    import argparse

    parser = argparse.ArgumentParser()
    settings.add_flags(parser, WithTables)
    flags = {a.dest for a in parser._actions}
    assert "s_names" in flags and "s_options" not in flags and "s_episodes" not in flags
    with pytest.raises(ValueError, match="settings file only"):
        settings.load(WithTables, "t", env={"USV_T_OPTIONS": '{"a": 1}'})
    f = tmp_path / "s.toml"
    f.write_text("[t]\noptions = {a = 1}\n[[t.episodes]]\nx = 2.0\n")
    assert settings.load(WithTables, "t", file=f, env={}) == WithTables({"a": 1}, [{"x": 2.0}])


@dataclass
class WithProfile:
    profile: str = "fast"
    rate_hz: float | None = None  # None: from the profile
    limit: float | None = None  # None: no limit

    def __post_init__(self) -> None:
        if self.rate_hz is None:
            self.rate_hz = {"fast": 10.0, "slow": 1.0}[self.profile]


@dataclass
class Required:
    rate_hz: float


def _help_of(cls: type) -> dict[str, str]:
    import argparse

    parser = argparse.ArgumentParser()
    settings.add_flags(parser, cls)
    return {a.dest: a.help for a in parser._actions}


def test_help_shows_what_a_default_left_to_other_settings_becomes() -> None:
    # it showed "default: None" for every setting a profile fills in (fusion's cr_k...)
    helps = _help_of(WithProfile)
    assert helps["s_rate_hz"].startswith("default: 10.0 (from other settings")
    assert helps["s_limit"] == "default: None" and helps["s_profile"] == "default: fast"
    assert _help_of(Required)["s_rate_hz"] == "default: None"  # no instance to ask
    fusion = _help_of(FusionSettings)
    assert fusion["s_cr_k"].startswith(f"default: {FusionSettings().cr_k} ")


def test_unknown_vessel_keys_are_found(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[vessel]\nrate_hz = 2.0\nnames = ["a"]\nchrat = "x.png"\n')
    assert settings.unknown_vessel_keys(f, [Demo, WithTables]) == ["chrat"]
    assert settings.unknown_vessel_keys(f, [Demo]) == ["chrat", "names"]


def test_the_projects_settings_files_have_no_unknown_vessel_keys() -> None:
    from pathlib import Path

    from usv import up

    root = Path(__file__).resolve().parents[1]
    files = [*sorted((root / "scenarios").glob("*.toml")), root / "docker/config/vessel.toml"]
    assert len(files) > 3
    for f in files:
        assert settings.unknown_vessel_keys(f, up._settings_classes()) == [], f


# What a review found each doing before it was refused at start (docs: each field's comment).
OUT_OF_RANGE = [
    (SensorsSettings, "yaw_time_constant_s", 0.0),  # ZeroDivisionError at t = 0, restart loop
    (SensorsSettings, "start_heading_deg", math.nan),  # NaN position, the driver restarting
    (SensorsSettings, "max_accel_mps2", -1.0),  # math domain error, restart loop
    (SensorsSettings, "duration_s", math.inf),  # OverflowError, nothing published
    (SensorsSettings, "imu_hz", 3e9),  # a zero step: sim time frozen, 100 % CPU
    (SensorsSettings, "gps_hz", 100.0),  # above imu_hz: silently 50 Hz
    (SensorsSettings, "gps_bias_tau_s", 0.0),  # ZeroDivisionError per fix
    (SensorsSettings, "gps_noise_m", math.inf),  # every fix refused by the codec
    (SensorsSettings, "replay_speed", math.nan),  # a spin, no line replayed
    (SensorsSettings, "retry_max_s", 0.0),  # zero back-off: 7,000 log lines/s
    (SensorsSettings, "gpsd_port", 70000),  # silently another port
    (SensorsSettings, "seed", -1),
    (PlannerSettings, "a_pct", 150.0),  # every risk message refused: no path, ever
    (PlannerSettings, "d_safe_near_cells", 0.0),  # a traceback per fused message
    (PlannerSettings, "replan_interval_s", 0.0),  # a replan per fused message
    (PlannerSettings, "initial_cr_pct", math.inf),
    (PlannerSettings, "to_cr", math.nan),
    (PlannerSettings, "descent_step_cells", 0.0),
    (PlannerSettings, "map_max_side", 0),
    (PlannerSettings, "map_max_side", 4097),  # beyond the constrained_map schema's bound
    (PlannerSettings, "query_queue", 0),  # silently 1
    (MonitorSettings, "rotate_size_mib", math.inf),  # OverflowError, exit 1
    (MonitorSettings, "rotate_size_mib", 0.0),  # a new file every flush
    (MonitorSettings, "queue_max", 0),  # nothing recorded, health "running"
    (MonitorSettings, "retry_s", math.nan),  # never retries after a write error
    (MonitorSettings, "silence_s", 0.0),  # an alert pair every 0.2 s
    (MonitorSettings, "cr_tolerant_pct", math.inf),
    (MonitorSettings, "stale_fused_s", -1.0),
    (MonitorSettings, "chunk_kib", 0),
    (FusionSettings, "fused_rate_hz", 2e9),  # a zero period: ZeroDivisionError per message
    (FusionSettings, "reinit_gap_s", 0.0),  # every message restarted the filter
    (FusionSettings, "min_accuracy_m", 200.0),  # above max_accuracy_m (100)
]


@pytest.mark.parametrize(("cls", "name", "value"), OUT_OF_RANGE)
def test_settings_out_of_range_are_refused_at_start(cls, name: str, value) -> None:
    with pytest.raises(ValueError, match=name):
        cls(**{name: value})


@pytest.mark.parametrize("cls", [SensorsSettings, PlannerSettings, MonitorSettings])
def test_special_values_stay_legal(cls) -> None:
    special = {SensorsSettings: {"duration_s": 0.0, "speed_factor": 0.0, "replay_speed": 0.0,
                                 "idle_timeout_s": 0.0, "gps_bias_tau_s": math.inf},
               PlannerSettings: {"cr_max_age_s": 0.0, "query_deadline_s": 0.0,
                                 "grade_clear_s": 0.0, "start_snap_cells": 0.0},
               MonitorSettings: {"rotate_duration_s": 0.0, "vessel_marker_hz": 0.0,
                                 "cr_clear_s": 0.0, "resync_after": 0}}[cls]
    assert cls(**special) is not None
    assert cls() is not None


def test_require_names_the_setting() -> None:
    @dataclass
    class S:
        a: float = 1.0
        b: float | None = None
        n: int = 2

    settings.require(S(), "positive", ("a", "b"))  # None: unset, passes
    with pytest.raises(ValueError, match="a must be a positive number"):
        settings.require(S(a=math.inf), "positive", ("a",))
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        settings.require(S(n=1.5), "count", ("n",))
    with pytest.raises(ValueError, match="a must be a number >= 0"):
        settings.require(S(a=True), "non-negative", ("a",))
    settings.require(S(a=np.float32(2.5), n=np.int64(3)), "positive", ("a", "n"))  # a sweep's
    settings.require(S(n=np.int64(3)), "count", ("n",))


@pytest.mark.parametrize("level", ["debgu", "5", ""])
def test_an_unknown_log_level_is_a_usage_error(level: str, capsys) -> None:
    # it was taken as INFO without a word, for a service and for the router
    from usv import entry, router

    def never(*_a):
        raise AssertionError("the service must not start")

    for run in (lambda a: entry.run_service("demo", Demo, never, a), router.main):
        with pytest.raises(SystemExit) as exc:
            run(["--log-level", level])
        assert exc.value.code == 2
        assert "--log-level" in capsys.readouterr().err
    assert entry.log_level("debug") == "DEBUG"


@pytest.mark.parametrize(("level", "want"), [("warn", "WARNING"), ("FATAL", "CRITICAL"),
                                             ("notset", "NOTSET"), ("Warning", "WARNING")])
def test_the_log_level_names_logging_knows_are_taken(level: str, want: str) -> None:
    # --log-level warn (or fatal, notset) set that level before --log-level was checked: the
    # check must not refuse a name the logging module has
    import logging

    from usv import entry

    assert logging.getLevelName(logging.getLevelNamesMapping()[entry.log_level(level)]) == want


def test_a_project_settings_file_is_found_from_any_directory(tmp_path, monkeypatch) -> None:
    # README: relative paths are tried from the working directory, then the repository root,
    # so `usv up --scenario scenarios/plymouth.toml` works from anywhere (it said "No such
    # file" outside the repository); a file in the working directory still comes first
    monkeypatch.chdir(tmp_path)
    s = settings.load(SensorsSettings, "sensors", file="scenarios/degraded_default.toml", env={})
    assert [e["kind"] for e in s.degradation][:2] == ["multipath", "outage"]
    assert settings.unknown_vessel_keys("scenarios/plymouth.toml", [SensorsSettings,
                                                                    PlannerSettings]) == []
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "degraded_default.toml").write_text("[sensors]\nseed = 3\n")
    s = settings.load(SensorsSettings, "sensors", file="scenarios/degraded_default.toml", env={})
    assert s.seed == 3 and s.degradation == []
    with pytest.raises(FileNotFoundError, match="'scenarios/nothing.toml'"):
        settings.load(SensorsSettings, "sensors", file="scenarios/nothing.toml", env={})


def test_usv_up_takes_a_project_settings_file_from_any_directory(tmp_path, monkeypatch,
                                                                  capsys) -> None:
    import socket

    from usv import up

    monkeypatch.chdir(tmp_path)
    with socket.socket() as other:  # the port check comes after the settings file's: stop there
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        rc = up.main(["--scenario", "scenarios/degraded_default.toml", "--quiet",
                      "--port", str(port), "--log-dir", str(tmp_path)])
    assert rc == 2
    assert f"127.0.0.1:{port} is in use" in capsys.readouterr().err


def test_an_unknown_variable_of_the_services_prefix_is_an_error_as_in_the_file() -> None:
    # a journey: USV_SENSORS_NMEA_SORCE (compose) was ignored, and the driver listened on the
    # default port in silence; the file's [sensors] nmea_sorce was an error already
    with pytest.raises(ValueError, match="USV_DEMO_NAEM: demo has no such setting"):
        settings.load(Demo, "demo", env={"USV_DEMO_NAEM": "x"})
    # the names are upper case: a lower-case one was neither read nor refused
    with pytest.raises(ValueError, match="USV_DEMO_name: demo has no such setting"):
        settings.load(Demo, "demo", env={"USV_DEMO_name": "x"})
    # the shared [vessel] prefix is read by every service for its own keys: not refused here
    assert settings.load(Demo, "demo", env={"USV_VESSEL_CHART": "x"}).name == Demo().name
