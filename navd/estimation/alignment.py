"""Alignment: mounting rotation, static window statistics, coarse levelling, magnetometer
heading, and the quaternion attitude KF of seed-brief section 5.

Vehicle frame FRD; at rest the specific force is f = (g sin(theta), -g sin(phi) cos(theta),
-g cos(phi) cos(theta)) for pitch theta (nose up +) and roll phi (right side down +).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


def rot_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """C = Rz(yaw) Ry(pitch) Rx(roll): maps vectors of a frame with these Euler angles
    (relative to a reference frame) into the reference frame."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def mounting_matrix(mounting_rpy_deg: list[float] | tuple[float, ...]) -> np.ndarray:
    """Body (IMU) -> vehicle (FRD) matrix C_vb (v_vehicle = C_vb v_body) from ``[imu]
    mounting_rpy_deg`` = the roll, pitch, yaw (ZYX) that rotate the IMU frame into the vehicle
    frame: C_vb = (Rz(yaw) Ry(pitch) Rx(roll))^T (Groves' Euler_to_CTM convention, as used by
    the rtklibexplorer drive: [180, -6.79, 185.35] deg levels its IMU)."""
    r, p, y = (math.radians(a) for a in mounting_rpy_deg)
    return rot_zyx(r, p, y).T


def level_from_gravity(f_mean: np.ndarray) -> tuple[float, float]:
    """Roll, pitch (rad) of the vehicle frame from the mean static specific force (FRD)."""
    fx, fy, fz = (float(v) for v in f_mean)
    pitch = math.atan2(fx, math.hypot(fy, fz))
    roll = math.atan2(-fy, -fz)
    return roll, pitch


def mag_heading(mag: np.ndarray, roll: float, pitch: float, declination_rad: float = 0.0) -> float:
    """Tilt-compensated heading (rad, clockwise from true north) from a vehicle-frame
    magnetometer vector (calibrated)."""
    C = rot_zyx(roll, pitch, 0.0)  # vehicle -> levelled frame
    m = C @ np.asarray(mag, float)
    return math.atan2(-m[1], m[0]) + declination_rad


