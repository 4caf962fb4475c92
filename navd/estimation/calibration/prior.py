"""Calibration carried from one start to the next: the prior the engine starts from, what it
learned, and the innovation test that throws a wrong prior out.

The engine stays pure: :class:`Calibration` comes in as an input (``Engine(..., prior=)``) and
goes out as an output (``Engine.calibration()``); reading and writing the file is the daemon's
job (``navd.daemon.calibration_store``) and the CLI's (``navd calibrate drive``).

How a prior is used (:func:`apply_prior`): it becomes the configuration a calibrated start would
have had: the full IMU mounting as the ``[imu] mounting_rpy_deg`` hint (the mounting search then
only checks it, the INS still estimates the fine pitch/yaw), the IMU time offset as
``[imu] time_offset_s`` (applied at once and the centre of the online estimate) and the GNSS
velocity lag as the INS's initial ``[ins] gnss_vel_delay_s`` with its std inflated, the learned IMU ->
rear-axle lever arm (forward, down) as ``[ins] odo_lever_arm_m`` with its std inflated; the gyro and
accelerometer biases (IMU axes) start the INS bias states (:func:`bias_prior`) unless a standstill
at start measures the gyro bias.  Nothing in it
is trusted forever: the online estimators keep running, and :class:`PriorCheck` compares what
the drive says with the prior (normalised difference > ``GATE_SIGMA``) and emits
``calibration.prior_rejected``; the learned values then replace the prior (the time offset
estimate is applied, the INS states move) and are what the next stop saves.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

FORMAT_VERSION = 1
INFLATE = 3.0  # a saved std is multiplied by this at the next start (the car, its load, the temperature change)
TIME_OFFSET_STD_FLOOR_S = 0.02
VEL_DELAY_STD_FLOOR_S = 0.03
MOUNTING_STD_DEG = 1.0  # std of a saved fine mounting at the next start
LEVER_STD_FLOOR_M = 0.05  # a saved IMU -> rear-axle lever arm starts no tighter than this
GATE_SIGMA = 3.0  # learned vs prior: a normalised difference beyond this rejects the prior
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Calibration:
    """What a drive taught the engine (SI units; None: not learned)."""

    mounting_rpy_deg: Vec3 | None = None  # the full body -> vehicle mounting ([imu] mounting_rpy_deg convention)
    base_mounting_rpy_deg: Vec3 | None = None  # the configured hint it was learned from (None: searched)
    time_offset_s: float | None = None  # IMU-to-GNSS time offset, added to the IMU times
    time_offset_std_s: float | None = None
    gnss_vel_delay_s: float | None = None  # receiver velocity behind its positions
    gnss_vel_delay_std_s: float | None = None
    odo_scale: float | None = None  # learned and kept for the record; not an input
    # the IMU's own axes (before the mounting), so they survive a new mounting; the start values of the
    # INS bias states when no standstill at start measures the gyro bias
    gyro_bias_radps: Vec3 | None = None
    accel_bias_mps2: Vec3 | None = None
    gyro_bias_std_radps: float | None = None  # the INS's std of the vertical gyro bias when it was saved
    # IMU -> rear axle (the NHC / wheel reference point), vehicle frame: the configured odo_lever_arm_m
    # plus what the INS learned (the drive's mean of the converged estimates, the filter's last std); the
    # start value of [ins] odo_lever_arm_m and its online estimate
    nhc_lever_forward_m: float | None = None
    nhc_lever_forward_std_m: float | None = None
    nhc_lever_down_m: float | None = None
    nhc_lever_down_std_m: float | None = None
    filter: str = ""
    source: str = ""  # where it was learned (a file, "daemon", ...)

    def to_dict(self) -> dict[str, Any]:
        d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}
        return {"version": FORMAT_VERSION, **d}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Calibration:
        """Parse a saved calibration; ValueError on another format version or a bad field."""
        if not isinstance(d, dict) or d.get("version") != FORMAT_VERSION:
            raise ValueError(f"calibration format version {d.get('version') if isinstance(d, dict) else None!r}, "
                             f"expected {FORMAT_VERSION}")
        kw: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            v = d.get(f.name)
            if v is None:
                continue
            if f.name in ("filter", "source"):
                kw[f.name] = str(v)
            elif isinstance(v, list):
                if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                    raise ValueError(f"{f.name}: expected 3 finite numbers")
                kw[f.name] = tuple(float(x) for x in v)
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                kw[f.name] = float(v)
            else:
                raise ValueError(f"{f.name}: {v!r} is not a finite number")
        return cls(**kw)


def _same_mounting(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return all(abs(((float(x) - float(y)) + 180.0) % 360.0 - 180.0) < 1e-6 for x, y in zip(a, b, strict=True))


def apply_prior(cfg: Any, prior: Calibration) -> tuple[Any, list[str]]:
    """The configuration ``cfg`` with the prior's learned values; the notes say what was used or not."""
    notes: list[str] = []
    imu_kw: dict[str, Any] = {}
    ins_kw: dict[str, Any] = {}
    hint = cfg.imu.mounting_rpy_deg
    if prior.mounting_rpy_deg is not None:
        if _same_mounting(hint, prior.base_mounting_rpy_deg):
            imu_kw["mounting_rpy_deg"] = [float(v) for v in prior.mounting_rpy_deg]
            notes.append("mounting " + ", ".join(f"{v:.2f}" for v in prior.mounting_rpy_deg) + " deg")
        else:  # the installation was reconfigured since: the saved mounting belongs to another one
            notes.append("saved mounting not used: [imu] mounting_rpy_deg changed since it was learned")
    if prior.time_offset_s is not None and getattr(cfg.imu, "estimate_time_offset", False) \
            and abs(prior.time_offset_s - cfg.imu.time_offset_s) <= cfg.imu.time_offset_range_s:
        imu_kw["time_offset_s"] = float(prior.time_offset_s)
        if cfg.ins.time_offset_std_s > 0.0:  # the INS's residual offset state: as well known as saved
            ins_kw["time_offset_std_s"] = min(prior_time_offset_std(prior), float(cfg.ins.time_offset_std_s))
        notes.append(f"IMU time offset {prior.time_offset_s * 1e3:+.0f} ms")
    if prior.gnss_vel_delay_s is not None and cfg.ins.estimate_gnss_vel_delay:
        std = max(INFLATE * (prior.gnss_vel_delay_std_s or 0.0), VEL_DELAY_STD_FLOOR_S)
        ins_kw["gnss_vel_delay_s"] = min(max(float(prior.gnss_vel_delay_s), 0.0), 1.0)
        ins_kw["gnss_vel_delay_std_s"] = min(std, float(cfg.ins.gnss_vel_delay_std_s))
        notes.append(f"GNSS velocity lag {prior.gnss_vel_delay_s * 1e3:.0f} ms")
    lever = [float(v) for v in cfg.ins.odo_lever_arm_m]
    for axis, name, value, saved_std in ((0, "forward", prior.nhc_lever_forward_m, prior.nhc_lever_forward_std_m),
                                         (2, "down", prior.nhc_lever_down_m, prior.nhc_lever_down_std_m)):
        key = f"nhc_lever_{name}_std_m"
        configured_std = float(getattr(cfg.ins, key))
        if value is None or saved_std is None or configured_std <= 0.0:  # not learned, or not estimated now
            continue
        lever[axis] = float(value)
        ins_kw[key] = min(max(INFLATE * saved_std, LEVER_STD_FLOOR_M), configured_std)
        notes.append(f"IMU -> rear axle {name} {value:+.2f} m")
    if "nhc_lever_forward_std_m" in ins_kw or "nhc_lever_down_std_m" in ins_kw:
        ins_kw["odo_lever_arm_m"] = lever
    out = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, **imu_kw),
                              ins=dataclasses.replace(cfg.ins, **ins_kw))
    return out, notes


