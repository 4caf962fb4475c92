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
    x, y, z = float(xyz[0]), float(xyz[1]), float(xyz[2])
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    b, ep2 = _B_M, _EP2
    th = math.atan2(z * WGS84_A_M, p * b)
    st, ct = math.sin(th), math.cos(th)
    lat = math.atan2(z + ep2 * b * st * st * st, p - WGS84_E2 * WGS84_A_M * ct * ct * ct)
    for _ in range(2):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        lat = math.atan2(z + WGS84_E2 * n * s, p)
    s, c = math.sin(lat), math.cos(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    alt = p / c - n if abs(c) > 1e-3 else z / s - n * (1.0 - WGS84_E2)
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
        r = self._r  # type: ignore[attr-defined]
        o = self._o  # type: ignore[attr-defined]
        xyz = (o[0] + r[0][0] * e + r[1][0] * n + r[2][0] * u,
               o[1] + r[0][1] * e + r[1][1] * n + r[2][1] * u,
               o[2] + r[0][2] * e + r[1][2] * n + r[2][2] * u)
        return ecef_to_lla(xyz)  # type: ignore[arg-type]


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
