"""The INS filter's IMU-to-GNSS time offset state (ekf.IT, issue 17): the measurement columns, the
engine's shift when it applies its own estimate, and the offset found on a simulated drive whose IMU
stamps its samples late."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ins_engine_run import run_ins

from navd.analysis.metrics import Track
from navd.estimation.filters.ins import aiding
from navd.estimation.filters.ins.ekf import IT, InsEkf
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import euler_to_quat
from navd.estimation.sim.ins_sim import SimConfig, simulate
from navd.model.samples import GnssFix, ImuSample
from navd.study import evaluate
from navd.study.sim_inputs import sim_config, sim_inputs

IMU_LATE_S = 0.2  # the simulated IMU stamps its samples this late: the offset to find is -0.2 s


def test_position_column_is_the_derivative_of_the_innovation() -> None:
    """y = p(t - offset) - fix: the IT column is -dy/d(estimate) (error = true - estimate) = the velocity."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        kf = InsEkf(InsParams(antenna_lever_arm_m=tuple(rng.normal(0, 1.0, 3))))
        x = Nominal(lat=0.7, lon=-1.8, h=100.0, v=tuple(rng.normal(0, 10.0, 3)),
                    q=euler_to_quat(rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(-math.pi, math.pi)))
        x.time_offset = rng.normal(0, 0.2)
        kf.initialize(x, kf.default_sigmas(1.0, 0.1, 0.02, 0.1))
        _, H, _ = aiding.gnss_position(kf, 0.7, -1.8, 101.0, 1.0, 1.5)
        t0, h = x.time_offset, 1e-3
        x.time_offset = t0 + h
        yp, _, _ = aiding.gnss_position(kf, 0.7, -1.8, 101.0, 1.0, 1.5)
        x.time_offset = t0 - h
        ym, _, _ = aiding.gnss_position(kf, 0.7, -1.8, 101.0, 1.0, 1.5)
        x.time_offset = t0
        np.testing.assert_allclose(H[:, IT], -(yp - ym) / (2 * h), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(H[:, IT], x.v, rtol=0, atol=0)
    off = InsEkf(InsParams(time_offset_std_s=0.0))
    off.initialize(Nominal(v=(10.0, 0.0, 0.0)), off.default_sigmas(1.0, 0.1, 0.02, 0.1))
    _, H0, _ = aiding.gnss_position(off, 0.0, 0.0, 0.0, 1.0, 1.5)
    assert not H0[:, IT].any() and off.P[IT, IT] == 0.0  # not estimated: no column, no variance


def _late_imu_inputs(time_offset_std_s: float) -> evaluate.Inputs:
    cfg = SimConfig(duration_s=150.0, imu_rate_hz=25.0, stop_s=10.0, hills=False, lever_arm_m=(0, 0, 0))
    base = sim_config(cfg)
    config = dataclasses.replace(base, imu=dataclasses.replace(base.imu, estimate_time_offset=False),
                                 ins=dataclasses.replace(base.ins, time_offset_std_s=time_offset_std_s))
    inp = sim_inputs(simulate(cfg, 8), config)
    samples = sorted((dataclasses.replace(s, t=s.t + IMU_LATE_S) if isinstance(s, ImuSample) else s
                      for s in inp.samples), key=lambda s: s.t)
    times = np.array([s.t for s in samples], dtype=float)
    return dataclasses.replace(inp, samples=samples, times=times,
                               is_gnss=np.array([isinstance(s, GnssFix) for s in samples], dtype=bool))


def test_offset_is_estimated_and_the_solution_published_on_the_gnss_timeline() -> None:
    """IMU samples stamped 0.2 s late, the engine's own estimate off: the filter state finds the offset
    (through the Engine: within 30 ms), and the states it publishes are on the true timeline, so the error with
    GNSS is smaller than with the state off (which fits the late IMU to the fixes as it can)."""
    flt, r = run_ins(_late_imu_inputs(0.3))
    assert flt.kf.x.time_offset == pytest.approx(-IMU_LATE_S, abs=0.03)
    assert math.sqrt(flt.kf.P[IT, IT]) < 0.03
    _, r0 = run_ins(_late_imu_inputs(0.0))
    ref = r.main  # the truth is on the GNSS timeline
    inp = _late_imu_inputs(0.3)

    def rms(tr: Track) -> float:
        m = (tr.t_s > inp.t_start_s + 60.0) & (tr.t_s < inp.t_end_s - 1.0)
        e = np.stack([np.interp(tr.t_s[m], inp.reference.t_s, inp.reference.en_m[:, k]) for k in range(2)], 1)
        return float(np.sqrt(np.mean(np.sum((tr.en_m[m] - e) ** 2, 1))))

    assert ref is not None and r0.main is not None
    assert rms(ref) < 0.85 * rms(r0.main)  # through the Engine: 0.41 vs 0.54 m


def test_engine_shift_keeps_the_total_offset() -> None:
    """When the engine applies d more offset to the fixes, the residual state drops by d (same total)."""
    from navd.config import Config, filter_params
    from navd.estimation.base import FilterSetup
    from navd.estimation.geo import LocalFrame
    from navd.estimation.noise import ImuNoise

    cfg = Config()
    setup = FilterSetup(50.0, 1, ImuNoise.from_config(cfg.noise), LocalFrame(40.0, -105.0, 1600.0),
                        filter_params(cfg, "ins"), np.zeros(3))
    f = InsFilter(setup)
    assert f.time_offset_residual_s() == 0.0  # not started
    f.initialize_nominal(0.0, Nominal(lat=0.7, lon=-1.8), f.kf.default_sigmas(1.0, 0.1, 0.02, 0.1))
    f.kf.x.time_offset = -0.17
    var = float(f.kf.P[IT, IT])
    f.shift_time_offset(-0.22)
    assert f.time_offset_residual_s() == pytest.approx(0.05, abs=1e-12)
    assert f.kf.P[IT, IT] == var
    assert f.extra()["imu_time_offset_residual_s"] == pytest.approx(0.05, abs=1e-12)
