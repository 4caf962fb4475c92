"""INS building blocks: WGS-84 Earth model, rotations, strapdown mechanisation against exact truth."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.rotations import (
    dcm_to_euler,
    euler_to_dcm,
    euler_to_quat,
    qmul,
    quat_to_dcm,
    rotvec_to_quat,
)
from navd.estimation.sim.ins_sim import SimConfig, run_filter, sim_params, simulate

IDEAL = SimConfig(
    duration_s=120.0, imu_rate_hz=50.0, gyro_bias_sigma_radps=0.0, accel_bias_sigma_mps2=0.0, gyro_arw_rad_sqrts=0.0,
    accel_vrw_mps_sqrts=0.0, gyro_bias_gm_sigma_radps=0.0, accel_bias_gm_sigma_mps2=0.0, gyro_scale_sigma=0.0,
    accel_scale_sigma=0.0, gnss_rate_hz=1e-3, outages=(),
)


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
    r = run_filter(data, p, 3, init_pos_m=0.0, init_vel_mps=0.0, init_level_rad=0.0, init_heading_rad=0.0)
    assert np.max(np.abs(r.err[:, :3])) < 0.02  # m
    assert np.max(np.abs(r.err[:, 3:6])) < 1e-3  # m/s
    assert np.max(np.abs(r.err[:, 6:9])) < 1e-5  # rad
    # the drive really has hills and turns
    assert np.ptp(data.h) > 5.0
    assert np.ptp(np.unwrap(data.rpy[:, 2])) > 1.0


def test_dropping_earth_rate_is_measurable() -> None:
    """Ignoring Earth rotation / transport rate in the mechanisation would show up in 60 s (guard the terms)."""
    cfg = replace(IDEAL, duration_s=60.0, mean_speed_mps=20.0)
    data = simulate(cfg, 5)
    p = sim_params(cfg, nhc_sigma_mps=0.0)
    import navd.estimation.filters.ins.mechanization as mech

    r_full = run_filter(data, p, 5, init_pos_m=0.0, init_vel_mps=0.0, init_level_rad=0.0, init_heading_rad=0.0)
    orig = mech.earth.omega_ie_n
    try:
        mech.earth.omega_ie_n = lambda lat: (0.0, 0.0, 0.0)  # type: ignore[assignment]
        r_flat = run_filter(data, p, 5, init_pos_m=0.0, init_vel_mps=0.0, init_level_rad=0.0, init_heading_rad=0.0)
    finally:
        mech.earth.omega_ie_n = orig  # type: ignore[assignment]
    e_full = np.max(np.hypot(r_full.err[:, 0], r_full.err[:, 1]))
    e_flat = np.max(np.hypot(r_flat.err[:, 0], r_flat.err[:, 1]))
    assert e_full < 0.01
    assert e_flat > 20 * e_full
