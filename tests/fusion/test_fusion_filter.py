"""The engine's filter equals a direct filterpy run with METHOD §1's F, B, H on the same inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from fusion_msgs import GEO, NS, compass, gps, imu

from schemas.registry import COMPASS, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.filter import PositionFilter, inv2, mahalanobis2
from services.fusion.settings import FusionSettings


def _inputs(seconds: int = 20, gps_offset_s: float = 0.0, with_imu: bool = True) -> list:
    """IMU at 50 Hz with a varying forward/starboard acceleration (or none), compass at 10 Hz on
    a slow turn, GPS at 1 Hz with a deterministic wobble, ``gps_offset_s`` after an IMU stamp."""
    msgs = []
    for k in range(seconds * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            msgs.append((COMPASS, compass(t, 30.0 + 2.0 * t)))
        if with_imu:
            msgs.append((IMU, imu(t, 0.2 * math.sin(t), 0.05 * math.cos(0.5 * t))))
        if k % 50 == 0:
            tg = t + (gps_offset_s if k else 0.0)
            msgs.append((GPS, gps(tg, 3.0 * tg + math.sin(3 * tg), 1.5 * tg + math.cos(2 * tg),
                                  acc=2.0 + 0.5 * math.sin(tg))))
    return msgs


QS_FULL = [0.02, 0.005, 0.0, 0.001, 0.005, 0.03, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.001, 0.0,
           0.0, 0.02]  # a symmetric positive definite process-noise density, row-major


@pytest.mark.parametrize("q_per_s", [None, [0.02, 0.03, 0.01, 0.02], QS_FULL])
@pytest.mark.parametrize(("gps_offset_s", "with_imu"), [
    (0.0, True),  # every fix on an IMU stamp: the update alone
    (0.013, True),  # a predict to the fix holding the last IMU acceleration
    (0.0, False),  # no IMU: constant velocity predicted at the compass's messages
    (0.013, False)])  # and from the last compass message to the fix
def test_engine_equals_direct_filterpy(q_per_s, gps_offset_s: float, with_imu: bool) -> None:
    s = FusionSettings(accel_noise_mps2=0.4, cv_accel_noise_mps2=0.25, init_vel_std_mps=1.5,
                       gate_sigma=0.0, reorder_window_s=0.5, process_noise_per_s=q_per_s)
    eng = FusionEngine(s, GEO)
    msgs = _inputs(gps_offset_s=gps_offset_s, with_imu=with_imu)
    for topic, m in msgs:
        eng.handle(topic, m)

    # Direct run: METHOD §1 matrices spelled out here, Q = σa² B Bᵀ (+ dt Qs), R = accuracy² I;
    # σa 0.4 with IMU input, 0.25 (constant velocity, u = 0) without.
    qs = np.zeros((4, 4)) if q_per_s is None else (
        np.diag(q_per_s) if len(q_per_s) == 4 else np.array(q_per_s).reshape(4, 4))
    kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    heading, t_kf, u = None, None, None
    for topic, m in msgs:
        t = m["stamp_ns"]
        if topic is COMPASS:
            heading = m["heading_deg"]
            if with_imu:
                continue
        if t_kf is None:
            if topic is GPS:
                e, n = GEO.latlon_to_en(m["lat_deg"], m["lon_deg"])
                kf.x = np.array([[e], [n], [0.0], [0.0]])
                kf.P = np.diag([m["accuracy_m"] ** 2] * 2 + [1.5**2] * 2)
                t_kf = t
            continue
        dt = (t - t_kf) / NS
        F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        B = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
        Q = (0.4 if with_imu else 0.25) ** 2 * B @ B.T + dt * qs
        if topic is IMU:
            ax, ay = m["accel_mps2"][:2]
            psi = math.radians(heading)
            u = np.array([[ax * math.sin(psi) + ay * math.cos(psi)],
                          [ax * math.cos(psi) - ay * math.sin(psi)]])
        if dt > 0:
            kf.predict(u=u, B=B, F=F, Q=Q)  # u None: filterpy's F x alone
            t_kf = t
        if topic is GPS:
            z = np.array(GEO.latlon_to_en(m["lat_deg"], m["lon_deg"]))
            kf.update(z, R=np.eye(2) * m["accuracy_m"] ** 2)
    assert eng.st.fixes_used == 21 and eng.fixes_rejected == 0
    assert eng.st.predicts == (1000 if with_imu else 200) + (20 if gps_offset_s else 0)
    np.testing.assert_allclose(eng.kf.x, kf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(eng.kf.P, kf.P, rtol=0, atol=1e-9)


def test_out_of_order_within_window_equals_in_order() -> None:
    """A fix arriving 0.3 s late (after later IMU samples) is fused by rewind and replay: the
    result equals processing everything in time order."""
    s = FusionSettings(reorder_window_s=0.5)
    msgs = _inputs(8)
    ordered, shuffled = FusionEngine(s, GEO), FusionEngine(s, GEO)
    for topic, m in msgs:
        ordered.handle(topic, m)
    delayed = []
    for topic, m in msgs:
        if topic is GPS and m["stamp_ns"] > 0:
            delayed.append((m["stamp_ns"] + int(0.3 * NS), topic, m))
        else:
            while delayed and delayed[0][0] <= m["stamp_ns"]:
                _, dt, dm = delayed.pop(0)
                shuffled.handle(dt, dm)
            shuffled.handle(topic, m)
    for _, dt, dm in delayed:
        shuffled.handle(dt, dm)
    assert shuffled.events["replays"] == 7 and not shuffled.rejected
    np.testing.assert_allclose(shuffled.kf.x, ordered.kf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(shuffled.kf.P, ordered.kf.P, rtol=0, atol=1e-9)
    assert shuffled.st.fixes_used == ordered.st.fixes_used


@pytest.mark.parametrize("bad", [[0.1, 0.1, 0.1], [0.1] * 15 + [math.nan],
                                 [0.1, 0.1, -0.1, 0.1],  # not semi-definite
                                 [1.0, 0.5] + [0.0] * 14])  # not symmetric
def test_process_noise_density_validated(bad) -> None:
    with pytest.raises(ValueError, match="process_noise_per_s"):
        FusionSettings(process_noise_per_s=bad)


def test_process_noise_density_from_env() -> None:
    from usv import settings as us
    s = us.load(FusionSettings, "fusion", env={"USV_FUSION_PROCESS_NOISE_PER_S": "0.1,0.2,0,0"})
    assert s.q_density() == (0.1, 0, 0, 0, 0, 0.2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def test_closed_form_mahalanobis_equals_numpy_solve() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        a = rng.standard_normal((2, 2))
        c = a @ a.T + 0.01 * np.eye(2)
        c[0, 1] += 1e-9  # filterpy's P is symmetric only to rounding
        d = rng.standard_normal(2) * 10.0
        assert mahalanobis2(d, c) == pytest.approx(float(d @ np.linalg.solve(c, d)), rel=1e-9)


@pytest.mark.parametrize("c", [np.zeros((2, 2)), np.array([[1.0, 2.0], [2.0, 4.0]]),
                               np.array([[math.nan, 0.0], [0.0, 1.0]])])
def test_closed_form_mahalanobis_of_a_singular_covariance(c: np.ndarray) -> None:
    assert math.isnan(mahalanobis2(np.ones(2), c))
    assert mahalanobis2(np.ones(2), c, math.inf) == math.inf


def test_closed_form_inverse_equals_numpy() -> None:
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = rng.standard_normal((2, 2)) * 10.0 ** rng.uniform(-3, 3)
        c = a @ a.T + 1e-6 * np.eye(2)
        c[0, 1] += 1e-9
        np.testing.assert_allclose(inv2(c), np.linalg.inv(c), rtol=1e-7,
                                   atol=1e-12 * np.abs(np.linalg.inv(c)).max())


def test_closed_form_inverse_of_a_singular_matrix_is_nan() -> None:
    assert np.isnan(inv2(np.zeros((2, 2)))).all()  # np.linalg.inv raised LinAlgError
    assert np.isnan(inv2(np.array([[math.nan, 0.0], [0.0, 1.0]]))).any()


def test_a_fix_beside_a_singular_prediction_is_refused_with_no_fused_position() -> None:
    f = PositionFilter()
    f.init(np.zeros(2), np.zeros((2, 2)), np.zeros(2), 1.0)
    res = f.fix(np.array([1.0, 1.0]), np.zeros((2, 2)), 5.0)  # S = 0: no distance, no gain
    assert not res.accepted and math.isnan(res.mahalanobis)
    assert np.isnan(res.mu_f).all()


@pytest.mark.parametrize("gate", [5.0, 0.0])
def test_a_non_finite_mahalanobis_distance_is_gated(gate: float) -> None:
    f = PositionFilter()
    f.init(np.zeros(2), np.eye(2), np.zeros(2), 1.0)
    f.kf.P[0, 0] = math.nan  # a corrupt prior: yᵀ S⁻¹ y is NaN
    res = f.fix(np.array([1.0, 1.0]), np.eye(2), gate)
    assert math.isnan(res.mahalanobis) and not res.accepted
    assert f.kf.x[0, 0] == 0.0


def test_an_update_that_would_leave_x_non_finite_is_skipped(monkeypatch) -> None:
    f = PositionFilter()
    f.init(np.zeros(2), np.eye(2), np.zeros(2), 1.0)
    before = f.snapshot()

    def overflowing_update(z, R=None) -> None:  # stands in for an overflow inside filterpy
        f.kf.x = np.full((4, 1), math.inf)

    monkeypatch.setattr(f.kf, "update", overflowing_update)
    res = f.fix(np.array([1.0, 1.0]), np.eye(2), 5.0)
    assert not res.accepted and not res.finite
    assert (f.kf.x == before[0]).all() and (f.kf.P == before[1]).all()
