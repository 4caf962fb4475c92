"""ins on the bundled real drive (rtklibexplorer drive_0708, BSD-3): a 30 s outage and a stop.

Standalone runner (no Engine), the first 215 s of the drive: the filter aligns
itself (level at the first stop, heading from the GNSS course), then GNSS is
masked for 30 s from 150 s; the error against the RTK reference must stay
within a few metres (KF-GINS on this drive: 23.8 m RMS of the 30 s maxima);
at the stop near 201-209 s position and heading must not move.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from navd.analysis.metrics import EnuOrigin
from navd.config import from_dict
from navd.config.filters import ins_params as params_from_config
from navd.data import bundled_drive_path
from navd.estimation.alignment import mounting_matrix
from navd.estimation.filters.ins.runner import InsRunner
from navd.model.samples import GnssFix, ImuSample, ReferencePose
from navd.recording.reader import open_recording

T_END_S = 215.0
OUTAGE_S = (150.0, 180.0)


@pytest.fixture(scope="module")
def drive() -> tuple[list, list[ReferencePose], object, float]:
    path = bundled_drive_path()
    if not path.exists():
        pytest.fail(f"bundled drive missing: {path}")
    r = open_recording(path)
    cfg = from_dict(json.loads(r.metadata["navd"]["config"]))
    samples, ref = [], []
    t0 = None
    for m in r.messages(topics=["/imu", "/gnss/fix", "/reference"]):
        v = m.value
        if t0 is None:
            t0 = v.t
        if v.t - t0 > T_END_S:
            break
        (ref if isinstance(v, ReferencePose) else samples).append(v)
    samples.sort(key=lambda s: (s.t, 0 if isinstance(s, ImuSample) else 1))
    assert t0 is not None
    return samples, ref, cfg, t0


def test_outage_and_stop_on_the_real_drive(drive: tuple[list, list[ReferencePose], object, float]) -> None:
    samples, ref, cfg, t0 = drive
    p = params_from_config(cfg)
    run = InsRunner(p, mounting_matrix(cfg.imu.mounting_rpy_deg), out_rate_hz=10.0,  # type: ignore[attr-defined]
                    outages=[(t0 + OUTAGE_S[0], t0 + OUTAGE_S[1])])
    still_log: list[tuple[float, bool, float, float, float]] = []
    for s in samples:
        run.push(s)
        if run.filter is not None and isinstance(s, GnssFix):
            sol = run.filter.solution()
            still_log.append((s.t - t0, run.filter.stationary, float(sol.pos_enu_m[0]), float(sol.pos_enu_m[1]), sol.heading_rad))
    o = run.out
    assert run.filter is not None and run.filter.heading_known and run.filter.mount_aligned
    refq = [r for r in ref if r.quality == 1]
    org = EnuOrigin(refq[0].lat_deg, refq[0].lon_deg, refq[0].alt_m)
    rt = np.array([r.t for r in refq])
    ren = org.to_enu(np.array([r.lat_deg for r in refq]), np.array([r.lon_deg for r in refq]), np.array([r.alt_m for r in refq]))
    st = np.array(o.t)
    sen = org.to_enu(np.array(o.lat_deg), np.array(o.lon_deg), np.array(o.alt_m))
    m = (st >= t0 + OUTAGE_S[0]) & (st <= t0 + OUTAGE_S[1])
    e = np.hypot(sen[m, 0] - np.interp(st[m], rt, ren[:, 0]), sen[m, 1] - np.interp(st[m], rt, ren[:, 1]))
    assert m.sum() > 250
    assert float(e.max()) < 10.0, float(e.max())  # KF-GINS on this drive: 23.8 m (RMS of 30 s maxima)
    # with GNSS (60-150 s) the solution follows the RTK reference to the 1 m-level GNSS noise
    g = (st > t0 + 60.0) & (st < t0 + OUTAGE_S[0])
    eg = np.hypot(sen[g, 0] - np.interp(st[g], rt, ren[:, 0]), sen[g, 1] - np.interp(st[g], rt, ren[:, 1]))
    assert float(np.sqrt(np.mean(eg**2))) < 2.0
    # the stop at ~201-209 s: position and heading held while the filter holds (it lets go as soon as
    # a settled zero-velocity update no longer fits, before the standstill detector has noticed)
    stop = [r for r in still_log if 200.0 < r[0] < 212.0 and r[1]]
    assert len(stop) >= 5
    xy = np.array([(r[2], r[3]) for r in stop])
    assert float(np.max(np.linalg.norm(xy - xy[0], axis=1))) < 0.01
    hd = [math.degrees(math.remainder(r[4] - stop[0][4], 2 * math.pi)) for r in stop]
    assert max(abs(h) for h in hd) < 0.01
