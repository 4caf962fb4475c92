"""ins on the bundled real drive (rtklibexplorer drive_0708, BSD-3): a 30 s outage and a stop.

Through the Engine the daemon runs, driven by ``navd evaluate``'s own code
(:func:`navd.study.evaluate.run_filter`), the first 215 s of the drive: the
engine aligns (level at the first stop, heading from the GNSS course), then
GNSS is masked for 30 s from 150 s; the error against the RTK reference must
stay within a few metres (KF-GINS on this drive: 23.8 m RMS of the 30 s
maxima); at the stop near 201-209 s position and heading must not move.
"""

from __future__ import annotations

import numpy as np
import pytest

from navd.analysis.metrics import interpolate, score_window
from navd.data import bundled_drive_path
from navd.study import evaluate
from navd.study.outages import Outage

T_END_S = 215.0
OUTAGE_S = (150.0, 180.0)
HOLD_AFTER_S = 1.5
POS_MAX_30S_M = 8.0  # through the Engine: 5.5 m
VEL_RMSE_30S_KMH = 1.6  # 0.86 km/h
VEL_RMSE_WITH_GNSS_KMH = 0.7  # 0.42 km/h


@pytest.fixture(scope="module")
def result() -> tuple[evaluate.Inputs, evaluate.FilterResult]:
    path = bundled_drive_path()
    if not path.exists():
        pytest.fail(f"bundled drive missing: {path}")
    inp = evaluate.load_inputs(path)
    keep = inp.times <= inp.t_start_s + T_END_S
    inp.samples = [s for s, k in zip(inp.samples, keep, strict=True) if k]
    inp.times, inp.is_gnss = inp.times[keep], inp.is_gnss[keep]
    inp.t_end_s = float(inp.times[-1])
    outage = Outage(inp.t_start_s + OUTAGE_S[0], inp.t_start_s + OUTAGE_S[1], "custom")
    # a 1 s outage after the stop: the main run goes on to 5 s after the last outage, i.e. past the stop
    tail = Outage(inp.t_start_s + 211.0, inp.t_start_s + 212.0, "custom")
    return inp, evaluate.run_filter("ins", inp, [outage, tail])


def test_outage_and_gnss_on_the_real_drive(result: tuple[evaluate.Inputs, evaluate.FilterResult]) -> None:
    inp, r = result
    assert r.error is None and len(r.cases) == 2
    m = r.cases[0].metrics
    assert m.n_samples > 1400  # 50 Hz states over the 30 s
    assert m.pos_max_m is not None and m.pos_max_m < POS_MAX_30S_M, m.pos_max_m  # KF-GINS: 23.8 m
    assert m.vel_rmse_kmh is not None and m.vel_rmse_kmh < VEL_RMSE_30S_KMH, m.vel_rmse_kmh
    # with GNSS (60-150 s) the solution follows the RTK reference to the 1 m-level GNSS noise (0.98 m)
    assert r.main is not None
    g = score_window(r.main, inp.reference, inp.t_start_s + 60.0, inp.t_start_s + OUTAGE_S[0])
    assert g.pos_rmse_m is not None and g.pos_rmse_m < 2.0, g.pos_rmse_m
    # the published state is the fused one carried 0.3 s ahead by the output predictor: its velocity
    # follows the reference to the GNSS velocity noise (0.42 km/h), with no speed bias (+0.003 m/s).
    # The stored mounting is axis-aligned, so the IMU's ~7 deg pitch lives in the residual mounting
    # state: gravity removed at the vehicle's pitch instead of the IMU frame's made 1.23 km/h, -0.31 m/s
    assert g.vel_rmse_kmh is not None and g.vel_rmse_kmh < VEL_RMSE_WITH_GNSS_KMH, g.vel_rmse_kmh
    w = r.main.window(inp.t_start_s + 60.0, inp.t_start_s + OUTAGE_S[0])
    ref_w, ok = interpolate(inp.reference, w.t_s)
    speed_bias = float(np.mean(w.speed_mps[ok] - ref_w.speed_mps[ok]))
    assert abs(speed_bias) < 0.05, speed_bias


def test_the_stop_holds_position_and_heading(result: tuple[evaluate.Inputs, evaluate.FilterResult]) -> None:
    inp, r = result
    assert r.main is not None and r.main.heading_deg is not None
    t = r.main.t_s - inp.t_start_s
    ref_speed = np.interp(r.main.t_s, inp.reference.t_s, inp.reference.speed_mps)
    stop = (t > 200.0) & (t < 212.0) & (ref_speed < 0.05)
    assert stop.sum() >= 250  # > 5 s of standstill at 50 Hz
    # the engine's standstill detector needs its [zvu] window_s of quiet IMU after the wheels stop
    stop &= t > t[stop][0] + HOLD_AFTER_S
    assert stop.sum() >= 200
    xy = r.main.en_m[stop]
    assert float(np.max(np.linalg.norm(xy - xy[0], axis=1))) < 0.01
    hd = np.remainder(r.main.heading_deg[stop] - r.main.heading_deg[stop][0] + 180.0, 360.0) - 180.0
    # the filter holds the IMU body's yaw; the published vehicle heading also moves with the level
    # corrections through the residual mounting (the stored mounting is the box's axis-aligned
    # orientation, so the ~7 deg pitch / 5 deg yaw misalignment lives in the states): 0.016 deg
    # measured, against ~0.1 deg/s for an unheld gyro-bias drift
    assert float(np.max(np.abs(hd))) < 0.025
