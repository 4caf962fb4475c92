"""foxglove.FrameTransform (``/nav/tf``: world -> vehicle) and foxglove.PoseInFrame (``/nav/pose``)
for Foxglove's 3-D panel, next to the map's ``/nav/location``.

Frames.  ``world`` is a local ENU tangent plane (x east, y north, z up) at the first navigation
state that has a position; ``vehicle`` follows ROS REP 103 as Foxglove expects (x forward, y
left, z up): navd's forward-right-down vehicle frame turned 180 deg about x.  So with navd's
roll phi, pitch theta (nose up +) and heading psi (clockwise from north), the vehicle's
orientation in ``world`` is ZYX Euler (yaw = 90 deg - psi, pitch = -theta, roll = phi).

The schemas (``schemas/foxglove/FrameTransform.json``, ``PoseInFrame.json``) were written for
navd after Foxglove's documented message definitions (same field names and types).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

from navd.model import topics
from navd.model.samples import NavState, t_to_ns

WORLD_FRAME = "world"
VEHICLE_FRAME = "vehicle"
TRANSFORM_SCHEMA = "foxglove.FrameTransform"
POSE_SCHEMA = "foxglove.PoseInFrame"
_DIR = Path(__file__).resolve().parent / "schemas" / "foxglove"
_A = 6378137.0  # WGS-84 semi-major axis [m]
_E2 = 6.69437999014e-3  # WGS-84 first eccentricity squared


@lru_cache(maxsize=2)
def schema_bytes(name: str) -> bytes:
    """The schema file of ``foxglove.FrameTransform`` or ``foxglove.PoseInFrame`` (stored unchanged)."""
    return (_DIR / f"{name.removeprefix('foxglove.')}.json").read_bytes()


@lru_cache(maxsize=2)
def schema(name: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(schema_bytes(name))
    return data


def _ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
    return ((n + alt_m) * math.cos(lat) * math.cos(lon), (n + alt_m) * math.cos(lat) * math.sin(lon),
            (n * (1.0 - _E2) + alt_m) * math.sin(lat))


def quaternion_zyx(yaw: float, pitch: float, roll: float) -> dict[str, float]:
    """Unit quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) [rad]."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


class PoseFrames:
    """NavState -> (topic, schema name, message) for /nav/tf and /nav/pose; holds the world origin."""

    def __init__(self) -> None:
        self.origin: tuple[float, float, float] | None = None  # lat, lon [deg], alt [m]
        self._o_ecef = (0.0, 0.0, 0.0)
        self._o_trig = (0.0, 1.0, 0.0, 1.0)  # sin, cos of the origin's lat and lon (once: every state)

    def enu_m(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Position in ``world`` (ENU at the origin) [m]."""
        if self.origin is None:
            self.origin = (lat_deg, lon_deg, alt_m)
            self._o_ecef = _ecef(lat_deg, lon_deg, alt_m)
            lat0, lon0 = math.radians(lat_deg), math.radians(lon_deg)
            self._o_trig = (math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0))
        sa, ca, so, co = self._o_trig
        px, py, pz = _ecef(lat_deg, lon_deg, alt_m)
        ox, oy, oz = self._o_ecef
        x, y, z = px - ox, py - oy, pz - oz
        e = -so * x + co * y
        n = -sa * co * x - sa * so * y + ca * z
        u = ca * co * x + ca * so * y + sa * z
        return e, n, u

    def messages(self, state: NavState) -> list[tuple[str, str, dict[str, Any]]]:
        """The FrameTransform and PoseInFrame of a state ([] before it has a position)."""
        if state.lat_deg is None or state.lon_deg is None:
            return []
        e, n, u = self.enu_m(state.lat_deg, state.lon_deg, state.alt_m if state.alt_m is not None else 0.0)
        yaw = math.radians(90.0 - (state.heading_deg if state.heading_deg is not None else 90.0))
        q = quaternion_zyx(yaw, -math.radians(state.pitch_deg or 0.0), math.radians(state.roll_deg or 0.0))
        ns = max(t_to_ns(state.t), 0)
        stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
        pos = {"x": e, "y": n, "z": u}
        return [
            (topics.NAV_TF, TRANSFORM_SCHEMA, {"timestamp": stamp, "parent_frame_id": WORLD_FRAME,
                                               "child_frame_id": VEHICLE_FRAME, "translation": pos, "rotation": q}),
            (topics.NAV_POSE, POSE_SCHEMA, {"timestamp": stamp, "frame_id": WORLD_FRAME,
                                            "pose": {"position": pos, "orientation": q}}),
        ]
