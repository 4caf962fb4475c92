"""Measurement models of the INS filter: innovation y = predicted - measured, H, R.

All models use the conventions of :mod:`navd.estimation.filters.ins.ekf`.  The body
frame of the mechanisation is the IMU frame rotated by the configured
mounting (nominally the vehicle frame, forward-right-down); ``mount`` holds the
residual pitch/yaw misalignment between it and the true vehicle frame, which
only NHC and the odometer see.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.ekf import IA, IBG, IL, ILX, IM, IP, ISG, ISO, IT, IV, NX, InsEkf, skew
from navd.estimation.filters.ins.mechanization import Vec3


def _cross(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """np.cross of two 3-vectors: its products and differences (the same bits) without its argument
    handling, which costs ten times the arithmetic."""
    a0, a1, a2 = (float(v) for v in a)
    b0, b1, b2 = (float(v) for v in b)
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def mount_dcm(pitch: float, yaw: float) -> np.ndarray:
    """C_vb of the residual misalignment: C_vb = exp(-[mu x]), mu = (0, pitch, yaw)."""
    mu = np.array((0.0, pitch, yaw))
    a = float(np.linalg.norm(mu))
    if a < 1e-12:
        return np.eye(3)
    k = skew(mu / a)
    return np.eye(3) - math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)


def gnss_position(f: InsEkf, lat: float, lon: float, h: float, sigma_ne_m: float, sigma_d_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GNSS antenna position; the fix is the antenna at the IMU time of its epoch minus the time offset
    (state IT): p(t - dt) = p(t) - v dt."""
    x = f.x
    C = f.dcm()
    l_n = C @ np.asarray(f.p.antenna_lever_arm_m)
    rm, rn = earth.radii(x.lat)
    v = x.v
    to = x.time_offset
    y = np.array(
        (
            (x.lat - lat) * (rm + x.h) + l_n[0] - v[0] * to,
            (x.lon - lon) * (rn + x.h) * math.cos(x.lat) + l_n[1] - v[1] * to,
            -(x.h - h) + l_n[2] - v[2] * to,
        )
    )
    H = np.zeros((3, NX))
    H[:, IP:IP + 3] = np.eye(3)
    H[:, IA:IA + 3] = skew(l_n)
    if f.p.time_offset_std_s > 0.0:
        H[:, IT] = v  # y = dp + v (offset_true - offset_est)
    R = np.diag((sigma_ne_m**2, sigma_ne_m**2, sigma_d_m**2))
    return y, H, R


