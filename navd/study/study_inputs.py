"""One recording as a study needs it: sensor samples in time order, /reference as an ENU track,
and the outage plan (when navigation can start)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from navd.analysis.metrics import EnuOrigin, Track
from navd.config import Config
from navd.model import topics
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ImuSample, ReferencePose, WheelSpeed
from navd.study import outages as outage_plan
from navd.study.outages import Outage


@dataclass
class Inputs:
    """Everything a study needs from one recording."""

    path: str
    config: Config
    config_source: str
    samples: list[Any]  # ImuSample | GnssFix | WheelSpeed, sorted by t
    times: np.ndarray
    is_gnss: np.ndarray
    reference: Track
    origin: EnuOrigin
    t_start_s: float  # first sensor sample
    t_end_s: float  # last time with sensors and reference
    counts: dict[str, int]

    def rel(self, t_s: float) -> float:
        """Seconds since the start of the recording."""
        return t_s - self.t_start_s


def reference_track(refs: Sequence[ReferencePose], origin: EnuOrigin) -> Track:
    """/reference as an ENU track; velocity differenced from positions where the reference has none."""
    refs = sorted(refs, key=lambda r: r.t)
    t = np.array([r.t for r in refs], dtype=float)
    enu = origin.to_enu([r.lat_deg for r in refs], [r.lon_deg for r in refs], [r.alt_m for r in refs])
    en = enu[:, :2]
    vel = np.full((len(refs), 2), np.nan)
    for i, r in enumerate(refs):
        if r.vel_enu_mps is not None:
            vel[i] = r.vel_enu_mps[:2]
    missing = ~np.isfinite(vel).all(axis=1)
    if missing.any() and len(refs) >= 2:
        diff = np.stack([np.gradient(en[:, i], t) for i in range(2)], -1)
        vel[missing] = diff[missing]
    hdg = np.array([np.nan if r.heading_deg is None else r.heading_deg for r in refs], dtype=float)
    return Track(t, en, np.nan_to_num(vel), heading_deg=hdg if np.isfinite(hdg).any() else None)


def load_inputs(path: str | os.PathLike[str], config: Config | None = None, seed: int | None = None) -> Inputs:
    """Read a recording; ``config`` None: the one stored in it (defaults if it has none)."""
    from navd.recording.reader import open_recording

    p = Path(path)
    if not p.exists():
        raise UsageError(f"cannot read {p}: no such file")
    try:
        rec = open_recording(p)
    except Exception as e:  # RecordingError, OSError: unreadable input
        raise UsageError(f"cannot read {p}: {e}") from None
    source = "given"
    if config is None:
        source = "recording" if rec.config_dict() is not None else "defaults"
        config = rec.config()
    if seed is not None:
        config = dataclasses.replace(config, engine=dataclasses.replace(config.engine, seed=seed))
    samples: list[Any] = []
    refs: list[ReferencePose] = []
    counts = {"/imu": 0, topics.GNSS_FIX: 0, topics.WHEEL: 0, topics.REFERENCE: 0}
    for m in rec.messages([topics.IMU, topics.GNSS_FIX, topics.WHEEL, topics.REFERENCE]):
        v = m.value
        if isinstance(v, ReferencePose):
            refs.append(v)
        elif isinstance(v, (ImuSample, GnssFix, WheelSpeed)):
            samples.append(v)
        else:
            continue
        counts[m.topic] += 1
    if counts[topics.IMU] == 0:
        raise UsageError(f"{p}: no /imu samples to drive a filter with")
    if len(refs) < 2:
        raise UsageError(f"{p}: no /reference to score against (need a recording with reference truth)")
    samples.sort(key=lambda s: s.t)  # stable: recording order on equal times
    times = np.array([s.t for s in samples], dtype=float)
    is_gnss = np.array([isinstance(s, GnssFix) for s in samples], dtype=bool)
    refs.sort(key=lambda r: r.t)
    origin = EnuOrigin(refs[0].lat_deg, refs[0].lon_deg, refs[0].alt_m)
    ref = reference_track(refs, origin)
    imu_t = times[~is_gnss]
    t_end = float(min(imu_t[-1], ref.t_s[-1]))
    return Inputs(str(p), config, source, samples, times, is_gnss, ref, origin, float(times[0]), t_end, counts)


def plan_for(inputs: Inputs, lengths_s: Sequence[float], starts_rel_s: Sequence[float] | None, sliding: bool = True) -> list[Outage]:
    """The outage windows for a recording (see :mod:`navd.study.outages`)."""
    return outage_plan.plan(inputs.t_start_s, inputs.t_end_s, navigation_start(inputs), lengths_s, starts_rel_s,
                            sliding=sliding)


def navigation_start(inputs: Inputs) -> float | None:
    """When the filters can first navigate: the reference speed above the GNSS-course heading threshold.

    With ``[alignment] heading_source = "magnetometer"`` the heading is known at
    standstill, so the first motion counts instead.
    """
    al = getattr(inputs.config, "alignment", None)
    threshold = outage_plan.MOVING_SPEED_MPS
    if al is not None and getattr(al, "heading_source", "gnss") != "magnetometer":
        threshold = max(threshold, float(al.heading_min_speed_mps))
    ref = inputs.reference
    span = outage_plan.motion_span(ref.t_s, ref.speed_mps, threshold)
    return None if span is None else span[0]
