"""A small, seeded simulator of a level-road car drive (for tests and benchmarks).

Truth: speed v(t) and yaw rate w(t) piecewise constant in acceleration / turn
rate per segment, integrated on a fine grid.  IMU (vehicle = body frame unless a
mounting is given): f_x = dv/dt, f_y = v w (centripetal), f_z = -g, gyro_z = w,
plus constant biases drawn from the configured bias std, white noise of the
configured densities (sensor + vehicle), and a Gauss-Markov road-grade
pseudo-bias on f_x.  GNSS at 1 Hz with white position / velocity noise and the
stds reported in the fix.  All noise from ``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navd.estimation.alignment import mounting_matrix
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.constants import STANDARD_GRAVITY_MPS2

G = STANDARD_GRAVITY_MPS2

# (duration s, forward acceleration m/s^2, yaw rate deg/s)
DEFAULT_PROFILE: tuple[tuple[float, float, float], ...] = (
    (20.0, 0.0, 0.0), (8.0, 1.5, 0.0), (15.0, 0.0, 0.0), (10.0, 0.0, 9.0), (10.0, 0.0, 0.0),
    (5.0, -1.0, 0.0), (10.0, 0.0, -12.0), (6.0, 1.0, 0.0), (20.0, 0.0, 0.0), (10.0, 0.0, 6.0),
    (12.0, -1.5, 0.0), (8.0, 0.0, 0.0), (6.0, 2.0, 0.0), (15.0, 0.0, 0.0),
)


@dataclass
class SimDrive:
    t_imu: np.ndarray
    accel: np.ndarray  # (n, 3) body frame
    gyro: np.ndarray  # (n, 3)
    truth_pos_en: np.ndarray  # (n, 2)
    truth_speed: np.ndarray
    truth_heading: np.ndarray  # rad, clockwise from north
    gnss: list[dict[str, float]] = field(default_factory=list)
    frame: LocalFrame = field(default_factory=lambda: LocalFrame(56.95, 24.1, 10.0))
    biases: dict[str, np.ndarray] = field(default_factory=dict)
    mag: np.ndarray | None = None  # (n, 3) body frame, uT

    def samples(self) -> list[Any]:
        """navd sample objects (ImuSample, GnssFix) in time order."""
        from navd.model.samples import GnssFix, ImuSample

        out: list[tuple[float, int, Any]] = []
        for i in range(len(self.t_imu)):
            mag = [float(v) for v in self.mag[i]] if self.mag is not None else None
            out.append((float(self.t_imu[i]), 0, ImuSample(
                t=float(self.t_imu[i]), accel_mps2=[float(v) for v in self.accel[i]],
                gyro_radps=[float(v) for v in self.gyro[i]], mag_ut=mag, seq=i)))
        for g in self.gnss:
            out.append((g["t"], 1, GnssFix(
                t=g["t"], quality=1, lat_deg=g["lat"], lon_deg=g["lon"], alt_m=g["alt"],
                vel_ne_mps=[g["vn"], g["ve"]], speed_mps=math.hypot(g["vn"], g["ve"]), num_sats=9, hdop=1.0,
                h_std_m=g["h_std"], v_std_m=2 * g["h_std"], vel_std_mps=g["vel_std"])))
        out.sort(key=lambda x: (x[0], x[1]))
        return [o[2] for o in out]


def simulate_drive(
    seed: int,
    noise: ImuNoise,
    profile: tuple[tuple[float, float, float], ...] = DEFAULT_PROFILE,
    imu_rate_hz: float = 100.0,
    gnss_rate_hz: float = 1.0,
    gnss_pos_std_m: float = 1.5,
    gnss_vel_std_mps: float = 0.1,
    heading0_deg: float = 30.0,
    mounting_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    gnss_outages: tuple[tuple[float, float], ...] = (),
    magnetometer: bool = False,
    mag_noise_ut: float = 0.3,
    warmup_bias_mps2: float = 0.0,
    warmup_tau_s: float = 300.0,
) -> SimDrive:
    rng = np.random.default_rng(seed)
    dt = 1.0 / imu_rate_hz
    T = sum(p[0] for p in profile)
    n = int(round(T * imu_rate_hz)) + 1
    t = np.arange(n) * dt
    acc = np.zeros(n)
    yr = np.zeros(n)
    t0 = 0.0
    for dur, a, wdeg in profile:
        m = (t >= t0) & (t < t0 + dur)
        acc[m] = a
        yr[m] = math.radians(wdeg)
        t0 += dur
    v = np.zeros(n)
    psi = np.zeros(n)
    pos = np.zeros((n, 2))
    psi[0] = math.radians(heading0_deg)
    for i in range(1, n):
        v[i] = max(v[i - 1] + acc[i - 1] * dt, 0.0)
        if v[i] == 0.0:
            acc[i - 1] = 0.0 if v[i - 1] == 0.0 else -v[i - 1] / dt
        psi[i] = psi[i - 1] + yr[i - 1] * dt
        vm = 0.5 * (v[i] + v[i - 1])
        pm = 0.5 * (psi[i] + psi[i - 1])
        pos[i] = pos[i - 1] + vm * dt * np.array([math.sin(pm), math.cos(pm)])
    yr[v == 0.0] = 0.0
    # sensor errors
    ba = rng.normal(0.0, max(noise.accel_bias_std, 1e-9), 3)
    bg = rng.normal(0.0, max(noise.gyro_bias_std, 1e-12), 3)
    sa = math.sqrt(noise.accel_density**2 + noise.vehicle_accel_density**2) * math.sqrt(imu_rate_hz)
    sg = math.sqrt(noise.gyro_density**2 + noise.vehicle_gyro_density**2) * math.sqrt(imu_rate_hz)
    grade = np.zeros(n)
    if noise.vehicle_accel_bias_std > 0:
        beta = math.exp(-dt / noise.vehicle_accel_bias_tau_s)
        q = noise.vehicle_accel_bias_std * math.sqrt(1 - beta * beta)
        grade[0] = rng.normal(0.0, noise.vehicle_accel_bias_std)
        e = rng.normal(0.0, q, n)
        for i in range(1, n):
            grade[i] = beta * grade[i - 1] + e[i]
    moving = v > 0.0
    f = np.zeros((n, 3))
    f[:, 0] = acc + grade * moving
    f[:, 1] = v * yr
    f[:, 2] = -G
    w = np.zeros((n, 3))
    w[:, 2] = yr
    # standstill: sensor noise only (engine idling adds little); moving: sensor + vehicle
    sa0 = noise.accel_density * math.sqrt(imu_rate_hz)
    sg0 = noise.gyro_density * math.sqrt(imu_rate_hz)
    mv = moving[:, None]
    f_meas = f + ba + rng.normal(0.0, 1.0, (n, 3)) * np.where(mv, sa, sa0)
    if warmup_bias_mps2:  # warm-up: a bias that settles exponentially after power-on (seed-brief section 1)
        f_meas[:, 0] += warmup_bias_mps2 * np.exp(-t / warmup_tau_s)
    w_meas = w + bg + rng.normal(0.0, 1.0, (n, 3)) * np.where(mv, sg, sg0)
    C_vb = mounting_matrix(list(mounting_rpy_deg))
    f_body = f_meas @ C_vb  # v = C b  =>  b = C^T v ; row form: b_row = v_row C
    w_body = w_meas @ C_vb
    frame = LocalFrame(56.95, 24.1, 10.0)
    drive = SimDrive(t, f_body, w_body, pos, v, psi, frame=frame, biases={"accel": ba, "gyro": bg})
    if magnetometer:
        # Earth field in NED (uT, no declination), seen in the level vehicle frame rotated by heading
        b_ned = np.array([17.0, 0.0, 47.0])
        c, s_ = np.cos(psi), np.sin(psi)
        m_v = np.stack([c * b_ned[0] + s_ * b_ned[1], -s_ * b_ned[0] + c * b_ned[1], np.full(n, b_ned[2])], axis=1)
        drive.mag = (m_v + rng.normal(0.0, mag_noise_ut, (n, 3))) @ C_vb
    step = int(round(imu_rate_hz / gnss_rate_hz))
    for i in range(step, n, step):
        tg = float(t[i])
        if any(a <= tg < b for a, b in gnss_outages):
            continue
        pe, pn = pos[i] + rng.normal(0.0, gnss_pos_std_m, 2)
        lat, lon, alt = frame.to_lla(np.array([pe, pn, rng.normal(0.0, 2 * gnss_pos_std_m)]))
        ve = v[i] * math.sin(psi[i]) + rng.normal(0.0, gnss_vel_std_mps)
        vn = v[i] * math.cos(psi[i]) + rng.normal(0.0, gnss_vel_std_mps)
        drive.gnss.append({"t": tg, "lat": lat, "lon": lon, "alt": alt, "ve": ve, "vn": vn,
                           "h_std": gnss_pos_std_m, "vel_std": gnss_vel_std_mps})
    return drive