def gnss_velocity(f: InsEkf, v_ned: np.ndarray, sigma_h: float, sigma_v: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GNSS velocity (NED; the down row is dropped when sigma_v is None)."""
    x = f.x
    C = f.dcm()
    lb = np.asarray(f.p.antenna_lever_arm_m)
    w = np.asarray(f.last_omega_b)
    wl_n = C @ _cross(f.last_omega_b, f.p.antenna_lever_arm_m)
    v_pred = np.asarray(x.v) + wl_n
    H = np.zeros((3, NX))
    H[:, IV:IV + 3] = np.eye(3)
    H[:, IA:IA + 3] = skew(wl_n)
    CL = C @ skew(lb)
    H[:, IBG:IBG + 3] = -CL
    H[:, ISG:ISG + 3] = -CL * w
    y = v_pred - v_ned
    rdiag = [sigma_h**2, sigma_h**2, (sigma_v if sigma_v is not None else 1.0) ** 2]
    if sigma_v is None:
        return y[:2], H[:2], np.diag(rdiag[:2])
    return y, H, np.diag(rdiag)


def vehicle_velocity(f: InsEkf) -> tuple[np.ndarray, np.ndarray]:
    """Velocity of the wheel reference point in the (estimated) vehicle frame and its 3 x NX Jacobian."""
    x = f.x
    C = f.dcm()
    Cbn = C.T
    v_n = np.asarray(x.v)
    lo = np.asarray(f.p.odo_lever_arm_m) + np.array((0.0, 0.0, x.lever_z))
    w = np.asarray(f.last_omega_b)
    v_b = Cbn @ v_n + _cross(f.last_omega_b, lo.tolist())
    # the estimated forward part acts in yaw only: the axle turns with the body, but it does not pitch with it
    # (the body pitches on its suspension about a point between the axles, not about the rear axle)
    lx = x.lever_x
    v_b[1] += w[2] * lx
    Cvb = mount_dcm(x.mount[0], x.mount[1])
    v_v = Cvb @ v_b
    Jb = np.zeros((3, NX))
    Jb[:, IV:IV + 3] = Cbn
    Jb[:, IA:IA + 3] = -Cbn @ skew(v_n)
    L = skew(lo)
    Jb[:, IBG:IBG + 3] = -L
    Jb[:, ISG:ISG + 3] = -L * w
    Jb[:, IL] = (-w[1], w[0], 0.0)  # -(w x e_z): the lever's down part (true - estimate)
    Jb[1, IBG + 2] += lx
    Jb[1, ISG + 2] += lx * w[2]
    Jb[1, ILX] = -w[2]  # its forward part, lateral row only (yaw rate x offset)
    J = Cvb @ Jb
    if f.p.estimate_mounting:
        Jm = -skew(v_v)
        J[:, IM:IM + 2] = Jm[:, 1:3]
    return v_v, J


def nhc(f: InsEkf, sigma: float, sigma_vert: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero lateral and vertical velocity of the vehicle (two pseudo-measurements)."""
    v_v, J = vehicle_velocity(f)
    sv = sigma if sigma_vert is None else sigma_vert
    return v_v[1:3].copy(), J[1:3].copy(), np.diag((sigma**2, sv**2))


def odometer(f: InsEkf, speed_mps: float, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wheel speed = (1 + s_odo) * forward vehicle speed (sign taken from the INS)."""
    v_v, J = vehicle_velocity(f)
    k = 1.0 + f.x.s_odo
    meas = speed_mps if v_v[0] >= 0.0 else -abs(speed_mps)
    y = np.array((k * v_v[0] - meas,))
    H = k * J[0:1].copy()
    H[0, ISO] = -v_v[0]
    return y, H, np.array(((sigma**2,),))


def zupt(f: InsEkf, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    H = np.zeros((3, NX))
    H[:, IV:IV + 3] = np.eye(3)
    return np.asarray(f.x.v, dtype=float).copy(), H, np.eye(3) * sigma**2


def zaru(f: InsEkf, mean_rate_b: Vec3, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero angular rate at standstill: the compensated mean rate equals the Earth rate."""
    C = f.dcm()
    wie_b = C.T @ np.asarray(earth.omega_ie_n(f.x.lat))
    y = np.asarray(mean_rate_b) - wie_b
    H = np.zeros((3, NX))
    H[:, IBG:IBG + 3] = np.eye(3)
    return y, H, np.eye(3) * sigma**2


def heading_row(C: np.ndarray) -> np.ndarray:
    """d(yaw)/d(phi) for C_est = (I - [phi x]) C_true."""
    c0 = C[:, 0]
    den = C[0, 0] ** 2 + C[1, 0] ** 2
    S = skew(c0)
    return (C[0, 0] * S[1] - C[1, 0] * S[0]) / den


def yaw_of(C: np.ndarray) -> float:
    return math.atan2(C[1, 0], C[0, 0])


def heading(f: InsEkf, yaw_meas: float, sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    C = f.dcm()
    d = yaw_of(C) - yaw_meas
    d = (d + math.pi) % (2 * math.pi) - math.pi
    H = np.zeros((1, NX))
    H[0, IA:IA + 3] = heading_row(C)
    return np.array((d,)), H, np.array(((sigma**2,),))


def mag_yaw(f: InsEkf, mag_b: Vec3, declination: float) -> float:
    """Tilt-compensated magnetic heading (to true north with the declination), rad."""
    C = f.dcm()
    yaw = yaw_of(C)
    cy, sy = math.cos(yaw), math.sin(yaw)
    m_n = C @ np.asarray(mag_b)
    # rotate back by the yaw: the field in the levelled body frame
    mx = cy * m_n[0] + sy * m_n[1]
    my = -sy * m_n[0] + cy * m_n[1]
    return math.atan2(-my, mx) + declination
