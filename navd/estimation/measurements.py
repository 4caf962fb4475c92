"""GNSS fix -> filter measurement: quality checks, noise from the reported accuracy with
floors and caps (a std of 0 or NaN is rejected, never used; a fix without any accuracy gets the
[fusion] default std of its quality, never dropped), and the admission rule."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from navd.estimation.base import GnssMeasurement
from navd.estimation.geo import LocalFrame


@dataclass(frozen=True, slots=True)
class FixCheck:
    """``ok``: the fix is used; ``reason``: why not (a counter name).  ``flags``: counter names of
    a used fix that needed a fallback (``no_accuracy``: default std by quality; ``zero_sats``:
    0 satellites reported, std inflated); the engine counts them."""

    ok: bool
    reason: str = ""
    flags: tuple[str, ...] = ()


# GGA quality -> index into [fusion] no_accuracy_pos_std_m / no_accuracy_vel_std_mps
# (0 autonomous, 1 DGPS/SBAS, 2 RTK float, 3 RTK fixed); every other code is autonomous.
_QUALITY_CLASS = {2: 1, 9: 1, 5: 2, 4: 3}
QUALITY_CLASS_NAMES = ("autonomous", "DGPS", "RTK float", "RTK fixed")


def quality_class(quality: int) -> int:
    """Index of a GGA quality code in the no-accuracy std tables (autonomous for 1, 3, 6, 7, 8)."""
    return _QUALITY_CLASS.get(int(quality), 0)


def _bad(v: Any) -> bool:
    return v is not None and (not math.isfinite(float(v)) or float(v) <= 0.0)


def has_accuracy(fix: Any) -> bool:
    """Does the fix carry a position accuracy (a std, or an HDOP > 0)?"""
    return fix.h_std_m is not None or (fix.hdop is not None and fix.hdop > 0)


def _zero_sats(fix: Any) -> bool:
    return fix.num_sats is not None and fix.num_sats == 0


def check_fix(fix: Any, min_sats: int, max_hdop: float) -> FixCheck:
    """Is a navd.model.samples.GnssFix usable?  Reasons and flags are short counter names.

    A fix without any accuracy is used with the default std of its quality (flag ``no_accuracy``);
    one that reports 0 satellites used but a valid position is used de-weighted (flag
    ``zero_sats``: receivers that leave the count empty or 0, e.g. dead-reckoned epochs)."""
    if fix.quality <= 0 or fix.lat_deg is None or fix.lon_deg is None:
        return FixCheck(False, "no_fix")
    if not (math.isfinite(fix.lat_deg) and math.isfinite(fix.lon_deg)):
        return FixCheck(False, "nan_position")
    if _bad(fix.h_std_m) or _bad(fix.vel_std_mps) or _bad(fix.v_std_m):
        return FixCheck(False, "bad_std")  # 0 or NaN std: the most common user mistake
    zero = _zero_sats(fix)
    if fix.num_sats is not None and fix.num_sats < min_sats and not zero:
        return FixCheck(False, "few_sats")
    if fix.hdop is not None and (not math.isfinite(fix.hdop) or fix.hdop > max_hdop):
        return FixCheck(False, "high_hdop")
    flags = (() if has_accuracy(fix) else ("no_accuracy",)) + (("zero_sats",) if zero else ())
    return FixCheck(True, flags=flags)


def to_measurement(fix: Any, frame: LocalFrame, p: Any, gate_sigma: float) -> GnssMeasurement:
    """Build the filter measurement from a checked fix; ``p`` is the [fusion] config section.

    Position std: the fix's ``h_std_m``, else HDOP x ``uere_m``, else ``no_accuracy_pos_std_m`` of
    its quality; velocity std likewise (``vel_std_default_mps`` when only the position accuracy is
    known).  A fix reporting 0 satellites gets both multiplied by ``zero_sats_std_scale``."""
    accurate = has_accuracy(fix)
    qc = quality_class(fix.quality)
    if fix.h_std_m is not None:
        h = float(fix.h_std_m)
    elif accurate:
        h = float(fix.hdop) * p.uere_m
    else:
        h = float(p.no_accuracy_pos_std_m[qc])
    scale = float(p.zero_sats_std_scale) if _zero_sats(fix) else 1.0
    h = min(max(h * scale, p.pos_std_floor_m), p.pos_std_cap_m)
    v = float(fix.v_std_m) * scale if fix.v_std_m is not None else 2.0 * h
    v = min(max(v, p.pos_std_floor_m), 2.0 * p.pos_std_cap_m)
    alt = float(fix.alt_m) if fix.alt_m is not None and math.isfinite(fix.alt_m) else frame.alt0_m
    enu = frame.to_enu(float(fix.lat_deg), float(fix.lon_deg), alt)
    if fix.alt_m is None:
        enu[2] = math.nan
    vel: np.ndarray | None = None
    if fix.vel_ne_mps is not None and all(math.isfinite(x) for x in fix.vel_ne_mps):
        vu = float(fix.vel_u_mps) if fix.vel_u_mps is not None and math.isfinite(fix.vel_u_mps) else math.nan
        vel = np.array([float(fix.vel_ne_mps[1]), float(fix.vel_ne_mps[0]), vu])
    elif fix.speed_mps is not None and fix.course_deg is not None and math.isfinite(fix.speed_mps) \
            and math.isfinite(fix.course_deg):
        c = math.radians(fix.course_deg)
        vel = np.array([fix.speed_mps * math.sin(c), fix.speed_mps * math.cos(c), math.nan])
    elif fix.speed_mps is not None and math.isfinite(fix.speed_mps) and fix.speed_mps < 0.05:
        vel = np.array([0.0, 0.0, math.nan])
    if fix.vel_std_mps is not None:
        vs = float(fix.vel_std_mps)
    elif accurate:
        vs = p.vel_std_default_mps
    else:
        vs = float(p.no_accuracy_vel_std_mps[qc])
    vs = min(max(vs * scale, p.vel_std_floor_mps), p.vel_std_cap_mps)
    speed = float(np.hypot(vel[0], vel[1])) if vel is not None else None
    course = math.atan2(vel[0], vel[1]) if vel is not None else None
    return GnssMeasurement(
        t=float(fix.t), lat_deg=float(fix.lat_deg), lon_deg=float(fix.lon_deg), alt_m=alt, pos_enu_m=enu,
        pos_std_enu_m=np.array([h, h, v]), vel_enu_mps=vel, vel_std_mps=vs, speed_mps=speed,
        course_rad=course, gate_sigma=gate_sigma,
    )


class GnssAdmission:
    """GNSS is admitted after good fixes spanning ``admit_s`` without a bad one in between
    (PX4 EKF2_REQ_GPS_H idea).  Once admitted it stays admitted; bad fixes are skipped."""

    def __init__(self, admit_s: float) -> None:
        self.admit_s = admit_s
        self.run_start: float | None = None
        self.admitted = False

    def push(self, t: float, good: bool) -> bool:
        if self.admitted:
            return good
        if not good:
            self.run_start = None
            return False
        if self.run_start is None:
            self.run_start = t
        if t - self.run_start >= self.admit_s:
            self.admitted = True
        return self.admitted
