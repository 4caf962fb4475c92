"""Standstill: zero position and zero heading drift (10 minutes simulated; the real drive's first stop)."""

from __future__ import annotations

import math

import numpy as np

from navd.estimation.base import FilterSetup, ImuStep
from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import euler_to_dcm, euler_to_quat
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise

DEG = math.pi / 180


def _setup(p: InsParams) -> FilterSetup:
    noise = ImuNoise(p.accel_vrw_mps_sqrts, p.gyro_arw_rad_sqrts, p.accel_bias_sigma_mps2, p.gyro_bias_sigma_radps,
                     p.accel_bias_tau_s, p.gyro_bias_tau_s)
    return FilterSetup(rate_hz=50.0, seed=0, noise=noise, origin=LocalFrame(40.0, -105.0, 1600.0), params=p)


def test_ten_minute_standstill_has_no_position_or_heading_drift() -> None:
    """Engine protocol at a stop: set_stationary, then ZVU + zero-rate every 0.2 s, no GNSS position."""
    rng = np.random.default_rng(11)
    p = InsParams()
    flt = InsFilter(_setup(p))
    lat, lon, h = math.radians(40.0), math.radians(-105.0), 1600.0
    roll, pitch, yaw = 0.02, -0.05, 1.2  # parked on a slope
    flt.initialize_nominal(0.0, Nominal(lat=lat, lon=lon, h=h, q=euler_to_quat(roll, pitch, yaw)),
                           flt.kf.default_sigmas(1.0, 0.1, 0.5 * DEG, 1.0 * DEG, 0.05 * DEG))
    C = np.array(euler_to_dcm(roll, pitch, yaw))
    g = earth.gravity_mps2(lat, h)
    f_b = C.T @ np.array((0.0, 0.0, -g))
    w_b = C.T @ np.array(earth.omega_ie_n(lat))
    bg = np.array((0.02, -0.07, 0.17)) * DEG  # ~ 600 deg/h, like the drive's MEMS
    ba = np.array((0.03, -0.02, 0.05))
    dt = 0.02
    sol0 = flt.solution()
    flt.set_stationary(0.0, True)
    n = int(600.0 / dt)
    # engine idling: the per-sample vibration the bundled drive shows at its first stop
    f_noise = rng.normal(0.0, 1.0, (n, 3)) * np.array((0.07, 0.10, 0.14))
    w_noise = rng.normal(0.0, 1.0, (n, 3)) * np.array((0.4, 2.4, 0.1)) * DEG
    z = np.zeros(3)
    for k in range(n):
        t = (k + 1) * dt
        f = f_b + ba + f_noise[k]
        w = w_b + bg + w_noise[k]
        flt.set_stationary(t, True)
        flt.predict(ImuStep(t, dt, f, w, f * dt, w * dt, z, z))
        if k % 10 == 9:
            flt.update_zero_velocity(t, 0.02)
            flt.update_zero_rate(t, 0.05 * DEG)
    sol = flt.solution()
    moved = float(np.linalg.norm(sol.pos_enu_m - sol0.pos_enu_m))
    turned = abs(math.remainder(sol.heading_rad - sol0.heading_rad, 2 * math.pi))
    assert moved < 0.01, moved  # m
    assert math.degrees(turned) < 0.01, math.degrees(turned)
    assert float(np.linalg.norm(sol.vel_enu_mps)) < 0.01
    # the gyro bias was learnt at the stop (z axis: heading)
    assert abs(flt.kf.x.bg[2] - bg[2]) < 0.01 * DEG
    assert all(math.isfinite(v) for v in flt.kf.P.ravel())


def test_without_holds_the_heading_would_drift() -> None:
    """The same stop without ZVU/zero-rate updates: the unknown gyro bias turns the heading (guards the test above)."""
    p = InsParams()
    flt = InsFilter(_setup(p))
    lat = math.radians(40.0)
    flt.initialize_nominal(0.0, Nominal(lat=lat, lon=math.radians(-105.0), h=1600.0, q=euler_to_quat(0.0, 0.0, 1.2)),
                           flt.kf.default_sigmas(1.0, 0.1, 0.5 * DEG, 1.0 * DEG))
    g = earth.gravity_mps2(lat, 1600.0)
    C = np.array(euler_to_dcm(0.0, 0.0, 1.2))
    f_b = C.T @ np.array((0.0, 0.0, -g))
    w_b = C.T @ np.array(earth.omega_ie_n(lat)) + np.array((0.0, 0.0, 0.17 * DEG))
    z = np.zeros(3)
    for k in range(3000):
        t = (k + 1) * 0.02
        flt.predict(ImuStep(t, 0.02, f_b, w_b, f_b * 0.02, w_b * 0.02, z, z))
    assert math.degrees(abs(flt.solution().heading_rad - 1.2)) > 5.0


