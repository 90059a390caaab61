"""The driver is chosen by configuration alone: built-in names, module:Class, entry points."""

from __future__ import annotations

import pytest
from driver_harness import Collected

from services.sensors.drivers import registry
from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.settings import SensorsSettings
from services.sensors.sim.driver import SimDriver
from usv import settings as settings_mod


def test_builtins() -> None:
    assert registry.resolve("sim") is SimDriver
    assert registry.resolve("nmea") is NmeaDriver
    assert registry.resolve("gpsd") is GpsdDriver


def test_user_driver_from_settings_file_runs(tmp_path) -> None:
    f = tmp_path / "boat.toml"
    f.write_text('[sensors]\ndriver = "user_driver_example:ListCompass"\n'
                 '[sensors.driver_options]\nheadings = [10, 370.5, "x"]\n')
    s = settings_mod.load(SensorsSettings, "sensors", file=f, env={})
    cls = registry.resolve(s.driver)
    col = Collected(s)
    cls(col.ctx).run()
    assert [m["heading_deg"] for m in col.of("compass")] == [10.0, 10.5]
    assert col.rejected == {"listcompass: not a number": 1}


def test_driver_from_the_environment() -> None:
    s = settings_mod.load(SensorsSettings, "sensors", env={"USV_SENSORS_DRIVER": "nmea",
                                                           "USV_SENSORS_NMEA_SOURCE": "udp:x:1"})
    assert (s.driver, s.nmea_source) == ("nmea", "udp:x:1")


@pytest.mark.parametrize("name, match", [("nosuch", "unknown driver"),
                                         ("nosuch.module:X", "No module"),
                                         ("services.sensors.settings:SensorsSettings",
                                          "not a subclass")])
def test_bad_driver_names_say_why(name, match) -> None:
    with pytest.raises(ValueError, match=match):
        registry.resolve(name)


@pytest.mark.parametrize("source", ["udp:127.0.0.1:99999", "tcp:127.0.0.1:68483",
                                    "udp:127.0.0.1:0", "tcp:h:\u0661\u0662"])
def test_a_port_out_of_range_is_refused_at_start(source: str) -> None:
    # udp:...:99999 made bind raise OverflowError on every run (a crash loop); tcp:...:68483
    # was connected to port 2947 (68483 - 65536) without a word
    with pytest.raises(ValueError, match="port must be 1-65535|expected HOST:PORT"):
        NmeaDriver(Collected(SensorsSettings(driver="nmea", nmea_source=source)).ctx)


@pytest.mark.parametrize("name", ["gps_hz", "compass_hz", "truth_hz", "imu_hz"])
def test_a_rate_too_slow_to_have_a_period_is_refused_at_start(name: str) -> None:
    # gps_hz = 1e-300 passed, then the period's ns overflowed at start: a traceback, not exit 2
    slow = {name: 1e-300} if name != "imu_hz" else dict.fromkeys(
        ("imu_hz", "gps_hz", "compass_hz", "truth_hz"), 1e-300)  # all of them at most imu_hz
    with pytest.raises(ValueError, match=f"{name} must be in"):
        SensorsSettings(**slow)
