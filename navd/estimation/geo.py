"""WGS-84 geodesy and the local ENU tangent frame (pure numpy)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
_B_M = WGS84_A_M * (1.0 - WGS84_F)  # semi-minor axis
_EP2 = (WGS84_A_M * WGS84_A_M - _B_M * _B_M) / (_B_M * _B_M)  # second eccentricity squared
_EP2_B = _EP2 * _B_M  # (the leading products of Bowring's formula, folded)
_E2_A = WGS84_E2 * WGS84_A_M


def lla_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    """Geodetic (deg, deg, m above ellipsoid) -> ECEF metres."""
    return np.array(_lla_to_ecef(lat_deg, lon_deg, alt_m))


def _lla_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """:func:`lla_to_ecef` as python floats (the per-step solution path)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    s, c = math.sin(lat), math.cos(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return (n + alt_m) * c * math.cos(lon), (n + alt_m) * c * math.sin(lon), (n * (1.0 - WGS84_E2) + alt_m) * s


def ecef_to_lla(xyz: np.ndarray | tuple[float, float, float]) -> tuple[float, float, float]:
    """ECEF metres -> geodetic (deg, deg, m): Bowring's closed form + one Newton refinement (< 1e-6 m)."""
    return _ecef_to_lla(float(xyz[0]), float(xyz[1]), float(xyz[2]))


def _ecef_to_lla(x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`ecef_to_lla` of python floats (every published state), the refinement loop unrolled."""
    a, e2 = WGS84_A_M, WGS84_E2
    sin, cos, atan2, sqrt = math.sin, math.cos, math.atan2, math.sqrt
    lon = atan2(y, x)
    p = math.hypot(x, y)
    th = atan2(z * a, p * _B_M)
    st, ct = sin(th), cos(th)
    lat = atan2(z + _EP2_B * st * st * st, p - _E2_A * ct * ct * ct)
    s = sin(lat)
    lat = atan2(z + e2 * (a / sqrt(1.0 - e2 * s * s)) * s, p)
    s = sin(lat)
    lat = atan2(z + e2 * (a / sqrt(1.0 - e2 * s * s)) * s, p)
    s, c = sin(lat), cos(lat)
    n = a / sqrt(1.0 - e2 * s * s)
    alt = p / c - n if abs(c) > 1e-3 else z / s - n * (1.0 - e2)
    return math.degrees(lat), math.degrees(lon), alt


@dataclass(frozen=True)
class LocalFrame:
    """Local ENU tangent plane at a geodetic origin (degrees, metres)."""

    lat0_deg: float = 0.0
    lon0_deg: float = 0.0
    alt0_m: float = 0.0

    def __post_init__(self) -> None:
        # cached rotation (rows: east, north, up in ECEF) and origin; plain floats for speed
        lat, lon = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        rot = ((-so, co, 0.0), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl))
        o = lla_to_ecef(self.lat0_deg, self.lon0_deg, self.alt0_m)
        object.__setattr__(self, "_r", rot)
        object.__setattr__(self, "_o", (float(o[0]), float(o[1]), float(o[2])))

    def _rot(self) -> np.ndarray:
        return np.array(self._r)  # type: ignore[attr-defined]

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        x0, x1, x2 = _lla_to_ecef(lat_deg, lon_deg, alt_m)
        o0, o1, o2 = self._o  # type: ignore[attr-defined]
        d0, d1, d2 = x0 - o0, x1 - o1, x2 - o2
        r0, r1, r2 = self._r  # type: ignore[attr-defined]
        return np.array((r0[0] * d0 + r0[1] * d1 + r0[2] * d2, r1[0] * d0 + r1[1] * d1 + r1[2] * d2,
                         r2[0] * d0 + r2[1] * d1 + r2[2] * d2))

    def to_lla(self, enu_m: np.ndarray | tuple[float, float, float]) -> tuple[float, float, float]:
        e, n, u = float(enu_m[0]), float(enu_m[1]), float(enu_m[2])
        r0, r1, r2 = self._r  # type: ignore[attr-defined]
        o = self._o  # type: ignore[attr-defined]
        return _ecef_to_lla(o[0] + r0[0] * e + r1[0] * n + r2[0] * u,
                            o[1] + r0[1] * e + r1[1] * n + r2[1] * u,
                            o[2] + r0[2] * e + r1[2] * n + r2[2] * u)


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
