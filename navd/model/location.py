"""foxglove.LocationFix messages (``/gnss/location``, ``/nav/location``) so recordings open on a map.

The JSON Schema is vendored unchanged from foxglove/foxglove-sdk
(``schemas/jsonschema/LocationFix.json``, MIT) in ``navd/schemas/foxglove/``.
Covariance is ENU, row-major, m^2; heading in rad clockwise from north.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

from navd.model.samples import GnssFix, NavState, t_to_ns

SCHEMA_NAME = "foxglove.LocationFix"
SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "foxglove" / "LocationFix.json"

COV_UNKNOWN = 0
COV_APPROXIMATED = 1
COV_DIAGONAL_KNOWN = 2


@lru_cache(maxsize=1)
def location_schema() -> dict[str, Any]:
    """The vendored foxglove.LocationFix JSON Schema."""
    data: dict[str, Any] = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    return data


@lru_cache(maxsize=1)
def location_schema_bytes() -> bytes:
    """The vendored schema file's bytes (stored unchanged in MCAP)."""
    return SCHEMA_PATH.read_bytes()


def _timestamp(t_s: float) -> dict[str, int]:
    ns = max(t_to_ns(t_s), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _diag(e_var: float, n_var: float, u_var: float) -> list[float]:
    return [e_var, 0.0, 0.0, 0.0, n_var, 0.0, 0.0, 0.0, u_var]


def location_from_fix(fix: GnssFix, frame_id: str = "gnss") -> dict[str, Any] | None:
    """LocationFix for a GNSS fix; None when the epoch has no position (quality 0)."""
    if not fix.has_fix or fix.lat_deg is None or fix.lon_deg is None:
        return None
    if fix.h_std_m is not None:
        h2 = fix.h_std_m**2
        v2 = (fix.v_std_m if fix.v_std_m is not None else 2.0 * fix.h_std_m) ** 2
        cov, cov_type = _diag(h2, h2, v2), COV_DIAGONAL_KNOWN if fix.v_std_m is not None else COV_APPROXIMATED
    else:
        cov, cov_type = _diag(0.0, 0.0, 0.0), COV_UNKNOWN
    out: dict[str, Any] = {
        "timestamp": _timestamp(fix.t),
        "frame_id": frame_id,
        "latitude": fix.lat_deg,
        "longitude": fix.lon_deg,
        "altitude": fix.alt_m if fix.alt_m is not None else 0.0,
        "position_covariance": cov,
        "position_covariance_type": cov_type,
    }
    if fix.course_deg is not None:
        out["heading"] = math.radians(fix.course_deg)
    if fix.vel_ne_mps is not None:
        vn, ve = fix.vel_ne_mps
        out["velocity"] = {"x": ve, "y": vn, "z": fix.vel_u_mps if fix.vel_u_mps is not None else 0.0}
    return out


def location_from_state(state: NavState, frame_id: str = "base_link") -> dict[str, Any] | None:
    """LocationFix for a navigation state; None before the state has a position."""
    if state.lat_deg is None or state.lon_deg is None:
        return None
    h2 = state.std.position_m**2
    out: dict[str, Any] = {
        "timestamp": _timestamp(state.t),
        "frame_id": frame_id,
        "latitude": state.lat_deg,
        "longitude": state.lon_deg,
        "altitude": state.alt_m if state.alt_m is not None else 0.0,
        # Vertical std is not in NavState: approximated as twice the horizontal one.
        "position_covariance": _diag(h2, h2, 4.0 * h2),
        "position_covariance_type": COV_APPROXIMATED,
        "velocity": {"x": state.vel_enu_mps[0], "y": state.vel_enu_mps[1], "z": state.vel_enu_mps[2]},
    }
    if state.heading_deg is not None:
        out["heading"] = math.radians(state.heading_deg % 360.0)
    return out


def write_location(rec: Any, topic: str, loc: dict[str, Any] | None, log_time_ns: int, sequence: int = 0) -> bool:
    """Write a LocationFix dict on ``topic`` of an McapRecorder (skips None); True if written."""
    if loc is None:
        return False
    rec.write_json(topic, SCHEMA_NAME, location_schema_bytes(), loc, log_time_ns, sequence)
    return True
