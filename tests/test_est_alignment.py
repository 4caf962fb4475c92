"""Alignment pieces: mounting, levelling, magnetometer heading, attitude KF rules, IMU steps, geodesy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navd.estimation.alignment import AttitudeKF, level_from_gravity, mag_heading, mounting_matrix, rot_zyx
from navd.estimation.geo import LocalFrame
from navd.estimation.imu_steps import ImuHistory, StepIntegrator
from navd.estimation.measurements import GnssAdmission, check_fix
from navd.estimation.noise import ImuNoise
from navd.model.samples import GnssFix

G = 9.80665


def test_mounting_of_the_bundled_drive_levels_its_imu() -> None:
    C = mounting_matrix([180.0, -6.79, 185.35])
    f_body = np.array([1.137571, 0.304006, 9.65955])  # first sample of drive_0708, at rest
    f_v = C @ f_body
    roll, pitch = level_from_gravity(f_v)
    assert math.degrees(abs(roll)) < 1.5 and math.degrees(abs(pitch)) < 0.5  # SOURCES.md: -1.18 / -0.04 deg
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("roll,pitch", [(0.0, 0.0), (3.0, -2.0), (-10.0, 5.0)])
def test_level_from_gravity_inverts_the_tilt(roll: float, pitch: float) -> None:
    C_nv = rot_zyx(math.radians(roll), math.radians(pitch), 0.7)
    f_v = C_nv.T @ np.array([0.0, 0.0, -G])
    r, p = level_from_gravity(f_v)
    assert math.degrees(r) == pytest.approx(roll, abs=1e-9) and math.degrees(p) == pytest.approx(pitch, abs=1e-9)


def test_tilt_compensated_magnetometer_heading() -> None:
    b_ned = np.array([17.0, 0.0, 47.0])
    for yaw in (0.0, 45.0, 170.0, -100.0):
        C_nv = rot_zyx(math.radians(4.0), math.radians(-3.0), math.radians(yaw))
        m_v = C_nv.T @ b_ned
        h = mag_heading(m_v, math.radians(4.0), math.radians(-3.0))
        assert math.degrees((h - math.radians(yaw) + math.pi) % (2 * math.pi) - math.pi) == pytest.approx(0, abs=1e-9)


def test_attitude_kf_gain_rule_and_standstill() -> None:
    kf = AttitudeKF(ImuNoise.from_allan(0.06, 2.3, 2.9e-4, 75, 300, 300).gyro_density, 0.1, 1000.0, 0.15)
    kf.init(0.0, 0.0, np.zeros(3), math.radians(1.0))
    f = np.array([0.0, 0.0, -G])
    assert not kf.update(f + np.array([2.0, 0, 0]), 5.0, 0.0, 0.5, stationary=False)  # speed changed > 0.15
    assert not kf.update(f, 5.0, 0.0, None, stationary=False)  # no speed information: no gain
    assert kf.update(f, 5.0, 0.0, 0.05, stationary=False)
    # standstill: Phi = I (a gyro reading does not rotate), Q reduced, accelerometer levels
    P0 = kf.P.copy()
    kf.predict(np.array([0.1, 0.0, 0.0]), 0.1, stationary=True)
    assert kf.roll_pitch() == pytest.approx((0.0, 0.0), abs=1e-12)
    assert np.all(np.diag(kf.P - P0) < 1e-9)
    tilt = rot_zyx(math.radians(2.0), 0.0, 0.0).T @ np.array([0.0, 0.0, -G])
    for _ in range(300):
        kf.predict(np.zeros(3), 0.1, stationary=True)
        kf.update(tilt, 0.0, 0.0, 0.0, stationary=True)
    assert math.degrees(kf.roll_pitch()[0]) == pytest.approx(2.0, abs=0.05)
    # moving: the gyro rotates the attitude
    kf.predict(np.array([math.radians(1.0), 0.0, 0.0]), 1.0, stationary=False)
    assert math.degrees(kf.roll_pitch()[0]) == pytest.approx(3.0, abs=0.06)


def test_step_integrator_is_exact_for_linear_signals_and_cuts_at_epochs() -> None:
    integ = StepIntegrator(0.02)
    steps = []
    for k in range(101):  # 100 Hz, f_x(t) = 2 t, w_z = 0.1
        t = k * 0.01
        steps += integ.add(t, (2.0 * t, 0.0, -G), (0.0, 0.0, 0.1), None, [0.513] if 0.5 < t <= 0.52 else [])
    on_grid = [s for s, g in steps if g]
    cut = [s for s, g in steps if not g]
    assert len(on_grid) == 50 and len(cut) == 1 and cut[0].t == pytest.approx(0.513)
    total = sum(float(s.dv_mps[0]) for s, _ in steps)
    assert total == pytest.approx(1.0, abs=1e-12)  # integral of 2t over [0, 1]
    s = on_grid[10]
    assert float(s.f_mps2[0]) == pytest.approx(2.0 * (s.t - 0.5 * s.dt), abs=1e-12)  # mean of a linear signal
    assert float(s.dtheta_prev_rad[2]) == pytest.approx(0.1 * 0.02, abs=1e-12)
    h = ImuHistory()
    for k in (0, 2, 1, 3):  # out of order
        h.push(k * 0.1, 1.0, 0.5)
    fx, wz = h.integrals(0.05, 0.25)
    assert fx == pytest.approx(0.2) and wz == pytest.approx(0.1)


def test_fix_checks_and_admission() -> None:
    good = GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0, alt_m=3.0, h_std_m=1.0, num_sats=8, hdop=1.0)
    assert check_fix(good, 4, 10.0).ok
    for bad, why in ((GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0, h_std_m=0.0), "bad_std"),
                     (GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0, h_std_m=math.nan), "bad_std"),
                     (GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0, h_std_m=1.0, num_sats=3), "few_sats"),
                     (GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0, hdop=20.0), "high_hdop"),
                     (GnssFix(t=0.0, quality=0), "no_fix")):
        c = check_fix(bad, 4, 10.0)
        assert not c.ok and c.reason == why
    # no std, no HDOP: used with the default std of its quality, flagged (issue 17), never dropped
    assert check_fix(GnssFix(t=0.0, quality=1, lat_deg=1.0, lon_deg=2.0), 4, 10.0).flags == ("no_accuracy",)
    adm = GnssAdmission(3.0)
    assert [adm.push(t, ok) for t, ok in ((0, True), (1, True), (2, False), (3, True), (5, True), (6, True))] == \
        [False, False, False, False, False, True]


def test_local_frame_round_trip() -> None:
    f = LocalFrame(40.0966, -105.1474, 1601.5)
    for enu in ((0.0, 0.0, 0.0), (1234.5, -987.6, 12.3), (-20000.0, 15000.0, -50.0)):
        lat, lon, alt = f.to_lla(enu)
        assert np.allclose(f.to_enu(lat, lon, alt), enu, atol=1e-6)


def test_noise_conversion_from_allan_units() -> None:
    n = ImuNoise.from_allan(0.06, 2.3, 2.9e-4, 75.0, 300.0, 300.0)
    assert n.accel_density == pytest.approx(0.001)  # 0.06 m/s/sqrt(h) = 0.001 m/s^2/sqrt(Hz)
    assert n.gyro_density == pytest.approx(math.radians(2.3) / 60.0)
    assert n.gyro_bias_std == pytest.approx(math.radians(75.0) / 3600.0)
