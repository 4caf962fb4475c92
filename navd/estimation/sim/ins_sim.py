"""Seeded simulator of 3-D car drives (hills, banks, turns, stops) for INS tests.

Truth is built from smooth speed / heading / grade / bank profiles on a fine
grid; the vehicle moves along its forward axis (so NHC holds exactly at the
IMU), the IMU frame is the vehicle frame.  IMU increments come from the exact
inverse of the NED strapdown equations (Earth rate, transport rate, Coriolis,
normal gravity), then get turn-on biases, Gauss-Markov bias drift, scale
factors and white noise.  GNSS (antenna with a lever arm) at a fixed rate with
white noise and optional outage windows; wheel speed with a scale error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import euler_to_dcm


@dataclass(frozen=True)
class SimConfig:
    duration_s: float = 200.0
    imu_rate_hz: float = 50.0
    oversample: int = 4
    lat0_deg: float = 40.0
    lon0_deg: float = -105.0
    h0_m: float = 1600.0
    stop_s: float = 0.0  # standstill at the start
    mean_speed_mps: float = 12.0
    # IMU errors (1 sigma)
    gyro_bias_sigma_radps: float = 0.05 * math.pi / 180
    accel_bias_sigma_mps2: float = 0.02
    gyro_arw_rad_sqrts: float = 0.2 * math.pi / 180 / 60 * 10
    accel_vrw_mps_sqrts: float = 0.02
    gyro_bias_gm_sigma_radps: float = 10.0 * math.pi / 180 / 3600
    accel_bias_gm_sigma_mps2: float = 2e-3
    bias_tau_s: float = 300.0
    gyro_scale_sigma: float = 1000e-6
    accel_scale_sigma: float = 1000e-6
    # GNSS / wheel
    gnss_rate_hz: float = 1.0
    gnss_pos_sigma_m: float = 1.0
    gnss_vel_sigma_mps: float = 0.1
    lever_arm_m: tuple[float, float, float] = (0.5, -0.3, -1.0)
    outages: tuple[tuple[float, float], ...] = ()
    wheel_rate_hz: float = 10.0
    wheel_scale: float = 0.01
    wheel_sigma_mps: float = 0.05
    hills: bool = True
    mount_pitch_yaw_rad: tuple[float, float] = (0.0, 0.0)  # IMU residual misalignment (filter convention)


@dataclass
class SimData:
    t: np.ndarray  # IMU epochs (end of each interval), s
    dtheta: np.ndarray  # (n, 3) raw gyro increments, rad
    dv: np.ndarray  # (n, 3) raw accel increments, m/s
    lat: np.ndarray  # truth at IMU epochs (rad, rad, m)
    lon: np.ndarray
    h: np.ndarray
    v_ned: np.ndarray  # (n, 3)
    rpy: np.ndarray  # (n, 3) roll, pitch, yaw (rad), C_nb = Rz Ry Rx
    gnss_t: np.ndarray
    gnss_lla: np.ndarray  # (m, 3) antenna lat rad, lon rad, h m
    gnss_v_ned: np.ndarray
    wheel_t: np.ndarray
    wheel_mps: np.ndarray
    gyro_bias: np.ndarray  # (n, 3) true total bias
    accel_bias: np.ndarray
    cfg: SimConfig = field(default_factory=SimConfig)


def _smooth_noise(rng: np.random.Generator, t: np.ndarray, n_terms: int, period_min: float, period_max: float) -> np.ndarray:
    """Sum of random sinusoids, unit-ish amplitude."""
    out = np.zeros_like(t)
    for _ in range(n_terms):
        per = rng.uniform(period_min, period_max)
        out += math.sqrt(2.0 / n_terms) * np.sin(2 * math.pi * t / per + rng.uniform(0, 2 * math.pi))
    return out


def _profiles(cfg: SimConfig, rng: np.random.Generator, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Speed (m/s), heading, pitch, roll (rad) on the fine grid."""
    ramp = np.clip((t - cfg.stop_s) / 8.0, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)  # smoothstep start from standstill
    speed = ramp * cfg.mean_speed_mps * (1.0 + 0.35 * _smooth_noise(rng, t, 3, 25.0, 70.0))
    speed = np.maximum(speed, 0.0)
    # yaw rate: straight segments and turns (up to ~15 deg/s)
    yr = 0.12 * _smooth_noise(rng, t, 4, 15.0, 60.0) * ramp
    heading = rng.uniform(-math.pi, math.pi) + np.concatenate(([0.0], np.cumsum(0.5 * (yr[1:] + yr[:-1]) * np.diff(t))))
    if cfg.hills:
        pitch = 0.05 * _smooth_noise(rng, t, 3, 30.0, 90.0)  # ~ +-5 % grade
        roll = 0.02 * _smooth_noise(rng, t, 3, 20.0, 60.0) + 0.03 * yr * speed / 9.81  # bank + body roll in turns
    else:
        pitch = np.zeros_like(t)
        roll = np.zeros_like(t)
    return speed, heading, pitch, roll


