"""Strapdown mechanisation in the local NED frame (plain floats, per IMU interval).

One step takes the compensated angle and velocity increments of an IMU
interval (body frame, rad and m/s) and advances attitude (quaternion), NED
velocity and geodetic position, keeping Earth rotation, transport rate,
Coriolis and normal gravity.  Two-sample coning (attitude) and sculling
(velocity) corrections use the previous interval's increments.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.rotations import (
    Mat3,
    Quat,
    cross,
    qmul,
    qnormalize,
    quat_to_dcm,
    rotvec_to_quat,
)

Vec3 = tuple[float, float, float]


@dataclass(slots=True)
class Nominal:
    """The whole-valued navigation state the error state is relative to."""

    lat: float = 0.0  # rad
    lon: float = 0.0  # rad
    h: float = 0.0  # m above ellipsoid
    v: Vec3 = (0.0, 0.0, 0.0)  # NED, m/s
    q: Quat = (1.0, 0.0, 0.0, 0.0)  # body -> NED
    bg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # gyro bias, rad/s
    ba: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # accel bias, m/s^2
    sg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # gyro scale factor error (-)
    sa: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # accel scale factor error (-)
    s_odo: float = 0.0  # odometer scale-factor error (-)
    mount: list[float] = field(default_factory=lambda: [0.0, 0.0])  # residual mounting pitch, yaw (rad)
    dth_prev: Vec3 = (0.0, 0.0, 0.0)  # previous compensated increments (coning/sculling)
    dv_prev: Vec3 = (0.0, 0.0, 0.0)
    have_prev: bool = False
    vel_delay: float = 0.0  # lag of the GNSS velocity behind the INS timeline (s)
    lever_z: float = 0.0  # estimated down part of the lever arm IMU -> NHC / wheel reference point (m)
    lever_x: float = 0.0  # its estimated forward part (m)
    time_offset: float = 0.0  # IMU time offset to the GNSS fixes beyond the one the engine applies (s)

    def copy(self) -> Nominal:
        return Nominal(
            self.lat, self.lon, self.h, self.v, self.q, list(self.bg), list(self.ba), list(self.sg),
            list(self.sa), self.s_odo, list(self.mount), self.dth_prev, self.dv_prev, self.have_prev, self.vel_delay,
            self.lever_z, self.lever_x, self.time_offset,
        )


def compensate(x: Nominal, dth: Sequence[float], dv: Sequence[float], dt: float) -> tuple[Vec3, Vec3]:
    """Remove estimated bias and scale factor from raw increments."""
    bg, ba, sg, sa = x.bg, x.ba, x.sg, x.sa
    return (
        ((dth[0] - bg[0] * dt) / (1.0 + sg[0]), (dth[1] - bg[1] * dt) / (1.0 + sg[1]), (dth[2] - bg[2] * dt) / (1.0 + sg[2])),
        ((dv[0] - ba[0] * dt) / (1.0 + sa[0]), (dv[1] - ba[1] * dt) / (1.0 + sa[1]), (dv[2] - ba[2] * dt) / (1.0 + sa[2])),
    )


def mechanise(x: Nominal, dth: Vec3, dv: Vec3, dt: float, coning: bool = True, c_nb: Mat3 | None = None) -> None:
    """Advance ``x`` in place by one interval of compensated increments dth (rad), dv (m/s).

    ``c_nb``: the DCM of ``x.q`` if the caller has it (computed here otherwise)."""
    if dt <= 0.0:
        return
    lat, h = x.lat, x.h
    vn, ve, vd = x.v
    rm, rn = earth.radii(lat)
    wie = earth.omega_ie_n(lat)
    wen = (ve / (rn + h), -vn / (rm + h), -ve * math.tan(lat) / (rn + h))
    win = (wie[0] + wen[0], wie[1] + wen[1], wie[2] + wen[2])

    if coning and x.have_prev:
        # the cross products written out (rotations.cross's expressions: the same bits, no calls)
        (p0, p1, p2), (q0, q1, q2) = x.dth_prev, x.dv_prev
        a0, a1, a2 = dth
        b0, b1, b2 = dv
        phi = (a0 + (p1 * a2 - p2 * a1) / 12.0, a1 + (p2 * a0 - p0 * a2) / 12.0, a2 + (p0 * a1 - p1 * a0) / 12.0)
        dvb = (
            b0 + 0.5 * (a1 * b2 - a2 * b1) + ((p1 * b2 - p2 * b1) + (q1 * a2 - q2 * a1)) / 12.0,
            b1 + 0.5 * (a2 * b0 - a0 * b2) + ((p2 * b0 - p0 * b2) + (q2 * a0 - q0 * a2)) / 12.0,
            b2 + 0.5 * (a0 * b1 - a1 * b0) + ((p0 * b1 - p1 * b0) + (q0 * a1 - q1 * a0)) / 12.0,
        )
    else:
        phi = dth
        r = cross(dth, dv)
        dvb = (dv[0] + 0.5 * r[0], dv[1] + 0.5 * r[1], dv[2] + 0.5 * r[2])
    x.dth_prev, x.dv_prev, x.have_prev = dth, dv, True

    # velocity: specific force rotated with the attitude at the interval start,
    # with the half-interval rotation of the navigation frame
    c = quat_to_dcm(x.q) if c_nb is None else c_nb
    fn = (
        c[0][0] * dvb[0] + c[0][1] * dvb[1] + c[0][2] * dvb[2],
        c[1][0] * dvb[0] + c[1][1] * dvb[1] + c[1][2] * dvb[2],
        c[2][0] * dvb[0] + c[2][1] * dvb[1] + c[2][2] * dvb[2],
    )
    z = (0.5 * win[0] * dt, 0.5 * win[1] * dt, 0.5 * win[2] * dt)
    zc = cross(z, fn)
    g = earth.gravity_mps2(lat, h)
    cw = (2.0 * wie[0] + wen[0], 2.0 * wie[1] + wen[1], 2.0 * wie[2] + wen[2])
    cor = cross(cw, (vn, ve, vd))
    vn1 = vn + fn[0] - zc[0] - cor[0] * dt
    ve1 = ve + fn[1] - zc[1] - cor[1] * dt
    vd1 = vd + fn[2] - zc[2] + (g - cor[2]) * dt

    # position: trapezoidal velocity
    h1 = h - 0.5 * (vd + vd1) * dt
    hm = 0.5 * (h + h1)
    lat1 = lat + 0.5 * (vn + vn1) / (rm + hm) * dt
    latm = 0.5 * (lat + lat1)
    _, rnm = earth.radii(latm)
    x.lon += 0.5 * (ve + ve1) / ((rnm + hm) * math.cos(latm)) * dt
    x.lat, x.h, x.v = lat1, h1, (vn1, ve1, vd1)

    # attitude: body rotation (coning-corrected) and navigation-frame rotation
    qb = rotvec_to_quat(phi[0], phi[1], phi[2])
    qn = rotvec_to_quat(-win[0] * dt, -win[1] * dt, -win[2] * dt)
    x.q = qnormalize(qmul(qmul(qn, x.q), qb))
