"""Known-answer tests per algorithm: LKF steady state, UKF == KF, KPKA and IKF rules, PF vs UKF."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from navd.config import Config, filter_params
from navd.estimation.base import FilterSetup, create_filter, filter_names, gate_test, register_filter
from navd.estimation.filters.pf import ParticleCore, systematic_resample
from navd.estimation.filters.planar import (
    AccelChangeDetector,
    IkfDistanceRule,
    KpkaCore,
    LkfCore,
    PlanarParams,
    kpka_gain,
)
from navd.estimation.filters.planar_ukf import UnscentedCore
from navd.estimation.filters.registry import unregister_filter
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise

PARAMS = filter_params(Config(), "lkf")
assert isinstance(PARAMS, PlanarParams)


def _noise(accel_density: float) -> ImuNoise:
    return ImuNoise(accel_density=accel_density, gyro_density=1e-4, accel_bias_std=0.0, gyro_bias_std=0.0,
                    accel_bias_tau_s=300.0, gyro_bias_tau_s=300.0)


# --- LKF --------------------------------------------------------------------------------------

@pytest.mark.parametrize("density,sigma_n,T", [(0.05, 1.0, 1.0), (0.5, 0.3, 0.2), (0.01, 2.0, 0.5)])
def test_lkf_gain_reaches_the_closed_form_alpha_beta_steady_state(density: float, sigma_n: float, T: float) -> None:
    # with a known bias, [d, v] under a step-mean accel noise is the piecewise-constant white
    # acceleration model; its steady-state gains are Kalata's alpha-beta filter in closed form.
    core = LkfCore(_noise(density), PARAMS)
    core.init(0.0, 1.0, 0.0)
    for k in range(3000):
        core.predict(k * T, T, 0.0)
        Pm = core.P.copy()
        core.update_distance(0.0, sigma_n**2, 1e9)
    K = Pm[:2, 0] / (Pm[0, 0] + sigma_n**2)
    sigma_w = math.sqrt(density**2 / T)  # std of the step-mean acceleration
    lam = sigma_w * T * T / sigma_n
    r = (4.0 + lam - math.sqrt(8.0 * lam + lam * lam)) / 4.0
    alpha = 1.0 - r * r
    beta = 2.0 * (2.0 - alpha) - 4.0 * math.sqrt(1.0 - alpha)
    assert K[0] == pytest.approx(alpha, rel=1e-6)
    assert K[1] * T == pytest.approx(beta, rel=1e-6)


def test_lkf_integrates_acceleration_and_learns_the_bias() -> None:
    noise = ImuNoise(0.01, 1e-4, 0.05, 0.0, 300.0, 300.0)
    core = LkfCore(noise, PARAMS)
    core.init(0.0, 0.1, 0.0)
    rng = np.random.default_rng(0)
    true_bias, dt = 0.2, 0.02
    v = 0.0
    for k in range(50 * 120):
        a = 0.5 * math.sin(0.1 * k * dt)
        v += a * dt
        core.predict(k * dt, dt, a + true_bias)
        if k % 50 == 0:
            core.update_speed(v + rng.normal(0, 0.05), 0.05**2, "gnss.speed", 5.0)
    assert core.bias == pytest.approx(true_bias, abs=0.02)
    assert core.speed == pytest.approx(v, abs=0.1)


# --- UKF --------------------------------------------------------------------------------------

def test_ukf_equals_the_kalman_filter_on_a_linear_problem() -> None:
    dt = 0.1
    F = np.array([[1, dt, 0.5 * dt * dt, 0], [0, 1, dt, 0], [0, 0, 1, 0], [0, 0, 0, 0.99]])
    H = np.array([[1.0, 0, 0, 1.0], [0, 1.0, 0, 0]])
    Q = np.diag([1e-4, 1e-3, 1e-2, 1e-3])
    R = np.diag([0.5, 0.1])
    rng = np.random.default_rng(7)
    x = np.array([1.0, 2.0, 0.1, 0.3])
    P = np.diag([4.0, 1.0, 0.5, 0.2])
    for alpha in (1e-3, 0.5, 1.0):
        ukf = UnscentedCore(4, alpha=alpha, beta=2.0, kappa=0.0)
        ukf.x, ukf.P = x.copy(), P.copy()
        xk, Pk = x.copy(), P.copy()
        for _ in range(60):
            ukf.predict(lambda S: S @ F.T, Q)
            xk = F @ xk
            Pk = F @ Pk @ F.T + Q
            z = rng.normal(size=2)
            res = ukf.update(lambda S: S @ H.T, z, R, "lin", 1e9)
            assert res.accepted
            S = H @ Pk @ H.T + R
            K = Pk @ H.T @ np.linalg.inv(S)
            xk = xk + K @ (z - H @ xk)
            Pk = Pk - K @ S @ K.T
            assert np.max(np.abs(ukf.x - xk)) < 1e-9
            assert np.max(np.abs(ukf.P - Pk)) < 1e-9


def test_ukf_recovers_from_a_non_positive_definite_covariance_with_an_event() -> None:
    events: list[str] = []
    ukf = UnscentedCore(3)
    ukf.on_reset = events.append
    ukf.P0 = np.eye(3)
    ukf.x = np.zeros(3)
    ukf.P = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, -1.0]])  # indefinite
    ukf.predict(lambda S: S, np.eye(3) * 1e-3)
    assert events and "re-initialised" in events[0]
    assert np.all(np.isfinite(ukf.x)) and np.all(np.linalg.eigvalsh(ukf.P) > 0)
    ukf.P = np.full((3, 3), np.nan)
    ukf.update(lambda S: S[:, :1], np.zeros(1), np.eye(1), "x", 5.0)
    assert np.all(np.isfinite(ukf.P)) and len(events) >= 2


def test_ukf_angle_mean_and_residual_wrap_at_pi() -> None:
    ukf = UnscentedCore(2, alpha=0.5, angles=(0,))
    ukf.x = np.array([math.pi - 0.01, 0.0])
    ukf.P = np.diag([0.02**2, 1.0])
    ukf.predict(lambda S: S + np.array([0.03, 0.0]), np.eye(2) * 1e-8)
    assert ukf.x[0] == pytest.approx(-math.pi + 0.02, abs=1e-6)
    assert ukf.P[0, 0] == pytest.approx(0.02**2, rel=1e-3)  # no 2 pi blow-up
    res = ukf.update(lambda S: S[:, :1], np.array([math.pi - 0.005]), np.eye(1) * 0.02**2, "psi", 5.0, z_angles=(0,))
    assert res.accepted and abs(res.innovation[0]) < 0.05


# --- KPKA -------------------------------------------------------------------------------------

def test_kpka_gain_shape() -> None:
    A, B = 0.4, 2.0
    assert kpka_gain(10.0, None, A, B) == 0.0
    assert kpka_gain(10.0, 10.0, A, B) == pytest.approx(A)
    assert kpka_gain(10.0 + 1 / math.sqrt(B), 10.0, A, B) == pytest.approx(A / math.e)
    assert kpka_gain(9.0, 10.0, A, B) == pytest.approx(kpka_gain(11.0, 10.0, A, B))
    assert kpka_gain(20.0, 10.0, A, B) < 1e-80


def test_kpka_detects_the_moment_acceleration_starts_to_change() -> None:
    rate = 50.0
    det = AccelChangeDetector(rate, threshold_mps2=0.5)
    rng = np.random.default_rng(1)
    hits = []
    for k in range(int(60 * rate)):
        t = k / rate
        a = (2.0 if 30.0 <= t < 50.0 else 0.0) + rng.normal(0, 0.05)  # step from 30 to 50 s (thesis Table 5.1)
        if det.push(t, a):
            hits.append(t)
    assert len(hits) == 2
    assert 30.0 < hits[0] < 30.5 and 50.0 < hits[1] < 50.5


def test_kpka_adds_f_to_the_gain_after_t_d() -> None:
    params = dataclasses.replace(PARAMS, kpka_a=0.3, kpka_b_per_s2=0.5, kpka_detect_mps2=0.5)
    noise = _noise(0.05)
    plain, kp = LkfCore(noise, params), KpkaCore(noise, params, 50.0)
    for c in (plain, kp):
        c.init(0.0, 0.5, 0.0)
    dt = 0.02
    for k in range(int(40 / dt)):
        t = k * dt
        f = 1.0 if t >= 20.0 else 0.0
        for c in (plain, kp):
            c.predict(t, dt, f)
    assert kp.detector.t_d is not None and 20.0 < kp.detector.t_d < 20.6
    # same prior; the KPKA update moves the speed further by f(t) * innovation
    kp.x, kp.P = plain.x.copy(), plain.P.copy()
    kp.t = kp.detector.t_d + 0.5
    f_t = kpka_gain(kp.t, kp.detector.t_d, params.kpka_a, params.kpka_b_per_s2)
    v0 = plain.speed
    plain.update_speed(v0 + 1.0, 0.1**2, "gnss.speed", 1e9)
    kp.update_speed(v0 + 1.0, 0.1**2, "gnss.speed", 1e9)
    assert kp.speed - plain.speed == pytest.approx(f_t * 1.0, rel=1e-9)
    assert f_t > 0.2


# --- IKF --------------------------------------------------------------------------------------

def test_ikf_counts_distance_only_after_three_active_epochs() -> None:
    rule = IkfDistanceRule(gamma=0.17, epochs=3)
    rng = np.random.default_rng(2)
    pos = np.zeros(2)
    # 20 s standstill: GNSS jitter of 1.5 m, quiet accelerometer (activity 0.03 m/s^2)
    for _ in range(20):
        for _ in range(50):
            rule.accumulate(rng.normal(0, 0.03))
        d = rule.epoch(pos + rng.normal(0, 1.5, 2))
    assert d == 0.0
    # driving at 10 m/s with vibration 0.3 m/s^2: the first two epochs still count zero
    counted = []
    for _k in range(10):
        pos = pos + np.array([10.0, 0.0])
        for _ in range(50):
            rule.accumulate(rng.normal(0, 0.3))
        counted.append(rule.epoch(pos))
    assert counted[0] == 0.0 and counted[1] == 0.0
    assert counted[2] > 5.0
    assert counted[-1] == pytest.approx(80.0, abs=15.0)


def test_ikf_gamma_separates_low_and_moderate_dynamics() -> None:
    for gamma, expect in ((0.05, True), (0.18, False)):
        rule = IkfDistanceRule(gamma=gamma, epochs=3)
        for k in range(6):
            for _ in range(50):
                rule.accumulate(0.1)  # activity 0.1 m/s^2
            rule.epoch(np.array([3.0 * k, 0.0]))
        assert (rule.distance > 0) is expect


# --- PF ---------------------------------------------------------------------------------------

def test_systematic_resampling_is_proportional() -> None:
    w = np.array([0.1, 0.2, 0.3, 0.4])
    idx = systematic_resample(np.repeat(w / 25, 25), 0.5)
    counts = np.bincount(idx // 25, minlength=4)
    assert list(counts) == [10, 20, 30, 40]


def test_particle_filter_converges_to_the_ukf_on_a_gaussian_case() -> None:
    dt = 0.1
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = np.diag([1e-4, 1e-2])
    R = np.eye(1) * 0.25
    x0, P0 = np.array([0.0, 1.0]), np.diag([1.0, 0.5])
    ukf = UnscentedCore(2)
    ukf.x, ukf.P = x0.copy(), P0.copy()
    pf = ParticleCore(2, 20000, seed=3, ess_threshold=0.5, roughening=1.0)
    pf.x, pf.P = x0.copy(), P0.copy()
    pf.reinit()
    rng = np.random.default_rng(4)
    truth = x0 + rng.normal(size=2) * np.sqrt(np.diag(P0))
    for k in range(100):
        truth = F @ truth + rng.normal(size=2) * np.sqrt(np.diag(Q))
        for c in (ukf, pf):
            c.predict(lambda S: S @ F.T, Q)
        if k % 5 == 4:
            z = truth[:1] + rng.normal(size=1) * 0.5
            for c in (ukf, pf):
                c.update(lambda S: S[:, :1], z, R, "pos", 1e9)
    std = np.sqrt(np.diag(ukf.P))
    assert np.all(np.abs(pf.x - ukf.x) < 0.15 * std)
    assert np.allclose(np.sqrt(np.diag(pf.P)), std, rtol=0.15)
    assert pf.resamples > 0


# --- registry and gate -------------------------------------------------------------------------

def _setup(cfg: Config, name: str) -> FilterSetup:
    return FilterSetup(50.0, 1, ImuNoise.from_config(cfg.noise), LocalFrame(), filter_params(cfg, name))


def test_every_builtin_filter_is_created_by_name() -> None:
    cfg = Config()
    for name in filter_names():
        assert create_filter(name, _setup(cfg, name)).name == name
    with pytest.raises(KeyError, match="unknown filter"):
        create_filter("nope", _setup(cfg, "lkf"))
    register_filter("test-alias", lambda s: create_filter("ekf", s), PlanarParams)
    try:
        assert "test-alias" in filter_names()
        assert create_filter("test-alias", _setup(cfg, "test-alias")).name == "ekf"
    finally:
        unregister_filter("test-alias")
    assert "test-alias" not in filter_names()


def test_a_filter_refuses_another_filters_params() -> None:
    cfg = Config()
    with pytest.raises(TypeError, match="needs FilterSetup.params of type PlanarParams, got UkfParams"):
        create_filter("lkf", _setup(cfg, "ukf"))
    with pytest.raises(TypeError, match="got NoneType"):
        create_filter("ins", FilterSetup(50.0, 1, ImuNoise.from_config(cfg.noise), LocalFrame()))


def test_gate_test_ratio_convention() -> None:
    r = gate_test("x", np.array([5.0]), np.array([[1.0]]), 5.0)
    assert r.test_ratio == pytest.approx(1.0) and r.accepted and r.nis == pytest.approx(25.0)
    r = gate_test("x", np.array([5.1]), np.array([[1.0]]), 5.0)
    assert not r.accepted
    r = gate_test("x", np.array([np.nan]), np.array([[1.0]]), 5.0)
    assert not r.accepted