def _drive(flt: InsFilter, t0: float, seconds: float, accel_mps2: float, yaw: float, lat: float, stationary: bool) -> float:
    """Level straight driving along ``yaw`` with a constant forward acceleration and a noise-free IMU
    (as quiet as a stopped car), the engine saying ``stationary``; ZVU every 0.2 s as the engine does."""
    g = earth.gravity_mps2(lat, 1600.0)
    C = np.array(euler_to_dcm(0.0, 0.0, yaw))
    f_b = C.T @ np.array((accel_mps2 * math.cos(yaw), accel_mps2 * math.sin(yaw), -g))
    w_b = C.T @ np.array(earth.omega_ie_n(lat))
    z = np.zeros(3)
    t = t0
    for k in range(int(round(seconds / 0.02))):
        t = t0 + (k + 1) * 0.02
        flt.set_stationary(t, stationary)
        flt.predict(ImuStep(t, 0.02, f_b, w_b, f_b * 0.02, w_b * 0.02, z, z))
        if stationary and k % 10 == 9:
            flt.update_zero_velocity(t, 0.02)
            flt.update_zero_rate(t, 0.05 * DEG)
    return t


def test_a_standstill_is_refused_while_the_ins_moves_or_brakes() -> None:
    """The detector fires at a smooth constant 10 m/s and while braking smoothly (no GNSS speed in an
    outage): the filter refuses the standstill (no ZVU, speed kept); at rest it accepts it."""
    p = InsParams()
    flt = InsFilter(_setup(p))
    lat, yaw = math.radians(40.0), 0.3
    v0 = 10.0
    flt.initialize_nominal(0.0, Nominal(lat=lat, lon=math.radians(-105.0), h=1600.0,
                                        v=(v0 * math.cos(yaw), v0 * math.sin(yaw), 0.0), q=euler_to_quat(0.0, 0.0, yaw)),
                           flt.kf.default_sigmas(1.0, 0.1, 0.5 * DEG, 1.0 * DEG))
    t = _drive(flt, 0.0, 2.0, 0.0, yaw, lat, False)
    t = _drive(flt, t, 3.0, 0.0, yaw, lat, True)  # false standstill at constant speed
    sp = float(np.hypot(*flt.solution().vel_enu_mps[:2]))
    assert not flt.stationary and abs(sp - v0) < 0.05, sp
    assert flt.counters.get("zvu.vetoed") == 1 and "zvu.velocity.accepted" not in flt.counters
    # braking at 1 m/s^2 down to 0.5 m/s (no longer above still_max_speed_mps), the detector still
    # firing: the IMU shows the deceleration, still refused
    t = _drive(flt, t, 9.5, -1.0, yaw, lat, True)
    sp = float(np.hypot(*flt.solution().vel_enu_mps[:2]))
    assert not flt.stationary and abs(sp - 0.5) < 0.05, sp
    t = _drive(flt, t, 0.5, -1.0, yaw, lat, False)  # rolls to rest
    t = _drive(flt, t, 2.0, 0.0, yaw, lat, True)  # stopped: the standstill starts, the ZVU holds it
    assert flt.stationary and flt.counters.get("zvu.velocity.accepted", 0) >= 5
    assert float(np.hypot(*flt.solution().vel_enu_mps[:2])) < 0.05


def test_the_first_zero_rate_update_of_a_stop_waits_for_a_mean() -> None:
    """The engine's first zero-rate update comes one step into a stop: one step's rate (here the idle
    vibration's -2600 deg/h pitch-rate sample the bundled drive shows at its stop 261 s in) is no mean
    and must not move the gyro bias; the next update, 0.2 s on, averages the steps since the stop began."""
    p = InsParams()
    flt = InsFilter(_setup(p))
    lat = math.radians(40.0)
    flt.initialize_nominal(0.0, Nominal(lat=lat, lon=math.radians(-105.0), h=1600.0, q=euler_to_quat(0.0, 0.0, 1.2)),
                           flt.kf.default_sigmas(1.0, 0.1, 0.5 * DEG, 1.0 * DEG, 0.03 * DEG))
    C = np.array(euler_to_dcm(0.0, 0.0, 1.2))
    f_b = C.T @ np.array((0.0, 0.0, -earth.gravity_mps2(lat, 1600.0)))
    w_b = C.T @ np.array(earth.omega_ie_n(lat))
    spike = np.array((0.0, -2600.0 / 3600.0, 0.0)) * DEG
    z = np.zeros(3)
    dt = 0.02
    bg0 = float(flt.kf.x.bg[1])
    flt.set_stationary(dt, True)
    w = w_b + spike
    flt.predict(ImuStep(dt, dt, f_b, w, f_b * dt, w * dt, z, z))
    first = flt.update_zero_rate(dt, 0.05 * DEG)
    assert not first.accepted
    assert flt.kf.x.bg[1] == bg0  # untouched (the single spike would have moved it by ~ -2600 * P / (P + R))
    for k in range(2, 12):  # 0.2 s more at rest: the window now holds the spike and ten quiet steps
        t = k * dt
        flt.set_stationary(t, True)
        flt.predict(ImuStep(t, dt, f_b, w_b, f_b * dt, w_b * dt, z, z))
    second = flt.update_zero_rate(11 * dt, 0.05 * DEG)
    assert second.accepted
    moved_degph = math.degrees(float(flt.kf.x.bg[1]) - bg0) * 3600.0
    # the window mean is -2600/11 = -236 deg/h with a vibration std of about 2 * 750 / sqrt(11) = 450 deg/h:
    # the bias moves a little, not by the spike's share of 2600 deg/h
    assert abs(moved_degph) < 60.0, moved_degph
