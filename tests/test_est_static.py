"""Standstill: 10 minutes of simulated MotionNode noise, and the ADIS16405 static runs (opt-in)."""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from navd.config import Config, from_dict
from navd.estimation.engine.engine import Engine
from navd.estimation.noise import ImuNoise
from navd.estimation.sim.drive import simulate_drive
from navd.model.samples import Event, ImuSample, NavState


def _static_states(cfg: Config, samples: list[object], name: str) -> tuple[list[NavState], list[Event]]:
    eng = Engine(cfg, name)
    for s in samples:
        eng.push(s)  # type: ignore[arg-type]
    out = eng.finish()
    states = [o for o in out if isinstance(o, NavState) and o.mode not in ("warming", "aligning")]
    return states, [o for o in out if isinstance(o, Event)]


@pytest.mark.parametrize("name", ["ekf", "ukf"])
def test_ten_minute_static_log_with_motionnode_noise(name: str) -> None:
    cfg = from_dict({"alignment": {"heading_source": "auto"}})  # magnetometer heading at standstill
    drive = simulate_drive(5, ImuNoise.from_config(cfg.noise), profile=((600.0, 0.0, 0.0),), magnetometer=True,
                           heading0_deg=123.0)
    states, events = _static_states(cfg, drive.samples(), name)
    assert any(e.kind == "alignment.done" for e in events)
    assert states[-1].t > 599.0 and states[0].t < 10.0
    assert all(s.mode == "zvu" for s in states)
    roll = np.array([s.roll_deg for s in states])
    pitch = np.array([s.pitch_deg for s in states])
    assert roll.std() < 0.03 and pitch.std() < 0.03
    lat = np.array([s.lat_deg for s in states])
    lon = np.array([s.lon_deg for s in states])
    assert np.ptp(lat) == 0.0 and np.ptp(lon) == 0.0  # position drift exactly 0 at standstill
    heading = np.array([s.heading_deg for s in states])
    assert np.ptp(heading) < 1e-9  # held (UKF: sigma-point mean round-off only)
    assert abs((heading[0] - 123.0 + 180) % 360 - 180) < 5.0  # magnetometer heading
    assert all(s.speed_mps < 0.01 for s in states)


G = 9.80665
ADIS_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "imudata-adis16405-static"


@pytest.mark.optin
@pytest.mark.skipif(os.environ.get("NAVD_OPTIN") != "1", reason="opt-in: set NAVD_OPTIN=1 (CC BY-NC-SA data)")
def test_adis16405_static_runs() -> None:
    import rdata

    files = sorted(ADIS_DIR.glob("adis_16405_imu*.rda"))
    assert files, f"no ADIS16405 data in {ADIS_DIR}"
    cfg = from_dict({"alignment": {"heading_source": "gnss"}, "zvu": {"accel_std_max_mps2": 0.5,
                                                                         "gyro_std_max_degps": 3.0}})
    for path in files:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # rdata: no constructor for R class "imu" (values intact)
            parsed = rdata.read_rda(str(path))
        (obj,) = parsed.values()
        # minutes 20-30: after the 10-20 min warm-up the thesis prescribes (before it, the
        # accelerometer's own tilt wanders ~0.1 deg with its bias; the filter follows it)
        arr = _imu_array(obj)[120000:180000]
        n = len(arr)
        samples: list[object] = []
        t = np.arange(n) / 100.0
        for i in range(n):
            samples.append(ImuSample(t=float(t[i]), accel_mps2=[float(v) * G for v in arr[i, 3:6]],
                                     gyro_radps=[math.radians(float(v)) for v in arr[i, 0:3]], seq=i))
        eng = Engine(cfg, "ekf")
        for s in samples:
            eng.push(s)  # type: ignore[arg-type]
        out = eng.finish()
        st = [o for o in out if isinstance(o, NavState) and o.roll_deg is not None]
        roll = np.array([o.roll_deg for o in st[500:]])
        pitch = np.array([o.pitch_deg for o in st[500:]])
        assert roll.std() < 0.03 and pitch.std() < 0.03, (path.name, roll.std(), pitch.std())


def _imu_array(obj: object) -> np.ndarray:
    """The imudata 'imu' object: gyro x/y/z (deg/s) then accel x/y/z (g) columns (SOURCES.md)."""
    a = np.asarray(getattr(obj, "values", obj), dtype=float)
    if a.ndim != 2 or a.shape[1] < 6:
        raise AssertionError(f"unexpected ADIS array shape {a.shape}")
    if not math.isfinite(float(a[0, 0])):
        raise AssertionError("NaN in ADIS data")
    return a


def test_warm_up_detection_from_frame_statistics() -> None:
    cfg = from_dict({"alignment": {"heading_source": "auto", "warmup_detect": True}})
    drive = simulate_drive(6, ImuNoise.from_config(cfg.noise), profile=((300.0, 0.0, 0.0),), magnetometer=True,
                           warmup_bias_mps2=0.05, warmup_tau_s=120.0)
    states, events = _static_states(cfg, drive.samples(), "ekf")
    done = [e for e in events if e.kind == "warmup.done"]
    # frame-to-frame drift 0.05/120 exp(-t/120) * 20 s falls below 2 mm/s^2 after ~170 s
    assert len(done) == 1 and 160.0 < done[0].t < 230.0
    start = [e for e in events if e.kind == "alignment.done"]
    assert start and start[0].t >= done[0].t
    assert states and states[0].t_fused >= done[0].t  # type: ignore[operator]
    # without detection the same log navigates after seconds
    _, ev2 = _static_states(from_dict({"alignment": {"heading_source": "auto"}}), drive.samples(), "ekf")
    assert not any(e.kind == "warmup.done" for e in ev2)
    assert [e for e in ev2 if e.kind == "alignment.done"][0].t < 10.0
