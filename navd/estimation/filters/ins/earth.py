"""WGS-84 Earth model in the local NED navigation frame (north, east, down).

Radii of curvature, normal gravity (Somigliana with a free-air height term),
Earth rotation rate and transport rate.  Plain floats: this sits in the
per-IMU-sample hot path, where numpy's per-call cost dominates 3-vectors.
"""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
OMEGA_IE_RADPS = 7.2921151467e-5
GM_M3PS2 = 3.986004418e14

# Somigliana normal gravity constants
_GE = 9.7803253359  # equatorial normal gravity, m/s^2
_K = 0.00193185265241  # (b*gp)/(a*ge) - 1
_M = OMEGA_IE_RADPS**2 * WGS84_A_M**2 * WGS84_B_M / GM_M3PS2


def radii(lat_rad: float) -> tuple[float, float]:
    """Meridian (RM) and prime-vertical (RN) radii of curvature in m."""
    s = math.sin(lat_rad)
    w2 = 1.0 - WGS84_E2 * s * s
    w = math.sqrt(w2)
    rn = WGS84_A_M / w
    rm = rn * (1.0 - WGS84_E2) / w2
    return rm, rn


def gravity_mps2(lat_rad: float, h_m: float) -> float:
    """Normal gravity magnitude (down) at latitude and ellipsoidal height, m/s^2."""
    s2 = math.sin(lat_rad) ** 2
    g0 = _GE * (1.0 + _K * s2) / math.sqrt(1.0 - WGS84_E2 * s2)
    # second-order free-air term (Hofmann-Wellenhof & Moritz 2-124)
    return g0 * (
        1.0 - 2.0 / WGS84_A_M * (1.0 + WGS84_F + _M - 2.0 * WGS84_F * s2) * h_m + 3.0 * h_m * h_m / WGS84_A_M**2
    )


def omega_ie_n(lat_rad: float) -> tuple[float, float, float]:
    """Earth rotation rate in the NED frame, rad/s."""
    return (OMEGA_IE_RADPS * math.cos(lat_rad), 0.0, -OMEGA_IE_RADPS * math.sin(lat_rad))


def omega_en_n(
    lat_rad: float, h_m: float, vn: float, ve: float, rm: float | None = None, rn: float | None = None
) -> tuple[float, float, float]:
    """Transport rate (rotation of NED relative to the Earth) in NED, rad/s."""
    if rm is None or rn is None:
        rm, rn = radii(lat_rad)
    return (ve / (rn + h_m), -vn / (rm + h_m), -ve * math.tan(lat_rad) / (rn + h_m))


def ned_offset_m(lat0: float, lon0: float, h0: float, lat1: float, lon1: float, h1: float) -> tuple[float, float, float]:
    """Small NED offset (m) of point 1 relative to point 0 (both geodetic, rad, m)."""
    rm, rn = radii(lat0)
    return ((lat1 - lat0) * (rm + h0), (lon1 - lon0) * (rn + h0) * math.cos(lat0), -(h1 - h0))


def geodetic_add_ned(lat: float, lon: float, h: float, dn: float, de: float, dd: float) -> tuple[float, float, float]:
    """Move a geodetic point (rad, m) by a small NED offset (m)."""
    rm, rn = radii(lat)
    return (lat + dn / (rm + h), lon + de / ((rn + h) * math.cos(lat)), h - dd)
