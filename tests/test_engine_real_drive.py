"""The engine on the bundled real drive (navd/data/drive_0708.mcap) against its RTK reference."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from navd.config import Config
from navd.data import bundled_drive_path
from navd.estimation.engine.engine import Engine
from navd.estimation.geo import LocalFrame
from navd.model.samples import Event, ImuSample, NavState
from navd.recording.reader import open_recording


@pytest.fixture(scope="module")
def drive():  # type: ignore[no-untyped-def]
    rec = open_recording(bundled_drive_path())
    samples, ref = [], []
    for m in rec.messages(topics=["/imu", "/gnss/fix", "/reference"]):
        (ref if m.topic == "/reference" else samples).append(m.value)
    samples.sort(key=lambda s: s.t)
    stored = rec.config()
    # the drive's sensor set-up (mounting, lever arm) with the current estimation defaults
    return dataclasses.replace(Config(), imu=stored.imu, gnss=stored.gnss, can=stored.can), samples, ref


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_filter_navigates_the_real_drive(drive, name: str) -> None:  # type: ignore[no-untyped-def]
    cfg, samples, ref = drive
    eng = Engine(cfg, name)
    out: list[NavState | Event] = []
    t_last = -math.inf
    for s in samples:
        eng.push(s)
        if isinstance(s, ImuSample) and s.t - t_last >= 0.02:
            out += eng.advance_to(s.t)
            t_last = s.t
    out += eng.finish()
    states = [o for o in out if isinstance(o, NavState) and o.mode not in ("warming", "aligning")]
    kinds = [o.kind for o in out if isinstance(o, Event)]
    assert kinds.count("alignment.done") == 1 and "alignment.level" in kinds
    assert kinds.count("zvu.start") >= 3  # the drive has stops
    assert len(states) > 20000
    frame = LocalFrame(ref[0].lat_deg, ref[0].lon_deg, ref[0].alt_m)
    rt = np.array([r.t for r in ref])
    renu = np.array([frame.to_enu(r.lat_deg, r.lon_deg, r.alt_m) for r in ref])
    err = []
    for s in states[::10]:
        assert all(math.isfinite(v) for v in (s.lat_deg, s.lon_deg, s.speed_mps, s.heading_deg, s.roll_deg))
        i = int(np.searchsorted(rt, s.t))
        if 0 < i < len(rt):
            w = (s.t - rt[i - 1]) / (rt[i] - rt[i - 1])
            p = renu[i - 1] * (1 - w) + renu[i] * w
            e = frame.to_enu(s.lat_deg, s.lon_deg, s.alt_m)
            err.append(math.hypot(e[0] - p[0], e[1] - p[1]))
    rms = float(np.sqrt(np.mean(np.square(err))))
    assert rms < 2.0, rms  # the degraded 1 Hz GNSS itself is ~1 m (h_std 1.04 m)
    assert max(err) < 8.0
    assert eng.counters["gnss_rejected"] <= 5 and eng.counters["gnss_accepted"] > 400
