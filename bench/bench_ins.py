"""Benchmark of the ``ins`` / ``ins-ukf`` filters on the bundled 100 Hz drive.

Prints the cost per IMU sample and the real-time factor (data seconds per CPU
second, one core, process time) of

* the filter alone, fed 50 Hz engine-style steps (what the Engine calls), and
* the whole Engine the daemon runs (alignment, standstill detection, GNSS at
  its own epoch, the output predictor), driven as ``navd evaluate`` drives it,

plus the cost split: mechanisation only, covariance propagation, updates.

    .venv/bin/python bench/bench_ins.py [--ukf] [--seconds S]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from navd.config import from_dict
from navd.config.filters import ins_params as params_from_config
from navd.data import bundled_drive_path
from navd.estimation.alignment import mounting_matrix
from navd.estimation.base import FilterSetup, ImuStep
from navd.estimation.engine.engine import Engine
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.mechanization import Nominal, mechanise
from navd.estimation.filters.ins.rotations import euler_to_quat
from navd.estimation.filters.ins.ukf import InsUkfFilter
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.samples import GnssFix, ImuSample
from navd.recording.reader import open_recording


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ukf", action="store_true", help="benchmark ins-ukf instead of ins")
    ap.add_argument("--seconds", type=float, default=0.0, help="only the first S s of the drive (0 = all)")
    a = ap.parse_args(argv)
    r = open_recording(bundled_drive_path())
    cfg = from_dict(json.loads(r.metadata["navd"]["config"]))
    p = params_from_config(cfg)
    samples = [m.value for m in r.messages(topics=["/imu", "/gnss/fix"])]
    samples.sort(key=lambda s: (s.t, 0 if isinstance(s, ImuSample) else 1))
    imu = [s for s in samples if isinstance(s, ImuSample)]
    if a.seconds > 0:
        t_end = imu[0].t + a.seconds
        samples = [s for s in samples if s.t <= t_end]
        imu = [s for s in imu if s.t <= t_end]
    span = imu[-1].t - imu[0].t
    n_imu = len(imu)
    C = mounting_matrix(cfg.imu.mounting_rpy_deg)
    name = "ins-ukf" if a.ukf else "ins"
    print(f"{name} on the bundled drive: {n_imu} IMU samples, {span:.1f} s at {n_imu / span:.0f} Hz")

    # 1) mechanisation alone at 100 Hz
    f = np.array([C @ np.asarray(s.accel_mps2) for s in imu])
    w = np.array([C @ np.asarray(s.gyro_radps) for s in imu])
    dt = np.diff([s.t for s in imu])
    dth = (0.5 * (w[1:] + w[:-1]) * dt[:, None]).tolist()
    dv = (0.5 * (f[1:] + f[:-1]) * dt[:, None]).tolist()
    x = Nominal(lat=0.7, lon=-1.8, h=1600.0, q=euler_to_quat(0.0, 0.0, 0.0))
    t0 = time.process_time()
    for i in range(len(dt)):
        mechanise(x, tuple(dth[i]), tuple(dv[i]), float(dt[i]))  # type: ignore[arg-type]
    t_mech = time.process_time() - t0

    # 2) the filter as the Engine drives it: 50 Hz steps (two samples each), NHC inside, GNSS at 1 Hz
    fix = next(s for s in samples if isinstance(s, GnssFix) and s.has_fix)
    origin = LocalFrame(fix.lat_deg, fix.lon_deg, fix.alt_m or 0.0)  # type: ignore[arg-type]
    noise = ImuNoise(p.accel_vrw_mps_sqrts, p.gyro_arw_rad_sqrts, p.accel_bias_sigma_mps2, p.gyro_bias_sigma_radps,
                     p.accel_bias_tau_s, p.gyro_bias_tau_s)
    flt = (InsUkfFilter if a.ukf else InsFilter)(FilterSetup(50.0, 0, noise, origin, p))
    flt.initialize_nominal(imu[0].t, Nominal(lat=math.radians(fix.lat_deg), lon=math.radians(fix.lon_deg),  # type: ignore[arg-type]
                                             h=fix.alt_m or 0.0, v=(0.0, 0.0, 0.0), q=euler_to_quat(0.0, 0.0, 0.0)),
                           flt.kf.default_sigmas(1.0, 0.1, 0.02, 0.1))
    flt.mount_aligned = True  # exercise NHC from the start (its cost is part of the budget)
    flt.kf.x.v = (10.0, 0.0, 0.0)  # driving: NHC runs at its rate
    steps = []
    z = np.zeros(3)
    for i in range(0, len(dt) - 1, 2):
        dt2 = float(dt[i] + dt[i + 1])
        th = np.add(dth[i], dth[i + 1])
        vv = np.add(dv[i], dv[i + 1])
        steps.append(ImuStep(imu[i + 2].t, dt2, vv / dt2, th / dt2, vv, th, z, z))
    from navd.estimation.base import GnssMeasurement

    meas = GnssMeasurement(t=0.0, lat_deg=fix.lat_deg, lon_deg=fix.lon_deg, alt_m=fix.alt_m or 0.0,  # type: ignore[arg-type]
                           pos_enu_m=np.zeros(3), pos_std_enu_m=np.array((1e3, 1e3, 1e3)), vel_enu_mps=None,
                           vel_std_mps=1e3, speed_mps=None, course_rad=None, gate_sigma=1e9)
    t0 = time.process_time()
    for k, st in enumerate(steps):
        flt.predict(st)
        if k % 50 == 49:
            flt.update_gnss(meas)
    t_filter = time.process_time() - t0

    # 3) the Engine (50 Hz filter steps, all logic), advanced every 0.02 s of sensor time like navd evaluate
    eng = Engine(cfg, name)
    t0 = time.process_time()
    t_next = samples[0].t
    for s in samples:
        if s.t > t_next:
            eng.advance_to(t_next)
            t_next += 0.02
        eng.push(s)
    eng.finish()
    t_engine = time.process_time() - t0

    us = 1e6 / n_imu
    print(f"  mechanisation only (100 Hz)        : {t_mech * us:7.1f} us per IMU sample, {span / t_mech:7.0f} x real time")
    print(f"  {name} filter, 50 Hz engine steps : {t_filter * us:7.1f} us per IMU sample, {span / t_filter:7.0f} x real time")
    print(f"  {name} Engine (all logic)         : {t_engine * us:7.1f} us per IMU sample, {span / t_engine:7.0f} x real time")
    print("  (process CPU time on one core; goal >= 100 x real time for ins)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
