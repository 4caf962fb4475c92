"""The ins / ins-ukf filters: registry, engine protocol, alignment, gating, resets, mounting, odometer.

Unit tests call one filter object; everything on a simulated drive runs through
the Engine with ``navd evaluate``'s driver (:mod:`navd.study.sim_inputs`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ins_engine_run import run_ins

from navd.config import Config, filter_params
from navd.estimation.base import FilterSetup, GnssMeasurement, ImuStep, InitialState, create_filter
from navd.estimation.filters.ins import InsFilter, InsUkfFilter
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.estimation.sim.ins_sim import SimConfig, simulate
from navd.study import evaluate
from navd.study.outages import Outage
from navd.study.sim_inputs import sim_config, sim_inputs

DEG = math.pi / 180
ORIGIN = LocalFrame(40.0, -105.0, 1600.0)
# measured through the Engine (seeded, see the tests): velocity RMSE 1.37 vs 1.80 km/h with / without wheel
# speed, max error 14.8 m over 741 m (the 60 s error is cross-track: heading, which wheel speed cannot see)
ODO_VEL_RATIO_MAX = 0.85
ODO_DRIFT_MAX = 0.025
# ins-ukf vs ins: stds within 0.6 %, positions within 7.6 cm in a 20 s outage
UKF_STD_REL = 0.05
UKF_POS_DIFF_M = 0.15


def _setup() -> FilterSetup:
    cfg = Config()
    return FilterSetup(50.0, 1, ImuNoise.from_config(cfg.noise), ORIGIN, filter_params(cfg, "ins"), np.zeros(3))


def _init(heading: float, heading_std: float, vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> InitialState:
    return InitialState(
        t=0.0, roll_rad=0.0, pitch_rad=0.0, heading_rad=heading, heading_std_rad=heading_std, pos_enu_m=np.zeros(3),
        pos_std_m=1.0, vel_enu_mps=np.array(vel), vel_std_mps=0.1, gyro_bias_radps=np.zeros(3),
        accel_bias_mps2=np.zeros(3), static_f_mps2=np.array((0.0, 0.0, -9.8)),
    )


def _meas(t: float, enu: tuple[float, float, float], vel: tuple[float, float, float] | None, std: float = 1.0) -> GnssMeasurement:
    lat, lon, alt = ORIGIN.to_lla(np.array(enu))
    return GnssMeasurement(
        t=t, lat_deg=lat, lon_deg=lon, alt_m=alt, pos_enu_m=np.array(enu), pos_std_enu_m=np.array((std, std, 1.5 * std)),
        vel_enu_mps=None if vel is None else np.array(vel), vel_std_mps=0.1,
        speed_mps=None if vel is None else math.hypot(vel[0], vel[1]), course_rad=None, gate_sigma=5.0,
    )


def _level_step(t: float, dt: float = 0.02) -> ImuStep:
    f = np.array((0.0, 0.0, -9.80))
    w = np.zeros(3)
    return ImuStep(t, dt, f, w, f * dt, w * dt, np.zeros(3), np.zeros(3))


def test_registry_creates_both_filters() -> None:
    a = create_filter("ins", _setup())
    b = create_filter("ins-ukf", _setup())
    assert isinstance(a, InsFilter) and a.name == "ins"
    assert isinstance(b, InsUkfFilter) and b.name == "ins-ukf"
    assert a.kf.P.shape == (28, 28)


def test_initialize_and_solution_round_trip() -> None:
    flt = create_filter("ins", _setup())
    flt.initialize(_init(math.radians(30.0), math.radians(2.0), (5.0, 8.66, 0.0)))
    sol = flt.solution()
    assert sol.pos_enu_m == pytest.approx(np.zeros(3), abs=1e-6)
    assert sol.vel_enu_mps == pytest.approx(np.array((5.0, 8.66, 0.0)), abs=1e-9)
    assert math.degrees(sol.heading_rad) == pytest.approx(30.0, abs=1e-9)
    assert sol.pos_std_m == pytest.approx(1.0, rel=1e-6)
    assert "mount_pitch_deg" in sol.extra and "odo_scale" in sol.extra


def test_aligns_itself_on_the_gnss_course_when_heading_unknown() -> None:
    flt = create_filter("ins", _setup())
    assert isinstance(flt, InsFilter)
    flt.initialize(_init(0.0, math.pi))
    assert not flt.heading_known
    flt.predict(_level_step(0.02))
    res = flt.update_gnss(_meas(0.02, (0.0, 0.0, 0.0), (1.0, 1.0, 0.0)))  # 1.4 m/s: too slow to trust the course
    assert not flt.heading_known and not res[0].accepted
    flt.update_gnss(_meas(0.02, (3.0, -4.0, 0.0), (6.0, -6.0, 0.0)))  # driving south-east at 8.5 m/s
    assert flt.heading_known
    sol = flt.solution()
    assert math.degrees(sol.heading_rad) == pytest.approx(135.0, abs=0.1)
    assert sol.pos_enu_m[:2] == pytest.approx(np.array((3.0, -4.0)), abs=0.01)
    assert sol.vel_enu_mps[:2] == pytest.approx(np.array((6.0, -6.0)), abs=1e-6)
    assert any(k == "ins.aligned" for k, _ in flt.pop_events())


def test_gnss_glitch_is_gated_and_reset_moves_the_state() -> None:
    flt = create_filter("ins", _setup())
    flt.initialize(_init(0.0, math.radians(1.0)))
    for k in range(50):
        flt.predict(_level_step(0.02 * (k + 1)))
    good = flt.update_gnss(_meas(1.0, (0.5, 0.3, 0.0), (0.0, 0.0, 0.0)))
    assert good[0].kind == "gnss.pos" and good[0].accepted and good[0].test_ratio < 1.0
    before = flt.solution().pos_enu_m.copy()
    bad = flt.update_gnss(_meas(1.0, (100.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert not bad[0].accepted and bad[0].test_ratio > 1.0
    # (the velocity part of that fix still agrees and is fused: only mm of change)
    assert flt.solution().pos_enu_m == pytest.approx(before, abs=0.01)
    flt.reset_to_gnss(_meas(1.0, (100.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert flt.solution().pos_enu_m[:2] == pytest.approx(np.array((100.0, 0.0)), abs=1e-6)
    assert flt.solution().pos_std_m == pytest.approx(1.0, rel=1e-6)


def test_reset_heading_rotates_the_yaw_only() -> None:
    flt = create_filter("ins", _setup())
    flt.initialize(InitialState(
        t=0.0, roll_rad=0.03, pitch_rad=-0.02, heading_rad=0.2, heading_std_rad=0.05, pos_enu_m=np.zeros(3), pos_std_m=1.0,
        vel_enu_mps=np.zeros(3), vel_std_mps=0.1, gyro_bias_radps=np.zeros(3), accel_bias_mps2=np.zeros(3),
        static_f_mps2=np.zeros(3)))
    flt.reset_heading(0.0, 2.0, math.radians(3.0))
    sol = flt.solution()
    assert sol.heading_rad == pytest.approx(2.0, abs=1e-9)
    assert sol.roll_rad == pytest.approx(0.03, abs=1e-9) and sol.pitch_rad == pytest.approx(-0.02, abs=1e-9)
    # the published (vehicle) heading std includes the mounting-yaw state's
    assert sol.heading_std_rad == pytest.approx(math.hypot(math.radians(3.0), flt.p.mount_sigma_rad), rel=0.01)


def test_engine_runs_are_deterministic_and_filter_copies_independent() -> None:
    cfg = SimConfig(duration_s=40.0, imu_rate_hz=25.0, stop_s=10.0, hills=False)
    inp = sim_inputs(simulate(cfg, 4), sim_config(cfg))
    a, b = evaluate.run_filter("ins", inp, []), evaluate.run_filter("ins", inp, [])
    assert a.main is not None and b.main is not None and len(a.main) > 500
    assert np.array_equal(a.main.en_m, b.main.en_m) and np.array_equal(a.main.pos_std_m, b.main.pos_std_m)
    flt = create_filter("ins", _setup())
    flt.initialize(_init(0.0, 0.01))
    c = flt.copy()
    for k in range(10):
        c.predict(_level_step(0.02 * (k + 1)))
    assert flt.t == 0.0 and c.t == pytest.approx(0.2)


def test_mounting_misalignment_is_estimated() -> None:
    """IMU pitched 2 deg and yawed -1.5 deg against the car: coarse estimate, then the NHC states refine it."""
    cfg = SimConfig(duration_s=150.0, imu_rate_hz=25.0, stop_s=10.0, hills=False,
                    mount_pitch_yaw_rad=(2.0 * DEG, -1.5 * DEG), lever_arm_m=(0, 0, 0))
    inp = sim_inputs(simulate(cfg, 8), sim_config(cfg))
    flt, _ = run_ins(inp)
    x = flt.kf.x
    assert flt.mount_aligned
    assert math.degrees(x.mount[0]) == pytest.approx(2.0, abs=0.3)  # through the Engine: 1.99
    assert math.degrees(x.mount[1]) == pytest.approx(-1.5, abs=0.3)  # -1.43


def test_odometer_scale_factor_is_estimated() -> None:
    cfg = SimConfig(duration_s=130.0, imu_rate_hz=25.0, stop_s=10.0, hills=False, wheel_scale=0.015)
    data = simulate(cfg, 9)
    outage = Outage(70.0, 130.0, "custom")
    with_wheel = evaluate.run_filter("ins", sim_inputs(data, sim_config(cfg, wheel=True)), [outage]).cases[0].metrics
    without = evaluate.run_filter("ins", sim_inputs(data, sim_config(cfg, wheel=False)), [outage]).cases[0].metrics
    assert with_wheel.vel_rmse_kmh is not None and without.vel_rmse_kmh is not None
    # a 60 s outage: wheel speed with its estimated scale factor bounds the velocity (along-track) error
    assert with_wheel.vel_rmse_kmh < ODO_VEL_RATIO_MAX * without.vel_rmse_kmh, (with_wheel, without)
    assert with_wheel.pos_max_m is not None
    assert with_wheel.distance_m > 600.0
    assert with_wheel.pos_max_m < ODO_DRIFT_MAX * with_wheel.distance_m


def test_ukf_matches_ekf_on_the_same_drive() -> None:
    cfg = SimConfig(duration_s=60.0, imu_rate_hz=25.0, stop_s=10.0, hills=False)
    inp = sim_inputs(simulate(cfg, 2), sim_config(cfg, cov_interval_s=0.2))
    outage = Outage(40.0, 60.0, "custom")
    e = evaluate.run_filter("ins", inp, [outage]).cases[0].track
    u = evaluate.run_filter("ins-ukf", inp, [outage]).cases[0].track
    assert len(e) == len(u) > 400
    assert u.pos_std_m == pytest.approx(e.pos_std_m, rel=UKF_STD_REL)
    # same model, different propagation: the solutions differ by centimetres (errors are metres)
    assert float(np.max(np.hypot(*(u.en_m - e.en_m).T))) < UKF_POS_DIFF_M


def test_magnetometer_heading_is_tilt_compensated_and_gated() -> None:
    from navd.estimation.filters.ins import aiding
    from navd.estimation.filters.ins.rotations import euler_to_dcm

    flt = create_filter("ins", _setup())
    assert isinstance(flt, InsFilter)
    roll, pitch, yaw = 0.1, -0.15, 1.0
    flt.initialize(InitialState(
        t=0.0, roll_rad=roll, pitch_rad=pitch, heading_rad=yaw, heading_std_rad=math.radians(10.0), pos_enu_m=np.zeros(3),
        pos_std_m=1.0, vel_enu_mps=np.zeros(3), vel_std_mps=0.1, gyro_bias_radps=np.zeros(3),
        accel_bias_mps2=np.zeros(3), static_f_mps2=np.zeros(3)))
    m_n = np.array((20.0, 0.0, 45.0))  # field in NED (uT), pointing to magnetic north and down
    true_yaw = 1.1
    m_b = np.array(euler_to_dcm(roll, pitch, true_yaw)).T @ m_n
    # the attitude the filter holds has yaw 1.0: the tilt-compensated heading still reads 1.1
    assert aiding.mag_yaw(flt.kf, tuple(m_b), 0.0) == pytest.approx(true_yaw, abs=0.01)  # type: ignore[arg-type]
    ok = flt.update_heading(0.0, true_yaw, math.radians(2.0), gate_sd=3.0)
    assert ok.accepted and math.degrees(flt.solution().heading_rad) == pytest.approx(math.degrees(1.1), abs=0.6)
    bad = flt.update_heading(0.0, true_yaw + 1.5, math.radians(2.0), gate_sd=3.0)
    assert not bad.accepted


def test_accel_bias_uncertainty_is_not_forgotten_without_aiding() -> None:
    # the nominal accelerometer bias is held between updates, so its error (the turn-on part) does not
    # decay: 300 s of free inertial at rest keep its std (on a Gauss-Markov error it fell to 0.034 m/s^2
    # from 0.05 in 120 s), and it walks up to the spread of the bias itself (turn-on and in-run, in
    # quadrature), not beyond (0.052 m/s^2 at 300 s otherwise). The gyro bias stays Gauss-Markov
    from navd.estimation.filters.ins.ekf import IBA, IBG

    flt = create_filter("ins", _setup())
    assert isinstance(flt, InsFilter)
    flt.initialize(_init(0.0, math.radians(2.0)))
    flt.kf.flush_covariance()
    ba0, bg0 = math.sqrt(flt.kf.P[IBA, IBA]), math.sqrt(flt.kf.P[IBG, IBG])
    p = flt.p
    spread = math.hypot(p.accel_bias_init_sigma_mps2, p.accel_bias_sigma_mps2)
    assert spread - ba0 < 0.02 * ba0  # the walk reaches the bound within the run
    dt = 0.02
    for k in range(1, 15001):
        flt.predict(_level_step(k * dt, dt))
    flt.kf.flush_covariance()
    ba = math.sqrt(flt.kf.P[IBA, IBA])
    assert ba0 <= ba <= spread * (1.0 + 1e-4)  # (one covariance interval past the ceiling)
    assert ba > 0.5 * (ba0 + spread)  # it walked
    assert math.sqrt(flt.kf.P[IBG, IBG]) < 0.9 * bg0
