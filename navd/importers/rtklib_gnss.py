"""The GNSS side of an RTKLIB import: reference poses, RTK fixes and plain-receiver fixes.

``/reference`` keeps every .pos epoch (Q code and std); ``/gnss/fix`` is the RTK solution itself
or the solution degraded like a plain receiver (:class:`Degradation`, seeded: reproducible).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from navd.importers.rtklib_files import GPST_UTC_LEAP_S, PosLog
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ReferencePose

# WGS-84
_A = 6378137.0
_E2 = 6.69437999014e-3


def _r6(x: float) -> float:
    return round(float(x), 6)


@dataclass(frozen=True)
class Degradation:
    """How the RTK solution is turned into a plain-receiver fix (seeded, reproducible).

    Position error per axis (north, east, up): a first-order Gauss-Markov process (std
    ``sigma_*_m``, correlation time ``tau_s``) plus white noise; velocity: the receiver's NAV-PVT
    velocity plus white noise ``vel_sigma_mps`` per axis.  ``h_std_m``/``v_std_m`` are set to the
    simulated sigmas; HDOP is a plausible 3/sqrt(satellites), not a simulated geometry.
    """

    rate_hz: float = 1.0
    sigma_h_m: float = 1.0
    sigma_v_m: float = 2.5
    tau_s: float = 45.0
    white_h_m: float = 0.3
    white_v_m: float = 0.5
    vel_sigma_mps: float = 0.07
    vel_sigma_u_mps: float = 0.1
    seed: int = 1


def _radii(lat_rad: np.ndarray | float) -> tuple[Any, Any]:
    s2 = np.sin(lat_rad) ** 2
    n = _A / np.sqrt(1.0 - _E2 * s2)
    m = _A * (1.0 - _E2) / (1.0 - _E2 * s2) ** 1.5
    return m, n


def differenced_velocity(pos: PosLog, max_dt_s: float = 0.6) -> np.ndarray:
    """ENU velocity [m/s] by central differences of the positions (one-sided at ends and gaps).

    The receiver's NAV-PVT velocity lags its own RTK positions by ~0.13 s on drive_0708; the
    differenced one does not.  Epochs whose neighbours are not RTK-fixed (or are missing) fall
    back to the NAV-PVT velocity when present.
    """
    n = len(pos)
    lat = np.radians(pos.lat_deg)
    lon = np.radians(pos.lon_deg)
    m, nn = _radii(lat)
    out = np.full((n, 3), np.nan)
    for i in range(n):
        lo, hi = max(i - 1, 0), min(i + 1, n - 1)
        if pos.t_day_s[i] - pos.t_day_s[lo] > max_dt_s:
            lo = i
        if pos.t_day_s[hi] - pos.t_day_s[i] > max_dt_s:
            hi = i
        fixed = pos.q[lo] == 1 and pos.q[hi] == 1
        dt = pos.t_day_s[hi] - pos.t_day_s[lo]
        if hi == lo or dt <= 0 or not fixed:
            if pos.vel_neu is not None:
                vn, ve, vu = pos.vel_neu[i]
                out[i] = (ve, vn, vu)
            continue
        dn = (lat[hi] - lat[lo]) * (m[i] + pos.h_m[i])
        de = (lon[hi] - lon[lo]) * (nn[i] + pos.h_m[i]) * math.cos(lat[i])
        du = pos.h_m[hi] - pos.h_m[lo]
        out[i] = (de / dt, dn / dt, du / dt)
    return out


def reference_poses(pos: PosLog, velocity: str = "diff") -> list[ReferencePose]:
    if velocity == "diff":
        v = differenced_velocity(pos)
    elif velocity == "pvt":
        v = (
            np.column_stack([pos.vel_neu[:, 1], pos.vel_neu[:, 0], pos.vel_neu[:, 2]])
            if pos.vel_neu is not None
            else np.full((len(pos), 3), np.nan)
        )
    else:
        raise UsageError(f"--reference-velocity: {velocity!r} is not one of diff, pvt")
    out = []
    for i in range(len(pos)):
        vel = None if np.any(np.isnan(v[i])) else [round(float(x), 4) for x in v[i]]
        h_std = float(math.sqrt((pos.sdn[i] ** 2 + pos.sde[i] ** 2) / 2.0))
        out.append(
            ReferencePose(
                t=_r6(pos.t_day_s[i]),
                lat_deg=float(pos.lat_deg[i]),
                lon_deg=float(pos.lon_deg[i]),
                alt_m=float(pos.h_m[i]),
                vel_enu_mps=vel,
                h_std_m=round(h_std, 5),
                quality=int(pos.q[i]),
            )
        )
    return out


def _course_speed(vn: float, ve: float) -> tuple[float, float | None]:
    speed = math.hypot(vn, ve)
    if speed < 0.3:  # course of a standing car is noise
        return speed, None
    c = math.degrees(math.atan2(ve, vn)) % 360.0
    return speed, (0.0 if c >= 360.0 else c)


def _t_utc(pos: PosLog, t_day: float) -> float:
    return round(pos.day0_gpst_s + t_day - GPST_UTC_LEAP_S, 6)


# RTKLIB Q -> NMEA GGA quality for the RTK pass-through (1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp)
_Q_TO_GGA = {1: 4, 2: 5, 3: 2, 4: 2, 5: 1, 6: 1}


def rtk_fixes(pos: PosLog) -> list[GnssFix]:
    """The RTK solution itself as GnssFix (4 Hz, GGA quality 4 fixed / 5 float)."""
    out = []
    for i in range(len(pos)):
        vel_ne = vel_u = None
        speed = course = None
        vel_std = None
        if pos.vel_neu is not None and not np.any(np.isnan(pos.vel_neu[i])):
            vn, ve, vu = (float(x) for x in pos.vel_neu[i])
            vel_ne, vel_u = [vn, ve], vu
            speed, course = _course_speed(vn, ve)
            assert pos.sdv_neu is not None
            vel_std = float(pos.sdv_neu[i, 0])
        out.append(
            GnssFix(
                t=_r6(pos.t_day_s[i]),
                quality=_Q_TO_GGA.get(int(pos.q[i]), 1),
                lat_deg=float(pos.lat_deg[i]),
                lon_deg=float(pos.lon_deg[i]),
                alt_m=float(pos.h_m[i]),
                t_utc=_t_utc(pos, float(pos.t_day_s[i])),
                vel_ne_mps=vel_ne,
                vel_u_mps=vel_u,
                speed_mps=speed,
                course_deg=course,
                num_sats=int(pos.ns[i]),
                hdop=round(3.0 / math.sqrt(max(int(pos.ns[i]), 1)), 2),
                h_std_m=round(float(math.sqrt((pos.sdn[i] ** 2 + pos.sde[i] ** 2) / 2.0)), 5),
                v_std_m=round(float(pos.sdu[i]), 5),
                vel_std_mps=vel_std,
            )
        )
    return out


def _select_rate(pos: PosLog, rate_hz: float) -> np.ndarray:
    """Indices of the epochs on the whole 1/rate grid (e.g. x.999 for 1 Hz, the receiver's second)."""
    if rate_hz <= 0:
        raise UsageError("--gnss-rate-hz must be > 0")
    period = 1.0 / rate_hz
    k = np.round(pos.t_day_s / period)
    near = np.abs(pos.t_day_s - k * period) < 0.02
    idx = np.nonzero(near)[0]
    # One epoch per grid slot.
    _, first = np.unique(k[idx], return_index=True)
    return np.asarray(idx[first], dtype=np.int64)


def degraded_fixes(pos: PosLog, d: Degradation) -> list[GnssFix]:
    """The RTK solution degraded like a plain GPS receiver (see :class:`Degradation`)."""
    rng = np.random.default_rng(d.seed)
    idx = _select_rate(pos, d.rate_hz)
    lat = np.radians(pos.lat_deg)
    m, nn = _radii(lat)
    sig = np.array([d.sigma_h_m, d.sigma_h_m, d.sigma_v_m])
    white = np.array([d.white_h_m, d.white_h_m, d.white_v_m])
    vsig = np.array([d.vel_sigma_mps, d.vel_sigma_mps, d.vel_sigma_u_mps])
    err = rng.standard_normal(3) * sig  # start in the stationary distribution
    h_std = math.hypot(d.sigma_h_m, d.white_h_m)
    v_std = math.hypot(d.sigma_v_m, d.white_v_m)
    out = []
    t_prev: float | None = None
    for i in idx:
        t = float(pos.t_day_s[i])
        if t_prev is not None:
            phi = math.exp(-(t - t_prev) / d.tau_s)
            err = phi * err + math.sqrt(1.0 - phi * phi) * sig * rng.standard_normal(3)
        t_prev = t
        e_n, e_e, e_u = err + white * rng.standard_normal(3)
        lat_d = float(pos.lat_deg[i] + math.degrees(e_n / (m[i] + pos.h_m[i])))
        lon_d = float(pos.lon_deg[i] + math.degrees(e_e / ((nn[i] + pos.h_m[i]) * math.cos(lat[i]))))
        dv = vsig * rng.standard_normal(3)
        vel_ne = vel_u = speed = course = vel_std = None
        if pos.vel_neu is not None and not np.any(np.isnan(pos.vel_neu[i])):
            vn, ve, vu = (float(x) for x in pos.vel_neu[i] + dv)
            vel_ne, vel_u = [round(vn, 3), round(ve, 3)], round(vu, 3)
            speed, course = _course_speed(vn, ve)
            speed = round(speed, 3)
            course = None if course is None else round(course, 2)
            assert pos.sdv_neu is not None
            vel_std = round(math.hypot(d.vel_sigma_mps, float(pos.sdv_neu[i, 0])), 4)
        ns = int(pos.ns[i])
        out.append(
            GnssFix(
                t=_r6(t),
                quality=1,
                lat_deg=round(lat_d, 8),  # ~1 mm, like a receiver's output resolution
                lon_deg=round(lon_d, 8),
                alt_m=round(float(pos.h_m[i] + e_u), 3),
                t_utc=_t_utc(pos, t),
                vel_ne_mps=vel_ne,
                vel_u_mps=vel_u,
                speed_mps=speed,
                course_deg=course,
                hdop=round(3.0 / math.sqrt(max(ns, 1)), 2),
                num_sats=ns,
                h_std_m=round(h_std, 4),
                v_std_m=round(v_std, 4),
                vel_std_mps=vel_std,
            )
        )
    return out