class WindowStats:
    """Running window of step-mean vectors (e.g. specific force, rate): O(1) mean and per-axis std.

    Sums are kept relative to the first value pushed (no cancellation for f_z ~ -g)."""

    def __init__(self, n: int) -> None:
        self.n = max(2, n)
        self.buf: deque[tuple[float, ...]] = deque()
        self.ref: tuple[float, ...] | None = None
        self.s: list[float] = []
        self.s2: list[float] = []

    def push(self, v: tuple[float, ...]) -> None:
        if self.ref is None:
            self.ref = v
            self.s = [0.0] * len(v)
            self.s2 = [0.0] * len(v)
        ref, s, s2 = self.ref, self.s, self.s2
        if len(v) == 6 and len(ref) == 6:
            self._push6(v, ref, s, s2)
            return
        d = [a - b for a, b in zip(v, ref, strict=True)]
        self.buf.append(tuple(d))
        if len(self.buf) > self.n:
            o = self.buf.popleft()
            for i, x in enumerate(d):
                y = o[i]
                s[i] += x - y
                s2[i] += x * x - y * y
        else:
            for i, x in enumerate(d):
                s[i] += x
                s2[i] += x * x

    def _push6(self, v: tuple[float, ...], ref: tuple[float, ...], s: list[float], s2: list[float]) -> None:
        """push() unrolled for the 6-vectors the engine uses every step (f, w): the same operations."""
        v0, v1, v2, v3, v4, v5 = v
        r0, r1, r2, r3, r4, r5 = ref
        x0, x1, x2, x3, x4, x5 = d = (v0 - r0, v1 - r1, v2 - r2, v3 - r3, v4 - r4, v5 - r5)
        buf = self.buf
        buf.append(d)
        if len(buf) > self.n:
            y0, y1, y2, y3, y4, y5 = buf.popleft()
            s[0] += x0 - y0
            s[1] += x1 - y1
            s[2] += x2 - y2
            s[3] += x3 - y3
            s[4] += x4 - y4
            s[5] += x5 - y5
            s2[0] += x0 * x0 - y0 * y0
            s2[1] += x1 * x1 - y1 * y1
            s2[2] += x2 * x2 - y2 * y2
            s2[3] += x3 * x3 - y3 * y3
            s2[4] += x4 * x4 - y4 * y4
            s2[5] += x5 * x5 - y5 * y5
        else:
            s[0] += x0
            s[1] += x1
            s[2] += x2
            s[3] += x3
            s[4] += x4
            s[5] += x5
            s2[0] += x0 * x0
            s2[1] += x1 * x1
            s2[2] += x2 * x2
            s2[3] += x3 * x3
            s2[4] += x4 * x4
            s2[5] += x5 * x5

    @property
    def full(self) -> bool:
        return len(self.buf) >= self.n

    def mean(self) -> np.ndarray:
        assert self.ref is not None
        k = len(self.buf)
        return np.array([self.ref[i] + self.s[i] / k for i in range(len(self.s))])

    def std_list(self) -> list[float]:
        k = len(self.buf)
        return [math.sqrt(max(a / k - (b / k) ** 2, 0.0)) for a, b in zip(self.s2, self.s)]

    def std(self) -> np.ndarray:
        return np.array(self.std_list())

    def clear(self) -> None:
        self.buf.clear()
        self.ref = None


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def _quat_to_dcm(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _rotvec_quat(r: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(r))
    if a < 1e-12:
        return np.array([1.0, 0.5 * r[0], 0.5 * r[1], 0.5 * r[2]])
    s = math.sin(0.5 * a) / a
    return np.array([math.cos(0.5 * a), r[0] * s, r[1] * s, r[2] * s])


class AttitudeKF:
    """Quaternion attitude KF (multiplicative error state dtheta, 3 states).

    q rotates vehicle FRD -> a local level NED frame.  Predict with the bias-corrected
    gyro; while stationary Phi = I (no gyro integration) and Q reduced by ``q_reduction``
    (thesis Table 4.4).  Update with the accelerometer as a gravity sensor, after removing
    the centripetal acceleration v w_z; the gain is zero (no update) when the speed changed
    by more than ``gain_rule_mps`` within one second (thesis: 0.15 m/s).
    """

    def __init__(self, gyro_density: float, r_mps2: float, q_reduction: float, gain_rule_mps: float,
                 g: float = 9.80665) -> None:
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.P = np.eye(3) * math.radians(5.0) ** 2
        self.gyro_density = gyro_density
        self.r = r_mps2
        self.q_reduction = q_reduction
        self.gain_rule_mps = gain_rule_mps
        self.g = g
        self.bias = np.zeros(3)
        self.updates = 0
        self.skipped = 0

    def init(self, roll: float, pitch: float, gyro_bias: np.ndarray, std_rad: float) -> None:
        cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        self.q = np.array([cr * cp, sr * cp, cr * sp, -sr * sp])
        self.P = np.eye(3) * std_rad**2
        self.bias = np.array(gyro_bias, float)

    def predict(self, w: np.ndarray, dt: float, stationary: bool) -> None:
        qd = self.gyro_density**2 * dt
        P = self.P.copy()
        if stationary:
            P.flat[::4] += qd / self.q_reduction  # Phi = I
            self.P = P
            return
        self.q = _quat_mul(self.q, _rotvec_quat((np.asarray(w) - self.bias) * dt))
        self.q /= np.linalg.norm(self.q)
        P.flat[::4] += qd
        self.P = P

    def update(self, f: np.ndarray, speed_mps: float, yaw_rate: float, speed_change_1s: float | None,
               stationary: bool) -> bool:
        """Gravity update; returns False when the gain rule (or missing speed) suppressed it."""
        if not stationary and (speed_change_1s is None or abs(speed_change_1s) > self.gain_rule_mps):
            self.skipped += 1
            return False
        fc = np.array(f, float)
        if not stationary:
            fc[1] -= speed_mps * yaw_rate  # centripetal
        C = _quat_to_dcm(self.q)  # vehicle -> NED
        g_v = C.T @ np.array([0.0, 0.0, -self.g])  # expected specific force
        H = _skew(g_v)  # d(C^T g)/d(dtheta) for C <- C (I + [dtheta x])
        y = fc - g_v
        S = H @ self.P @ H.T + np.eye(3) * self.r**2
        K = np.linalg.solve(S, H @ self.P).T
        dth = K @ y
        self.q = _quat_mul(self.q, _rotvec_quat(dth))
        self.q /= np.linalg.norm(self.q)
        A = np.eye(3) - K @ H
        P = A @ self.P @ A.T + K @ K.T * self.r**2
        self.P = 0.5 * (P + P.T)
        self.updates += 1
        return True

    def update_gravity(self, f_grav: np.ndarray, std_mps2: tuple[float, float, float]) -> None:
        """Update with a gravity-only specific force (vehicle acceleration already removed,
        e.g. with GNSS speed differences), per-axis std."""
        C = _quat_to_dcm(self.q)
        g_v = C.T @ np.array([0.0, 0.0, -self.g])
        H = _skew(g_v)
        R = np.diag(np.square(std_mps2))
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T
        y = np.asarray(f_grav, float) - g_v
        self.q = _quat_mul(self.q, _rotvec_quat(K @ y))
        self.q /= np.linalg.norm(self.q)
        A = np.eye(3) - K @ H
        P = A @ self.P @ A.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        self.updates += 1

    def roll_pitch(self) -> tuple[float, float]:
        w, x, y, z = self.q.tolist()  # the third row of _quat_to_dcm(q), in python floats
        c20, c21, c22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        pitch = -math.asin(max(-1.0, min(1.0, c20)))
        roll = math.atan2(c21, c22)
        return roll, pitch

    def roll_pitch_std(self) -> tuple[float, float]:
        return math.sqrt(float(self.P[0, 0])), math.sqrt(float(self.P[1, 1]))
