"""The simulated sensors produce what their settings say: rates, noise, bias, accuracy, seeding,
valid messages in sim-time order."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from services.sensors.settings import SensorsSettings
from services.sensors.sim.degradation import Effects
from services.sensors.sim.offline import run
from services.sensors.sim.sensor_models import G_MPS2, GpsModel, GpsParams
from usv.codec import validate


def _collect(settings: SensorsSettings, duration_s: float, **kw) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for topic, msg in run(settings, duration_s, **kw):
        out.setdefault(topic.name, []).append(msg)
    return out


@pytest.fixture(scope="module")
def held() -> dict[str, list[dict]]:
    """20 min at rest at the start (start_speed_mps 0), no bias on the GPS: white noise only."""
    return _collect(SensorsSettings(gps_bias_m=0.0, seed=3, start_speed_mps=0.0), 1200.0)


def test_rates_order_and_schemas() -> None:
    s = SensorsSettings(seed=1)
    counts: Counter[str] = Counter()
    last = -1
    for topic, msg in run(s, 10.0):
        validate(topic.schema, msg)
        assert msg["stamp_ns"] >= last
        last = msg["stamp_ns"]
        counts[topic.name] += 1
    # 0 .. 10 s inclusive
    assert counts == {"gps": 11, "imu": 501, "compass": 101, "truth": 101}


def test_gps_white_noise_std_within_10pct(held) -> None:
    truth = held["truth"][0]
    geo_e, geo_n = truth["east_m"], truth["north_m"]
    from services.sensors.sim.engine import Simulation

    geo = Simulation(SensorsSettings()).geo
    err = np.array([np.subtract(geo.latlon_to_en(m["lat_deg"], m["lon_deg"]), (geo_e, geo_n))
                    for m in held["gps"]])
    assert len(err) == 1201
    for axis in (0, 1):
        assert abs(err[:, axis].std() / 1.5 - 1) < 0.10
        assert abs(err[:, axis].mean()) < 0.2
    acc = {m["accuracy_m"] for m in held["gps"]}
    assert acc == {1.5}  # reported accuracy = the configured 1-sigma (no bias configured)
    assert all(m["fix_quality"] == 8 and m["num_sats"] == 10 for m in held["gps"])


def test_gps_bias_is_gauss_markov_with_configured_sigma_and_tau() -> None:
    rng = np.random.default_rng(7)
    model = GpsModel(GpsParams(noise_m=0.0, bias_m=2.0, bias_tau_s=10.0), rng)
    fx = Effects()
    xs = np.array([model.measure(float(t), 0.0, 0.0, (0.0, 0.0), fx)["east_m"]
                   for t in range(60000)])
    assert abs(xs.std() / 2.0 - 1) < 0.10
    lag1 = np.corrcoef(xs[:-1], xs[1:])[0, 1]
    assert abs(lag1 - math.exp(-1 / 10.0)) < 0.02
    reported = model.measure(60001.0, 0.0, 0.0, (0.0, 0.0), fx)["accuracy_m"]
    assert reported == pytest.approx(2.0)


@pytest.mark.parametrize(("sigmas", "want"), [
    ((6.0, 0.0), math.exp(-1)),  # a second episode active but adding nothing (out of range)
    ((6.0, 4.0), (36 * math.exp(-1) + 16 * math.exp(-8)) / 52),
])
def test_overlapping_multipath_episodes_add_each_with_its_own_tau(sigmas, want) -> None:
    # episodes 0 (tau 8 s) and 1 (tau 1 s) at once: one process with the last one's tau made
    # the 8 s multipath white (lag-8 autocorrelation ~0 instead of 1/e)
    model = GpsModel(GpsParams(noise_m=0.0, bias_m=0.0), np.random.default_rng(3))
    fx = Effects(multipath=((0, sigmas[0], 8.0), (1, sigmas[1], 1.0)))
    xs = np.array([model.measure(float(t), 0.0, 0.0, (0.0, 0.0), fx)["east_m"]
                   for t in range(40000)])
    assert xs.std() == pytest.approx(math.hypot(*sigmas), rel=0.05)
    assert np.corrcoef(xs[:-8], xs[8:])[0, 1] == pytest.approx(want, abs=0.04)


def test_a_multipath_process_runs_on_while_an_earlier_episode_starts_and_stops() -> None:
    # episode 1 (tau 60 s) all along, episode 0 only at 100-200 s adding nothing: episode 1's
    # error must run on through both instants (its process was handed over at each: ~0.01)
    always, brief = (1, 1.0, 60.0), (0, 0.0, 1.0)
    at: dict[int, list[float]] = {99: [], 100: [], 199: [], 200: []}
    for seed in range(300):
        model = GpsModel(GpsParams(noise_m=0.0, bias_m=0.0), np.random.default_rng(seed))
        for t in range(201):
            on = (brief, always) if 100 <= t < 200 else (always,)
            e = model.measure(float(t), 0.0, 0.0, (0.0, 0.0), Effects(multipath=on))["east_m"]
            if t in at:
                at[t].append(e)
    for t in (100, 200):
        assert np.corrcoef(at[t - 1], at[t])[0, 1] > 0.95  # exp(-1/60) = 0.983



def test_a_fix_at_the_same_instant_again_advances_no_error_process() -> None:
    # without white noise the error is bias + multipath: at a repeated instant the bias, the
    # first multipath process and an overlapping episode's own are all as they were
    model = GpsModel(GpsParams(noise_m=0.0), np.random.default_rng(4))
    fx = Effects(multipath=((0, 3.0, 8.0), (1, 2.0, 1.0)))

    def en(t: float) -> tuple[float, float]:
        m = model.measure(t, 0.0, 0.0, (0.0, 0.0), fx)
        assert m is not None
        return m["east_m"], m["north_m"]

    first = en(0.0)
    assert en(0.0) == first
    later = en(1.0)
    assert later != first and en(1.0) == later

def test_imu_at_rest_noise_and_gravity(held) -> None:
    acc = np.array([m["accel_mps2"] for m in held["imu"]])
    gyr = np.array([m["gyro_radps"] for m in held["imu"]])
    for axis in range(3):
        assert abs(acc[:, axis].std() / 0.05 - 1) < 0.10
        assert abs(gyr[:, axis].std() / 0.002 - 1) < 0.10
    assert acc[:, 2].mean() == pytest.approx(G_MPS2, abs=0.1)  # +g on z, as the schema says
    assert np.abs(acc[:, :2].mean(axis=0)).max() < 0.1  # only the small per-run bias


def test_imu_sees_the_turn_and_the_compass_the_heading() -> None:
    s = SensorsSettings(seed=2, compass_noise_deg=0.5)
    data = _collect(s, 120.0, path_en=None, goal_en=None)
    # holding: heading stays the start heading; compass noise as configured
    h = np.array([m["heading_deg"] for m in data["compass"]])
    assert abs(h.mean() - 60.0) < 0.1
    assert abs(h.std() / 0.5 - 1) < 0.10
    # now follow a path that turns hard to starboard: the gyro z reads the truth's yaw rate
    from services.sensors.sim.engine import Simulation

    sim = Simulation(s)
    e, n = sim.vessel.east_m, sim.vessel.north_m
    data = _collect(s, 200.0, path_en=[(e, n), (e + 200.0, n - 200.0)])
    truth = {m["stamp_ns"]: m for m in data["truth"]}
    pairs = [(m["gyro_radps"][2], math.radians(truth[m["stamp_ns"]]["yaw_rate_dps"]))
             for m in data["imu"] if m["stamp_ns"] in truth]
    gz, rz = np.array(pairs).T
    assert rz.max() > math.radians(2.0)  # it did turn to starboard
    assert np.abs(gz - rz).mean() < 0.01


def test_seeded_runs_repeat_and_seeds_differ() -> None:
    a = [m for _, m in run(SensorsSettings(seed=5), 20.0)]
    b = [m for _, m in run(SensorsSettings(seed=5), 20.0)]
    c = [m for _, m in run(SensorsSettings(seed=6), 20.0)]
    assert a == b
    assert a != c
