"""Quaternion / DCM / Euler helpers (scalar-first Hamilton quaternions, plain floats).

``q_nb`` rotates body-frame vectors into the navigation frame (NED):
``v_n = C_nb v_b``.  Euler angles are ZYX (yaw, pitch, roll), aerospace
convention, so ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def qmul(a: Quat, b: Quat) -> Quat:
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


def qnormalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n  # keep the scalar part positive (unique representation)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotvec_to_quat(x: float, y: float, z: float) -> Quat:
    a2 = x * x + y * y + z * z
    if a2 < 1e-12:
        # series to 4th order: exact enough for one IMU increment
        c = 1.0 - a2 / 8.0
        s = 0.5 - a2 / 48.0
    else:
        a = math.sqrt(a2)
        c = math.cos(0.5 * a)
        s = math.sin(0.5 * a) / a
    return (c, s * x, s * y, s * z)


def quat_to_dcm(q: Quat) -> Mat3:
    q0, q1, q2, q3 = q
    return (
        (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
        (2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)),
        (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3),
    )


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return qnormalize(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


def dcm_to_euler(c: Mat3) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad from C_nb."""
    pitch = math.atan2(-c[2][0], math.hypot(c[2][1], c[2][2]))
    roll = math.atan2(c[2][1], c[2][2])
    yaw = math.atan2(c[1][0], c[0][0])
    return roll, pitch, yaw


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> Mat3:
    return quat_to_dcm(euler_to_quat(roll, pitch, yaw))


def mat_vec(c: Mat3, v: tuple[float, float, float] | list[float]) -> tuple[float, float, float]:
    return (
        c[0][0] * v[0] + c[0][1] * v[1] + c[0][2] * v[2],
        c[1][0] * v[0] + c[1][1] * v[1] + c[1][2] * v[2],
        c[2][0] * v[0] + c[2][1] * v[1] + c[2][2] * v[2],
    )


def mat_t_vec(c: Mat3, v: tuple[float, float, float] | list[float]) -> tuple[float, float, float]:
    return (
        c[0][0] * v[0] + c[1][0] * v[1] + c[2][0] * v[2],
        c[0][1] * v[0] + c[1][1] * v[1] + c[2][1] * v[2],
        c[0][2] * v[0] + c[1][2] * v[1] + c[2][2] * v[2],
    )


def cross(a: tuple[float, float, float] | list[float], b: tuple[float, float, float] | list[float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