def _dcm_array(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """C_nb = Rz(yaw) Ry(pitch) Rx(roll) for arrays of angles, shape (n, 3, 3)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    C = np.empty((len(roll), 3, 3))
    C[:, 0, 0] = cp * cy
    C[:, 0, 1] = sr * sp * cy - cr * sy
    C[:, 0, 2] = cr * sp * cy + sr * sy
    C[:, 1, 0] = cp * sy
    C[:, 1, 1] = sr * sp * sy + cr * cy
    C[:, 1, 2] = cr * sp * sy - sr * cy
    C[:, 2, 0] = -sp
    C[:, 2, 1] = sr * cp
    C[:, 2, 2] = cr * cp
    return C


def _radii_array(lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s2 = np.sin(lat) ** 2
    w2 = 1.0 - earth.WGS84_E2 * s2
    rn = earth.WGS84_A_M / np.sqrt(w2)
    return rn * (1.0 - earth.WGS84_E2) / w2, rn


def _gravity_array(lat: np.ndarray, h: np.ndarray) -> np.ndarray:
    return np.array([earth.gravity_mps2(float(a), float(b)) for a, b in zip(lat, h, strict=True)])


def simulate(cfg: SimConfig, seed: int) -> SimData:
    rng = np.random.default_rng(seed)
    dt_imu = 1.0 / cfg.imu_rate_hz
    n = int(round(cfg.duration_s * cfg.imu_rate_hz))
    m = cfg.oversample
    tf = np.arange(n * m + 1) * (dt_imu / m)
    speed, yaw, pitch, roll = _profiles(cfg, rng, tf)

    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    v_ned = speed[:, None] * np.stack((cp * cy, cp * sy, -sp), axis=1)
    # position: trapezoid on the fine grid (geodetic)
    lat = np.empty_like(tf)
    lon = np.empty_like(tf)
    h = np.empty_like(tf)
    lat[0], lon[0], h[0] = math.radians(cfg.lat0_deg), math.radians(cfg.lon0_deg), cfg.h0_m
    dtf = dt_imu / m
    for k in range(1, len(tf)):
        vm = 0.5 * (v_ned[k] + v_ned[k - 1])
        h[k] = h[k - 1] - vm[2] * dtf
        hm = 0.5 * (h[k] + h[k - 1])
        rm, rn = earth.radii(lat[k - 1])
        lat[k] = lat[k - 1] + vm[0] / (rm + hm) * dtf
        lon[k] = lon[k - 1] + vm[1] / ((rn + hm) * math.cos(0.5 * (lat[k] + lat[k - 1]))) * dtf
    a_ned = np.gradient(v_ned, tf, axis=0)
    rd, pd, yd = (np.gradient(x, tf) for x in (roll, pitch, yaw))

    C_all = _dcm_array(roll, pitch, yaw)
    cr, sr = np.cos(roll), np.sin(roll)
    w_nb = np.stack((rd - yd * sp, pd * cr + yd * sr * cp, -pd * sr + yd * cr * cp), axis=1)
    W = earth.OMEGA_IE_RADPS
    wie = np.stack((W * np.cos(lat), np.zeros_like(lat), -W * np.sin(lat)), axis=1)
    rm_a, rn_a = _radii_array(lat)
    wen = np.stack((v_ned[:, 1] / (rn_a + h), -v_ned[:, 0] / (rm_a + h), -v_ned[:, 1] * np.tan(lat) / (rn_a + h)), axis=1)
    w_ib = w_nb + np.einsum("kji,kj->ki", C_all, wie + wen)
    g = np.zeros((len(tf), 3))
    g[:, 2] = _gravity_array(lat, h)
    f_b = np.einsum("kji,kj->ki", C_all, a_ned + np.cross(2 * wie + wen, v_ned) - g)

    # increments: trapezoid over each IMU interval of the fine grid
    def incr(x: np.ndarray) -> np.ndarray:
        mid = 0.5 * (x[1:] + x[:-1]) * dtf
        return mid.reshape(n, m, 3).sum(axis=1)

    dth_true = incr(w_ib)
    dv_true = incr(f_b)
    C_vb = _mount(cfg)
    if cfg.mount_pitch_yaw_rad != (0.0, 0.0):
        # the IMU measures in its own (misaligned) frame: v_b = C_vb^T v_v
        dth_true = dth_true @ C_vb
        dv_true = dv_true @ C_vb
    t = (np.arange(n) + 1) * dt_imu
    idx = (np.arange(n) + 1) * m

    # sensor errors
    bg0 = rng.normal(0.0, cfg.gyro_bias_sigma_radps, 3)
    ba0 = rng.normal(0.0, cfg.accel_bias_sigma_mps2, 3)
    phi = math.exp(-dt_imu / cfg.bias_tau_s)
    gm_g = np.zeros((n, 3))
    gm_a = np.zeros((n, 3))
    eg = rng.normal(0.0, 1.0, (n, 3)) * cfg.gyro_bias_gm_sigma_radps * math.sqrt(1 - phi * phi)
    ea = rng.normal(0.0, 1.0, (n, 3)) * cfg.accel_bias_gm_sigma_mps2 * math.sqrt(1 - phi * phi)
    xg = rng.normal(0.0, cfg.gyro_bias_gm_sigma_radps, 3)
    xa = rng.normal(0.0, cfg.accel_bias_gm_sigma_mps2, 3)
    for k in range(n):
        xg = phi * xg + eg[k]
        xa = phi * xa + ea[k]
        gm_g[k] = xg
        gm_a[k] = xa
    bg = bg0 + gm_g
    ba = ba0 + gm_a
    sg = rng.normal(0.0, cfg.gyro_scale_sigma, 3)
    sa = rng.normal(0.0, cfg.accel_scale_sigma, 3)
    dtheta = dth_true * (1 + sg) + bg * dt_imu + rng.normal(0.0, cfg.gyro_arw_rad_sqrts * math.sqrt(dt_imu), (n, 3))
    dv = dv_true * (1 + sa) + ba * dt_imu + rng.normal(0.0, cfg.accel_vrw_mps_sqrts * math.sqrt(dt_imu), (n, 3))

    # GNSS at the antenna
    gt = np.arange(1.0 / cfg.gnss_rate_hz, cfg.duration_s + 1e-9, 1.0 / cfg.gnss_rate_hz)
    keep = np.array([not any(a <= tt < b for a, b in cfg.outages) for tt in gt], dtype=bool)
    gt = gt[keep]
    gl = np.empty((len(gt), 3))
    gv = np.empty((len(gt), 3))
    lever = np.asarray(cfg.lever_arm_m)
    for j, tt in enumerate(gt):
        k = int(round(tt / dtf))
        C = np.array(euler_to_dcm(roll[k], pitch[k], yaw[k]))
        ln = C @ lever
        dn, de, dd = ln + rng.normal(0.0, cfg.gnss_pos_sigma_m, 3) * (1.0, 1.0, 1.5)
        gl[j] = earth.geodetic_add_ned(lat[k], lon[k], h[k], dn, de, dd)
        w_b = w_ib[k] - C.T @ np.array(earth.omega_ie_n(lat[k]))
        gv[j] = v_ned[k] + C @ np.cross(w_b, lever) + rng.normal(0.0, cfg.gnss_vel_sigma_mps, 3)

    wt = np.arange(1.0 / cfg.wheel_rate_hz, cfg.duration_s + 1e-9, 1.0 / cfg.wheel_rate_hz)
    wk = np.round(wt / dtf).astype(int)
    wheel = np.abs(speed[wk] * (1 + cfg.wheel_scale) + rng.normal(0.0, cfg.wheel_sigma_mps, len(wt)))

    return SimData(
        t=t, dtheta=dtheta, dv=dv, lat=lat[idx], lon=lon[idx], h=h[idx], v_ned=v_ned[idx],
        rpy=np.stack((roll[idx], pitch[idx], yaw[idx]), axis=1), gnss_t=gt, gnss_lla=gl, gnss_v_ned=gv,
        wheel_t=wt, wheel_mps=wheel, gyro_bias=bg, accel_bias=ba, cfg=cfg,
    )


def attitude_error(C_est: np.ndarray, C_true: np.ndarray) -> np.ndarray:
    """phi with C_est = (I - [phi x]) C_true (rad)."""
    M = C_est @ C_true.T
    A = 0.5 * (M - M.T)
    return np.array((-A[2, 1], -A[0, 2], -A[1, 0]))


def _mount(cfg: SimConfig) -> np.ndarray:
    from navd.estimation.filters.ins.aiding import mount_dcm

    return mount_dcm(*cfg.mount_pitch_yaw_rad)


def sim_params(cfg: SimConfig, **overrides: object) -> InsParams:
    """Filter parameters that match the simulator's error model (for consistency tests)."""
    from dataclasses import replace

    p = InsParams(
        accel_vrw_mps_sqrts=cfg.accel_vrw_mps_sqrts,
        gyro_arw_rad_sqrts=cfg.gyro_arw_rad_sqrts,
        accel_bias_sigma_mps2=cfg.accel_bias_gm_sigma_mps2,
        gyro_bias_sigma_radps=cfg.gyro_bias_gm_sigma_radps,
        accel_bias_tau_s=cfg.bias_tau_s,
        gyro_bias_tau_s=cfg.bias_tau_s,
        accel_scale_sigma=cfg.accel_scale_sigma,
        gyro_scale_sigma=cfg.gyro_scale_sigma,
        accel_scale_tau_s=1e6,
        gyro_scale_tau_s=1e6,
        accel_bias_init_sigma_mps2=math.hypot(cfg.accel_bias_sigma_mps2, cfg.accel_bias_gm_sigma_mps2),
        gyro_bias_init_sigma_radps=math.hypot(cfg.gyro_bias_sigma_radps, cfg.gyro_bias_gm_sigma_radps),
        antenna_lever_arm_m=cfg.lever_arm_m,
        gnss_pos_sigma_floor_m=0.01,
        gnss_vel_sigma_floor_mps=0.01,
        cov_interval_s=1.0 / cfg.imu_rate_hz,
        nhc_sigma_mps=0.05,
        odo_scale_sigma=0.02,
    )
    return replace(p, **overrides)  # type: ignore[arg-type]