def bias_prior(prior: Calibration, C_vb: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The saved biases in the frame the filter sees (``C_vb``: vehicle <- IMU) and the saved gyro bias
    std inflated (the filter adds its bias instability in quadrature); None when none were saved."""
    if prior.gyro_bias_radps is None and prior.accel_bias_mps2 is None:
        return None
    C = np.asarray(C_vb, float)
    bg = C @ np.asarray(prior.gyro_bias_radps if prior.gyro_bias_radps is not None else (0.0, 0.0, 0.0), float)
    ba = C @ np.asarray(prior.accel_bias_mps2 if prior.accel_bias_mps2 is not None else (0.0, 0.0, 0.0), float)
    return bg, ba, INFLATE * (prior.gyro_bias_std_radps or 0.0)


def compose_mounting(C_vb: np.ndarray, pitch_rad: float, yaw_rad: float) -> Vec3:
    """``[imu] mounting_rpy_deg`` of the coarse C_vb refined by the INS residual pitch/yaw."""
    from navd.estimation.calibration.mount_search import rpy_from_c_vb
    from navd.estimation.filters.ins.aiding import mount_dcm

    return rpy_from_c_vb(mount_dcm(pitch_rad, yaw_rad) @ np.asarray(C_vb, float))


class PriorCheck:
    """The innovation test of a prior: what the drive says against what was saved, once per item."""

    def __init__(self, prior: Calibration, prior_time_offset_std_s: float) -> None:
        self.prior = prior
        self.sd_offset = prior_time_offset_std_s
        self.rejected: dict[str, str] = {}  # item -> why

    def check(self, learned: dict[str, tuple[float, float]]) -> list[tuple[str, str, dict[str, Any]]]:
        """``learned``: item -> (value, std) from the online estimates; returns the new rejections
        as (item, detail, data)."""
        p = self.prior
        prior_of: dict[str, tuple[float | None, float]] = {
            "time_offset": (p.time_offset_s, self.sd_offset),
            "gnss_vel_delay": (p.gnss_vel_delay_s,
                               max(INFLATE * (p.gnss_vel_delay_std_s or 0.0), VEL_DELAY_STD_FLOOR_S)),
            "mount_pitch": (0.0 if p.mounting_rpy_deg is not None else None, math.radians(MOUNTING_STD_DEG)),
            "mount_yaw": (0.0 if p.mounting_rpy_deg is not None else None, math.radians(MOUNTING_STD_DEG)),
        }
        out = []
        for item, (val, std) in learned.items():
            pv, ps = prior_of.get(item, (None, 0.0))
            if pv is None or item in self.rejected or not (math.isfinite(val) and math.isfinite(std)):
                continue
            z = abs(val - pv) / math.sqrt(ps * ps + std * std)
            if z > GATE_SIGMA:
                why = f"saved {item} {pv:+.4g} disagrees with the drive ({val:+.4g} +- {std:.2g}, {z:.1f} sigma)"
                self.rejected[item] = why
                out.append((item, why + ": re-learned", {"item": item, "saved": pv, "learned": val, "std": std,
                                                         "sigma": z}))
        return out


METADATA_NAME = "navd.calibration_prior"  # MCAP metadata record: the prior a recorded run started from


def metadata_record(cal: Calibration | None) -> dict[str, str]:
    """The MCAP metadata record of the prior a run started from ("null": none), for replay."""
    return {"json": json.dumps(cal.to_dict(), sort_keys=True) if cal is not None else "null"}


def prior_from_metadata(metadata: dict[str, dict[str, str]]) -> Calibration | None:
    """The prior recorded by :func:`metadata_record` (None: none recorded); ValueError if unusable."""
    rec = metadata.get(METADATA_NAME)
    if not rec:
        return None
    data = json.loads(rec.get("json", "null"))
    return None if data is None else Calibration.from_dict(data)


def prior_time_offset_std(prior: Calibration) -> float:
    return max(INFLATE * (prior.time_offset_std_s or 0.0), TIME_OFFSET_STD_FLOOR_S)
