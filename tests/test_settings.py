from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from usv import settings
from usv.session import ZenohSettings


@dataclass
class Demo:
    rate_hz: float = 1.0
    name: str = "a"
    enabled: bool = False
    cells: list[int] = field(default_factory=lambda: [1, 2])
    limit: float | None = None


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
