"""Estimation benchmark: UKF step cost (ours vs filterpy, same 9-state model) and engine throughput.

    .venv/bin/python bench/bench_estimation.py [--filters ukf,ekf,...] [--json]

Prints:
* the thesis' 9-state UKF (eqs 5.5-5.17): microseconds per predict+update step, navd's vectorised
  numpy core vs filterpy's UnscentedKalmanFilter on the identical model (same sigma points,
  sigma points redrawn before the update in both), their agreement, and the speed ratio;
* the whole engine on the bundled real drive (100 Hz IMU, 1 Hz GNSS, advance_to every 20 ms as
  the daemon does): the real-time factor = seconds of drive per CPU second (``time.process_time``
  of this process, one core), per filter, plus accuracy against the RTK reference in the recording
  (horizontal position / velocity RMS) and the event counts.  The goal of issue 9 is >= 300 x for
  at least one filter in pure numpy.

CPU time is process time; each engine run is repeated ``--repeat`` times (default 3) and the
fastest is reported (the outputs are bit-identical between repeats: the engine is deterministic),
which filters out most of the noise of a shared machine.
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

from navd.config import Config, filter_params
from navd.estimation.base import FilterSetup
from navd.estimation.engine.engine import Engine
from navd.estimation.filters.planar_ukf import BG, PSI, VX, VY, UkfFilter, UkfParams
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.samples import Event, ImuSample, NavState


def _ukf_pair(steps: int = 3000) -> dict[str, Any]:
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    cfg = Config()
    setup = FilterSetup(50.0, 1, ImuNoise.from_config(cfg.noise), LocalFrame(), filter_params(cfg, "ukf"))
    ours = UkfFilter(setup, setup.params_as(UkfParams))
    dt = 0.02
    rng = np.random.default_rng(0)
    x0 = np.array([0.01, -0.02, 0.0, 0.0, 5.0, 0.0, 0.001, 0.0, 0.3])
    P0 = np.diag([1e-3, 1e-3, 1e-2, 1e-2, 0.1, 0.1, 1e-6, 1e-4, 1e-3])
    ours.core.x, ours.core.P = x0.copy(), P0.copy()
    ours.dt = dt
    Q = ours._Q(dt)
    R = np.eye(2) * 0.1**2
    fs = rng.normal(0, 0.3, (steps, 3))
    ws = rng.normal(0, 0.05, (steps, 3))
    zs = rng.normal(0, 0.1, (steps, 2)) + np.array([5.0 * math.cos(0.3), 5.0 * math.sin(0.3)])

    def fx_one(x: np.ndarray, dt_: float) -> np.ndarray:
        return ours._fx(x[None, :])[0]

    def hx_one(x: np.ndarray) -> np.ndarray:
        return ours._h_vel(x[None, :])[0]

    def x_mean(sig: np.ndarray, w: np.ndarray) -> np.ndarray:
        m = w @ sig
        m[PSI] = math.atan2(float(w @ np.sin(sig[:, PSI])), float(w @ np.cos(sig[:, PSI])))
        return m

    def resid_x(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = a - b
        d[PSI] = (d[PSI] + math.pi) % (2 * math.pi) - math.pi
        return d

    p = cfg.ukf
    pts = MerweScaledSigmaPoints(9, alpha=p.alpha, beta=p.beta, kappa=p.kappa, subtract=resid_x)
    fp = UnscentedKalmanFilter(9, 2, dt, hx_one, fx_one, pts, x_mean_fn=x_mean, residual_x=resid_x)
    fp.x, fp.P, fp.Q, fp.R = x0.copy(), P0.copy(), Q.copy(), R.copy()

    def run_ours(n: int) -> float:
        t0 = time.process_time()
        for k in range(n):
            ours.f, ours.w = fs[k], ws[k]
            ours.core.predict(ours._fx, Q)
            ours.core.update(ours._h_vel, zs[k], R, "gnss.vel", 1e9)
        return time.process_time() - t0

    def run_fp(n: int) -> float:
        t0 = time.process_time()
        for k in range(n):
            ours.f, ours.w = fs[k], ws[k]  # fx_one reads the inputs from the same model object
            fp.predict()
            fp.sigmas_f = pts.sigma_points(fp.x, fp.P)  # redraw (as navd does) before the update
            fp.update(zs[k])
        return time.process_time() - t0

    n_check = 200
    run_ours(n_check)
    run_fp(n_check)
    dx = float(np.max(np.abs(resid_x(ours.core.x, fp.x))))
    dP = float(np.max(np.abs(ours.core.P - fp.P)))
    t_ours = min(run_ours(steps), run_ours(steps)) / steps
    t_fp = run_fp(steps // 3) / (steps // 3)
    return {
        "navd_ukf_us_per_step": round(t_ours * 1e6, 1),
        "filterpy_ukf_us_per_step": round(t_fp * 1e6, 1),
        "speedup_vs_filterpy": round(t_fp / t_ours, 2),
        "agreement_after_200_steps": {"max_abs_dx": dx, "max_abs_dP": dP},
        "state_check": {"v_x": float(ours.core.x[VX]), "v_y": float(ours.core.x[VY]),
                        "b_wz": float(ours.core.x[BG])},
    }


def _drive() -> tuple[Config, list[Any], list[Any]]:
    from navd.data import bundled_drive_path
    from navd.recording.reader import open_recording

    rec = open_recording(bundled_drive_path())
    stored = rec.config()
    # the drive's sensor set-up (mounting, lever arm) with today's estimation defaults
    cfg = dataclasses.replace(Config(), imu=stored.imu, gnss=stored.gnss, can=stored.can)
    samples: list[Any] = []
    ref: list[Any] = []
    for m in rec.messages(topics=["/imu", "/gnss/fix", "/reference"]):
        (ref if m.topic == "/reference" else samples).append(m.value)
    samples.sort(key=lambda s: s.t)
    return cfg, samples, ref


def _engine_once(cfg: Config, samples: list[Any], name: str) -> tuple[float, list[Any], Engine]:
    eng = Engine(cfg, name)
    out: list[Any] = []
    t_last = -math.inf
    t0 = time.process_time()
    for s in samples:
        eng.push(s)
        if isinstance(s, ImuSample) and s.t - t_last >= 0.02:
            out += eng.advance_to(s.t)
            t_last = s.t
    out += eng.finish()
    return time.process_time() - t0, out, eng


def _engine_run(cfg: Config, samples: list[Any], ref: list[Any], name: str, repeat: int = 3) -> dict[str, Any]:
    runs = [_engine_once(cfg, samples, name) for _ in range(max(1, repeat))]
    cpu, out, eng = min(runs, key=lambda r: r[0])
    span = samples[-1].t - samples[0].t
    frame = LocalFrame(ref[0].lat_deg, ref[0].lon_deg, ref[0].alt_m)
    rt = np.array([r.t for r in ref])
    renu = np.array([frame.to_enu(r.lat_deg, r.lon_deg, r.alt_m) for r in ref])
    rvel = np.array([r.vel_enu_mps or [math.nan] * 3 for r in ref])
    pe, ve = [], []
    for st in out:
        if not isinstance(st, NavState) or st.lat_deg is None or st.lon_deg is None \
                or st.mode in ("warming", "aligning"):
            continue
        i = int(np.searchsorted(rt, st.t))
        if i <= 0 or i >= len(rt):
            continue
        w = (st.t - rt[i - 1]) / (rt[i] - rt[i - 1])
        p = renu[i - 1] * (1 - w) + renu[i] * w
        v = rvel[i - 1] * (1 - w) + rvel[i] * w
        e = frame.to_enu(st.lat_deg, st.lon_deg, st.alt_m or 0.0)
        pe.append(math.hypot(e[0] - p[0], e[1] - p[1]))
        ve.append(math.hypot(st.vel_enu_mps[0] - v[0], st.vel_enu_mps[1] - v[1]))
    c = eng.counters
    events: dict[str, int] = {}
    for o in out:
        if isinstance(o, Event):
            events[o.kind] = events.get(o.kind, 0) + 1
    return {
        "filter": name,
        "drive_s": round(span, 1),
        "cpu_s": round(cpu, 3),
        "cpu_s_all_runs": [round(r[0], 3) for r in runs],
        "x_real_time": round(span / cpu, 1),
        "us_per_imu_sample": round(cpu / c["imu"] * 1e6, 1),
        "horiz_pos_rms_m": round(float(np.sqrt(np.mean(np.square(pe)))), 2),
        "horiz_pos_max_m": round(float(np.max(pe)), 2),
        "horiz_vel_rms_mps": round(float(np.sqrt(np.mean(np.square(ve)))), 3),
        "gnss_accepted": c["gnss_accepted"],
        "gnss_rejected": c["gnss_rejected"],
        "events": events,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--filters", default="ukf,ekf,lkf,kpka,ikf,aekf,pf")
    ap.add_argument("--repeat", type=int, default=3, help="engine runs per filter; the fastest counts")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res: dict[str, Any] = {"ukf_step": _ukf_pair()}
    cfg, samples, ref = _drive()
    res["engine_on_bundled_drive"] = [_engine_run(cfg, samples, ref, n, a.repeat) for n in a.filters.split(",") if n]
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    u = res["ukf_step"]
    print("9-state UKF, predict + update per step:")
    print(f"  navd (numpy, vectorised)  {u['navd_ukf_us_per_step']:8.1f} us")
    print(f"  filterpy 2.x              {u['filterpy_ukf_us_per_step']:8.1f} us")
    print(f"  speed-up                  {u['speedup_vs_filterpy']:8.2f} x   (agreement: |dx| "
          f"{u['agreement_after_200_steps']['max_abs_dx']:.1e}, |dP| {u['agreement_after_200_steps']['max_abs_dP']:.1e})")
    eng = res["engine_on_bundled_drive"]
    span = eng[0]["drive_s"] if eng else 0.0
    print(f"\nEngine on the bundled drive ({span:.0f} s, 100 Hz IMU, advance_to every 20 ms), real-time factor ="
          f" s of drive per CPU s\n(time.process_time, one core, fastest of {a.repeat} runs):")
    print(f"  {'filter':7s} {'x real time':>11s} {'CPU s':>7s} {'us/IMU':>7s} {'pos RMS m':>9s} {'pos max m':>9s}"
          f" {'vel RMS m/s':>11s} {'GNSS acc/rej':>12s}  events")
    for r in eng:
        print(f"  {r['filter']:7s} {r['x_real_time']:11.1f} {r['cpu_s']:7.3f} {r['us_per_imu_sample']:7.1f}"
              f" {r['horiz_pos_rms_m']:9.2f} {r['horiz_pos_max_m']:9.2f} {r['horiz_vel_rms_mps']:11.3f}"
              f" {r['gnss_accepted']:>6d}/{r['gnss_rejected']:<5d}  {r['events']}")
    if eng:
        best = max(eng, key=lambda r: r["x_real_time"])
        met = [r["filter"] for r in eng if r["x_real_time"] >= 300.0]
        print(f"  goal >= 300 x real time for one filter: {'met by ' + ', '.join(met) if met else 'NOT met'}"
              f" (best: {best['filter']} {best['x_real_time']:.0f} x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
