"""GPS-outage study of the ``ins`` filter on a recording (KF-GINS method), through ``navd evaluate``'s code.

The same Engine as the daemon, driven by :func:`navd.study.evaluate.run_filter`
over the recording's /imu, /gnss/fix (and /odometry/wheel), GNSS masked in
outages of 10, 30 and 60 s placed like the KF-GINS paper
(:func:`navd.study.evaluate.plan_for`, no sliding set), each outage scored alone
against /reference: the figures are those of
``navd evaluate REC --filters ins --no-sliding`` by construction.  Extras over
the CLI: ``--wheel`` adds wheel speed simulated from the reference, ``--set``
overrides a config field.

    .venv/bin/python bench/ins_outages.py [navd/data/drive_0708.mcap] [--ukf] [--wheel] [--set ins.nhc_sigma_mps=0.2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from typing import Any

import numpy as np

from navd.analysis.metrics import score_window, summarize
from navd.config import Config
from navd.data import bundled_drive_path
from navd.model.samples import GnssFix, ReferencePose, WheelSpeed
from navd.recording.reader import open_recording
from navd.study import evaluate


def wheel_from_reference(ref: list[ReferencePose], scale: float, sigma: float, seed: int, rate_hz: float = 10.0) -> list[WheelSpeed]:
    """Simulated wheel speed: reference speed x (1 + scale) + white noise (seeded)."""
    rng = np.random.default_rng(seed)
    t = np.array([r.t for r in ref])
    sp = np.array([math.hypot(*(r.vel_enu_mps or [0.0, 0.0])[:2]) for r in ref])
    tw = np.arange(t[0], t[-1], 1.0 / rate_hz)
    v = np.interp(tw, t, sp) * (1.0 + scale) + rng.normal(0.0, sigma, tw.size)
    return [WheelSpeed(t=float(a), wheel_mps=[max(float(b), 0.0)], speed_mps=max(float(b), 0.0)) for a, b in zip(tw, v, strict=True)]


def with_overrides(cfg: Config, sets: list[str]) -> Config:
    """``section.field=value`` overrides (the value parsed as the field's current type)."""
    for kv in sets:
        key, val = kv.split("=", 1)
        section, name = key.split(".", 1)
        sec = getattr(cfg, section)
        cur = getattr(sec, name)
        new: Any = (val.lower() in ("1", "true", "yes")) if isinstance(cur, bool) else type(cur)(val)
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(sec, **{name: new})})
    return cfg


def add_wheel(inp: evaluate.Inputs) -> None:
    """Wheel speed from the RTK-fixed reference (scale +2 %, 0.05 m/s noise, seed 7) merged into the inputs."""
    refs = [m.value for m in open_recording(inp.path).messages(["/reference"])]
    refq = [r for r in refs if r.quality == 1 and r.vel_enu_mps is not None]
    inp.samples = sorted(inp.samples + wheel_from_reference(refq, 0.02, 0.05, 7), key=lambda s: s.t)
    inp.times = np.array([s.t for s in inp.samples], dtype=float)
    inp.is_gnss = np.array([isinstance(s, GnssFix) for s in inp.samples], dtype=bool)
    inp.config = dataclasses.replace(inp.config, fusion=dataclasses.replace(inp.config.fusion, use_wheel_speed=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("mcap", nargs="?", default=str(bundled_drive_path()))
    ap.add_argument("--ukf", action="store_true", help="ins-ukf instead of ins")
    ap.add_argument("--wheel", action="store_true", help="add wheel speed simulated from the reference")
    ap.add_argument("--lengths", default="10,30,60")
    ap.add_argument("--set", action="append", default=[], help="override a config field, e.g. --set ins.nhc_sigma_mps=0.2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    inp = evaluate.load_inputs(a.mcap)
    inp.config = with_overrides(inp.config, a.set)
    if a.wheel:
        add_wheel(inp)
    name = "ins-ukf" if a.ukf else "ins"
    windows = evaluate.plan_for(inp, [float(x) for x in a.lengths.split(",")], None, sliding=False)
    t0 = time.process_time()
    r = evaluate.run_filter(name, inp, windows)
    cpu = time.process_time() - t0
    if r.error is not None:
        print(f"{name} failed: {r.error}", file=sys.stderr)
        return 1
    results: dict[str, list[dict[str, Any]]] = {}
    for c in r.cases:
        m = c.metrics.to_dict()
        m["start_rel_s"] = round(inp.rel(c.outage.start_s), 1)
        results.setdefault(f"{c.outage.length_s:g}", []).append(m)
    assert r.main is not None
    main_m = score_window(r.main, inp.reference, inp.t_start_s + 60.0, inp.t_end_s).to_dict()
    summary = {k: summarize(v) for k, v in results.items()}
    doc = {"filter": name, "wheel": a.wheel, "summary": summary, "with_gnss": main_m, "cpu_s_all_runs": cpu,
           "modes": r.modes, "outages": results}
    if a.json:
        print(json.dumps(doc, indent=1, default=float))
        return 0
    print(f"filter {name}  wheel={a.wheel}  cpu {cpu:.1f} s for the main run + {len(r.cases)} outage runs")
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
