"""INS building blocks: WGS-84 Earth model, rotations, strapdown mechanisation against exact truth.

The mechanisation tests drive one InsFilter object with predict() only (no
measurement, no engine logic: a unit test of the strapdown equations), started
exactly at the simulator's truth.  Everything with measurements runs through
the Engine (tests/test_ins_filter.py, test_ins_consistency.py, test_ins_drive.py).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from navd.estimation.base import FilterSetup, ImuStep
from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import (
    dcm_to_euler,
    euler_to_dcm,
    euler_to_quat,
    qmul,
    quat_to_dcm,
    rotvec_to_quat,
)
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.estimation.sim.ins_sim import SimConfig, SimData, attitude_error, sim_params, simulate

IDEAL = SimConfig(
    duration_s=120.0, imu_rate_hz=50.0, gyro_bias_sigma_radps=0.0, accel_bias_sigma_mps2=0.0, gyro_arw_rad_sqrts=0.0,
    accel_vrw_mps_sqrts=0.0, gyro_bias_gm_sigma_radps=0.0, accel_bias_gm_sigma_mps2=0.0, gyro_scale_sigma=0.0,
    accel_scale_sigma=0.0, gnss_rate_hz=1e-3, outages=(),
)


def _predict_only(data: SimData, p: InsParams) -> np.ndarray:
    """Position (NED m), velocity (NED m/s) and attitude (rad) errors of pure mechanisation from truth."""
    cfg = data.cfg
    origin = LocalFrame(math.degrees(data.lat[0]), math.degrees(data.lon[0]), float(data.h[0]))
    noise = ImuNoise(p.accel_vrw_mps_sqrts, p.gyro_arw_rad_sqrts, p.accel_bias_sigma_mps2, p.gyro_bias_sigma_radps,
                     p.accel_bias_tau_s, p.gyro_bias_tau_s)
    flt = InsFilter(FilterSetup(cfg.imu_rate_hz, 0, noise, origin), params=p)
    r, pi, y = data.rpy[0]
    x = Nominal(lat=float(data.lat[0]), lon=float(data.lon[0]), h=float(data.h[0]),
                v=tuple(float(v) for v in data.v_ned[0]), q=euler_to_quat(r, pi, y))  # type: ignore[arg-type]
    flt.initialize_nominal(float(data.t[0]), x, flt.kf.default_sigmas(0.0, 0.0, 0.0, 0.0))
    dt = 1.0 / cfg.imu_rate_hz
    zero = np.zeros(3)
    err = np.zeros((len(data.t), 9))
    for k in range(1, len(data.t)):
        flt.predict(ImuStep(float(data.t[k]), dt, zero, zero, data.dv[k], data.dtheta[k], zero, zero))
        xs = flt.kf.x
        rm, rn = earth.radii(xs.lat)
        err[k, 0] = (xs.lat - data.lat[k]) * (rm + xs.h)
        err[k, 1] = (xs.lon - data.lon[k]) * (rn + xs.h) * math.cos(xs.lat)
        err[k, 2] = -(xs.h - data.h[k])
        err[k, 3:6] = np.asarray(xs.v) - data.v_ned[k]
        err[k, 6:9] = attitude_error(np.array(quat_to_dcm(xs.q)), np.array(euler_to_dcm(*data.rpy[k])))
    return err


def test_normal_gravity_and_radii() -> None:
    # Somigliana normal gravity: equator 9.7803 m/s^2, pole 9.8322 m/s^2
    assert earth.gravity_mps2(0.0, 0.0) == pytest.approx(9.7803253, abs=1e-6)
    assert earth.gravity_mps2(math.pi / 2, 0.0) == pytest.approx(9.8321849, abs=1e-6)
    # free-air gradient about -3.086e-6 /s^2 per metre
    assert earth.gravity_mps2(0.7, 1000.0) - earth.gravity_mps2(0.7, 0.0) == pytest.approx(-3.086e-3, rel=0.01)
    rm, rn = earth.radii(0.0)
    assert rn == pytest.approx(earth.WGS84_A_M)
    assert rm == pytest.approx(earth.WGS84_A_M * (1 - earth.WGS84_E2))
    rm, rn = earth.radii(math.pi / 2)
    assert rm == pytest.approx(rn)


def test_ned_offset_round_trip() -> None:
    lat, lon, h = 0.7, -1.8, 1600.0
    p = earth.geodetic_add_ned(lat, lon, h, 120.0, -45.0, 3.0)
    d = earth.ned_offset_m(lat, lon, h, *p)
    assert d == pytest.approx((120.0, -45.0, 3.0), abs=0.05)


@pytest.mark.parametrize("rpy", [(0.1, -0.2, 2.5), (-0.5, 0.4, -3.0), (0.0, 0.0, 0.0)])
def test_euler_quaternion_dcm(rpy: tuple[float, float, float]) -> None:
    C = np.array(euler_to_dcm(*rpy))
    assert pytest.approx(np.eye(3), abs=1e-12) == C @ C.T
    assert dcm_to_euler(tuple(map(tuple, C))) == pytest.approx(rpy, abs=1e-12)  # type: ignore[arg-type]
    # composing with a small rotation vector about body z adds to yaw when level
    q = qmul(euler_to_quat(0.0, 0.0, rpy[2]), rotvec_to_quat(0.0, 0.0, 0.1))
    assert dcm_to_euler(quat_to_dcm(q))[2] == pytest.approx(math.remainder(rpy[2] + 0.1, 2 * math.pi), abs=1e-12)


@pytest.mark.parametrize("rate_hz", [25.0, 100.0])
def test_mechanisation_matches_exact_trajectory(rate_hz: float) -> None:
    """Error-free IMU on a hilly, turning drive: pure mechanisation stays within centimetres for 120 s."""
    cfg = replace(IDEAL, imu_rate_hz=rate_hz)
    data = simulate(cfg, 3)
    p = sim_params(cfg, nhc_sigma_mps=0.0)
    err = _predict_only(data, p)
    assert np.max(np.abs(err[:, :3])) < 0.02  # m
    assert np.max(np.abs(err[:, 3:6])) < 1e-3  # m/s
    assert np.max(np.abs(err[:, 6:9])) < 1e-5  # rad
    # the drive really has hills and turns
    assert np.ptp(data.h) > 5.0
    assert np.ptp(np.unwrap(data.rpy[:, 2])) > 1.0


def test_dropping_earth_rate_is_measurable() -> None:
    """Ignoring Earth rotation / transport rate in the mechanisation would show up in 60 s (guard the terms)."""
    cfg = replace(IDEAL, duration_s=60.0, mean_speed_mps=20.0)
    data = simulate(cfg, 5)
    p = sim_params(cfg, nhc_sigma_mps=0.0)
    import navd.estimation.filters.ins.mechanization as mech

    e_full_all = _predict_only(data, p)
    orig = mech.earth.omega_ie_n
    try:
        mech.earth.omega_ie_n = lambda lat: (0.0, 0.0, 0.0)  # type: ignore[assignment]
        e_flat_all = _predict_only(data, p)
    finally:
        mech.earth.omega_ie_n = orig  # type: ignore[assignment]
    e_full = np.max(np.hypot(e_full_all[:, 0], e_full_all[:, 1]))
    e_flat = np.max(np.hypot(e_flat_all[:, 0], e_flat_all[:, 1]))
    assert e_full < 0.01
    assert e_flat > 20 * e_full
