"""GPS-outage study of the ``ins`` filter on a recording (KF-GINS method), standalone.

Runs :class:`navd.estimation.filters.ins.runner.InsRunner` (no Engine) over the
recording's /imu, /gnss/fix (and /odometry/wheel), masks GNSS in outages of
10, 30 and 60 s placed like the KF-GINS paper (every 180 s after convergence,
shifted by 0/60/120 s: navd.study.outages.plan), each outage scored alone (the main
run is deep-copied just before the outage starts), against /reference (RTK
fixed, quality 1) with navd.analysis.metrics.

    .venv/bin/python bench/ins_outages.py [navd/data/drive_0708.mcap] [--ukf] [--wheel]
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from navd.analysis.metrics import EnuOrigin, Track, score_window, summarize
from navd.config import from_dict
from navd.config.filters import ins_params as params_from_config
from navd.data import bundled_drive_path
from navd.estimation.alignment import mounting_matrix
from navd.estimation.filters.ins.runner import InsRunner, Output
from navd.model.samples import GnssFix, ImuSample, ReferencePose, WheelSpeed
from navd.recording.reader import open_recording
from navd.study import outages as plan_mod


def load(path: Path) -> tuple[list, list[ReferencePose], object]:
    r = open_recording(path)
    cfg = from_dict(json.loads(r.metadata["navd"]["config"]))
    samples, ref = [], []
    for m in r.messages(topics=["/imu", "/gnss/fix", "/odometry/wheel", "/reference"]):
        v = m.value
        if isinstance(v, ReferencePose):
            ref.append(v)
        elif isinstance(v, (ImuSample, GnssFix, WheelSpeed)):
            samples.append(v)
    samples.sort(key=lambda s: (s.t, 0 if isinstance(s, ImuSample) else 1))
    return samples, ref, cfg


def wheel_from_reference(ref: list[ReferencePose], scale: float, sigma: float, seed: int, rate_hz: float = 10.0) -> list[WheelSpeed]:
    """Simulated wheel speed: reference speed x (1 + scale) + white noise (seeded)."""
    rng = np.random.default_rng(seed)
    t = np.array([r.t for r in ref])
    sp = np.array([math.hypot(*(r.vel_enu_mps or [0.0, 0.0])[:2]) for r in ref])
    tw = np.arange(t[0], t[-1], 1.0 / rate_hz)
    v = np.interp(tw, t, sp) * (1.0 + scale) + rng.normal(0.0, sigma, tw.size)
    return [WheelSpeed(t=float(a), wheel_mps=[max(float(b), 0.0)], speed_mps=max(float(b), 0.0)) for a, b in zip(tw, v, strict=True)]


def track(o: Output, origin: EnuOrigin) -> Track:
    en = origin.to_enu(np.array(o.lat_deg), np.array(o.lon_deg), np.array(o.alt_m))[:, :2]
    v = np.array(o.vel_enu)[:, :2]
    return Track(np.array(o.t), en, v, np.array(o.pos_std_m), np.array(o.vel_std_mps), np.array(o.heading_deg))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mcap", nargs="?", default=str(bundled_drive_path()))
    ap.add_argument("--ukf", action="store_true")
    ap.add_argument("--wheel", action="store_true", help="add wheel speed simulated from the reference (scale +2 %, 0.05 m/s noise, seed 7)")
    ap.add_argument("--lengths", default="10,30,60")
    ap.add_argument("--set", action="append", default=[], help="override an InsParams field, e.g. --set nhc_sigma_mps=0.2")
    ap.add_argument("--mounting", choices=("config", "transpose"), default="config")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    samples, ref, cfg = load(Path(a.mcap))
    p = params_from_config(cfg)
    from dataclasses import fields, replace

    types = {f.name: f.type for f in fields(p)}
    for kv in a.set:
        k, v = kv.split("=", 1)
        cur = getattr(p, k)
        val: object = (v.lower() in ("1", "true", "yes")) if isinstance(cur, bool) else type(cur)(v)
        p = replace(p, **{k: val})
    _ = types
    C = mounting_matrix(cfg.imu.mounting_rpy_deg)
    if a.mounting == "transpose":
        C = C.T
    refq = [r for r in ref if r.quality == 1 and r.vel_enu_mps is not None]
    if a.wheel:
        samples = sorted(samples + wheel_from_reference(refq, 0.02, 0.05, 7), key=lambda s: (s.t, 0 if isinstance(s, ImuSample) else 1))
    origin = EnuOrigin(refq[0].lat_deg, refq[0].lon_deg, refq[0].alt_m)
    rt = np.array([r.t for r in refq])
    ref_track = Track(rt, origin.to_enu(np.array([r.lat_deg for r in refq]), np.array([r.lon_deg for r in refq]),
                                        np.array([r.alt_m for r in refq]))[:, :2],
                      np.array([r.vel_enu_mps[:2] for r in refq]))
    # the first outage starts 60 s after navigation can start (as navd evaluate does)
    al = getattr(cfg, "alignment", None)
    thr = max(plan_mod.MOVING_SPEED_MPS, float(getattr(al, "heading_min_speed_mps", 4.0)))
    span = plan_mod.motion_span(rt, ref_track.speed_mps, thr)
    nav_start = None if span is None else span[0]
    gt = [s.t for s in samples if isinstance(s, GnssFix)]
    t0, t1 = max(samples[0].t, rt[0]), min(gt[-1], rt[-1])
    lengths = [float(x) for x in a.lengths.split(",")]
    windows = plan_mod.plan(t0, t1, nav_start, lengths_s=lengths, sliding=False)

    t_start = time.process_time()
    main_run = InsRunner(p, C, ukf=a.ukf)
    starts = sorted({w.start_s for w in windows})
    copies: list[tuple[plan_mod.Outage, InsRunner]] = []
    i = 0
    imu_n = 0
    for s in samples:
        while i < len(starts) and s.t >= starts[i]:
            for w in windows:
                if w.start_s == starts[i]:
                    c = copy.deepcopy(main_run)
                    c.outages = [(w.start_s, w.end_s)]
                    c.out = Output()
                    copies.append((w, c))
            i += 1
        main_run.push(s)
        if isinstance(s, ImuSample):
            imu_n += 1
        for w, c in copies:
            if s.t <= w.end_s + 0.05:
                c.push(s)
    cpu = time.process_time() - t_start

    results: dict[str, list[dict]] = {}
    for w, c in copies:
        m = score_window(track(c.out, origin), ref_track, w.start_s, w.end_s).to_dict()
        m["start_rel_s"] = round(w.start_s - samples[0].t, 1)
        results.setdefault(f"{w.length_s:g}", []).append(m)
    main_m = score_window(track(main_run.out, origin), ref_track, t0 + 60, t1).to_dict()
    summary = {k: summarize(v) for k, v in results.items()}
    doc = {"filter": "ins-ukf" if a.ukf else "ins", "wheel": a.wheel, "summary": summary, "with_gnss": main_m,
           "cpu_s_all_runs": cpu, "diagnostics": main_run.diagnostics(), "outages": results}
    if a.json:
        print(json.dumps(doc, indent=1, default=float))
        return 0
    print(f"filter {doc['filter']}  wheel={a.wheel}  cpu {cpu:.1f} s for the main run + {len(copies)} outage copies")
    print(f"with GNSS (after 60 s): pos rmse {main_m['pos_rmse_m']:.2f} m, vel rmse {main_m['vel_rmse_kmh']:.2f} km/h")
    print(f"{'len':>4} {'n':>3} {'max-err RMS':>11} {'median':>7} {'worst':>7} {'vel RMSE km/h':>13} {'end med':>8} {'3sig cov':>8}")
    for k, sm in summary.items():
        print(f"{k:>4} {sm['n_outages']:>3} {sm['pos_max_m_rms']:11.2f} {sm['pos_max_m_median']:7.2f} {sm['pos_max_m']:7.2f} "
              f"{sm['vel_rmse_kmh']:13.2f} {sm['pos_end_m_median']:8.2f} {sm['sigma3_coverage'] or float('nan'):8.3f}")
    for k, v in results.items():
        print(k, " ".join(f"{m['start_rel_s']:.0f}:{m['pos_max_m']:.1f}" for m in v))
    return 0


if __name__ == "__main__":
    sys.exit(main())
