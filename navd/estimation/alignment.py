"""Alignment: mounting rotation, static window statistics, coarse levelling, magnetometer
heading, and the quaternion attitude KF of seed-brief section 5.

Vehicle frame FRD; at rest the specific force is f = (g sin(theta), -g sin(phi) cos(theta),
-g cos(phi) cos(theta)) for pitch theta (nose up +) and roll phi (right side down +).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from navd.model.constants import STANDARD_GRAVITY_MPS2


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
        return [math.sqrt(max(self.s2[i] / k - (self.s[i] / k) ** 2, 0.0)) for i in range(len(self.s))]

    def std(self) -> np.ndarray:
        return np.array(self.std_list())

    def clear(self) -> None:
        self.buf.clear()
        self.ref = None


Vec3 = tuple[float, float, float]
Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def _mm3(A: Mat3, B: Mat3) -> Mat3:
    """A B for 3x3 tuples (python floats)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return ((a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22),
            (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22),
            (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22))


def _mmt3(A: Mat3, B: Mat3) -> Mat3:
    """A B' for 3x3 tuples."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return ((a00 * b00 + a01 * b01 + a02 * b02, a00 * b10 + a01 * b11 + a02 * b12, a00 * b20 + a01 * b21 + a02 * b22),
            (a10 * b00 + a11 * b01 + a12 * b02, a10 * b10 + a11 * b11 + a12 * b12, a10 * b20 + a11 * b21 + a12 * b22),
            (a20 * b00 + a21 * b01 + a22 * b02, a20 * b10 + a21 * b11 + a22 * b12, a20 * b20 + a21 * b21 + a22 * b22))


def _solve3(S: Mat3, B: Mat3) -> Mat3:
    """S^-1 B for a symmetric positive definite 3x3 S (adjugate / determinant)."""
    (s00, s01, s02), (_, s11, s12), (_, _, s22) = S
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    d = s00 * c00 + s01 * c01 + s02 * c02
    inv = ((c00 / d, c01 / d, c02 / d), (c01 / d, c11 / d, c12 / d), (c02 / d, c12 / d, c22 / d))
    return _mm3(inv, B)


def _qmul_f(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def _qnorm_f(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _rotvec_quat_f(r0: float, r1: float, r2: float) -> tuple[float, float, float, float]:
    a = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if a < 1e-12:
        return (1.0, 0.5 * r0, 0.5 * r1, 0.5 * r2)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), r0 * s, r1 * s, r2 * s)


class AttitudeKF:
    """Quaternion attitude KF (multiplicative error state dtheta, 3 states).

    q rotates vehicle FRD -> a local level NED frame.  Predict with the bias-corrected
    gyro; while stationary Phi = I (no gyro integration) and Q reduced by ``q_reduction``
    (thesis Table 4.4).  Update with the accelerometer as a gravity sensor, after removing
    the centripetal acceleration v w_z; the gain is zero (no update) when the speed changed
    by more than ``gain_rule_mps`` within one second (thesis: 0.15 m/s).
    """

    def __init__(self, gyro_density: float, r_mps2: float, q_reduction: float, gain_rule_mps: float,
                 g: float = STANDARD_GRAVITY_MPS2) -> None:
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

    def predict(self, w: np.ndarray | tuple[float, ...], dt: float, stationary: bool) -> None:
        qd = self.gyro_density**2 * dt
        P = self.P.copy()
        if stationary:
            P.flat[::4] += qd / self.q_reduction  # Phi = I
            self.P = P
            return
        b0, b1, b2 = self.bias.tolist()
        w0, w1, w2 = (float(v) for v in w)
        dq = _rotvec_quat_f((w0 - b0) * dt, (w1 - b1) * dt, (w2 - b2) * dt)
        self.q = np.array(_qnorm_f(_qmul_f(tuple(self.q.tolist()), dq)))
        P.flat[::4] += qd
        self.P = P

    def update(self, f: np.ndarray | tuple[float, ...], speed_mps: float, yaw_rate: float,
               speed_change_1s: float | None, stationary: bool) -> bool:
        """Gravity update; returns False when the gain rule (or missing speed) suppressed it."""
        if not stationary and (speed_change_1s is None or abs(speed_change_1s) > self.gain_rule_mps):
            self.skipped += 1
            return False
        f0, f1, f2 = (float(v) for v in f)
        if not stationary:
            f1 -= speed_mps * yaw_rate  # centripetal
        r2 = self.r**2
        self._gravity_update((f0, f1, f2), (r2, r2, r2))
        return True

    def update_gravity(self, f_grav: np.ndarray | tuple[float, ...], std_mps2: tuple[float, float, float]) -> None:
        """Update with a gravity-only specific force (vehicle acceleration already removed,
        e.g. with GNSS speed differences), per-axis std."""
        f0, f1, f2 = (float(v) for v in f_grav)
        self._gravity_update((f0, f1, f2), (std_mps2[0] ** 2, std_mps2[1] ** 2, std_mps2[2] ** 2))

    def _gravity_update(self, f: Vec3, r2: Vec3) -> None:
        """Accelerometer-as-gravity-sensor update with R = diag(r2), Joseph form; 3x3 in python
        floats (this runs at 10 Hz; numpy's per-call overhead dominates at this size)."""
        q = tuple(self.q.tolist())
        w, x, y, z = q
        g = self.g
        # expected specific force C^T (0, 0, -g) (C: vehicle -> NED), the third row of C times -g
        gx, gy, gz = -g * (2 * (x * z - w * y)), -g * (2 * (y * z + w * x)), -g * (1 - 2 * (x * x + y * y))
        H = ((0.0, -gz, gy), (gz, 0.0, -gx), (-gy, gx, 0.0))  # d(C^T g)/d(dtheta) for C <- C (I + [dtheta x])
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self.P.tolist()
        P = ((p00, p01, p02), (p10, p11, p12), (p20, p21, p22))
        HP = _mm3(H, P)
        S = _mmt3(HP, H)
        S = ((S[0][0] + r2[0], S[0][1], S[0][2]), (S[1][0], S[1][1] + r2[1], S[1][2]),
             (S[2][0], S[2][1], S[2][2] + r2[2]))
        Kt = _solve3(S, HP)  # K' = S^-1 H P  (P, S symmetric)
        K = ((Kt[0][0], Kt[1][0], Kt[2][0]), (Kt[0][1], Kt[1][1], Kt[2][1]), (Kt[0][2], Kt[1][2], Kt[2][2]))
        y0, y1, y2 = f[0] - gx, f[1] - gy, f[2] - gz
        dth = [K[i][0] * y0 + K[i][1] * y1 + K[i][2] * y2 for i in range(3)]
        self.q = np.array(_qnorm_f(_qmul_f(q, _rotvec_quat_f(dth[0], dth[1], dth[2]))))
        KH = _mm3(K, H)
        A = ((1.0 - KH[0][0], -KH[0][1], -KH[0][2]), (-KH[1][0], 1.0 - KH[1][1], -KH[1][2]),
             (-KH[2][0], -KH[2][1], 1.0 - KH[2][2]))
        APA = _mmt3(_mm3(A, P), A)
        (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = K
        KR = ((k00 * r2[0], k01 * r2[1], k02 * r2[2]), (k10 * r2[0], k11 * r2[1], k12 * r2[2]),
              (k20 * r2[0], k21 * r2[1], k22 * r2[2]))
        KRK = _mmt3(KR, K)
        N = [[APA[i][j] + KRK[i][j] for j in range(3)] for i in range(3)]
        self.P = np.array([[0.5 * (N[i][j] + N[j][i]) for j in range(3)] for i in range(3)])
        self.updates += 1

    def roll_pitch(self) -> tuple[float, float]:
        w, x, y, z = self.q.tolist()  # the third row of the DCM (vehicle -> NED) of q
        c20, c21, c22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        pitch = -math.asin(max(-1.0, min(1.0, c20)))
        roll = math.atan2(c21, c22)
        return roll, pitch

    def roll_pitch_std(self) -> tuple[float, float]:
        return math.sqrt(float(self.P[0, 0])), math.sqrt(float(self.P[1, 1]))
