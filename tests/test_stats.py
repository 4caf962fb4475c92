"""Frame statistics: resolution, MODE bias, warm-up, normality, spectrum; `navd stats`; input loaders."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from navd.analysis.inputs import load_imu, parse_columns
from navd.analysis.stats import frame_stats, mode_value, normality, resolution, spectrum, warmup_time
from navd.cli import main
from navd.data import bundled_drive_path, bundled_drive_source_dir
from navd.model.errors import UsageError

RATE = 60.0  # the thesis' static MotionNode tests


def _warming_accel(seed: int = 0, step: float = 0.0048) -> tuple[np.ndarray, float]:
    """1 h of quantised accelerometer output whose bias settles with a 4-minute time constant."""
    rng = np.random.default_rng(seed)
    n = int(3600 * RATE)
    t = np.arange(n) / RATE
    bias = 0.2275 + 0.05 * np.exp(-t / 240.0)
    x = bias + rng.normal(0, 0.02, n)
    return np.round(x / step) * step, step


def test_resolution_and_mode() -> None:
    x, step = _warming_accel()
    assert resolution(x) == pytest.approx(step, rel=1e-6)
    assert resolution(np.random.default_rng(0).normal(size=5000)) is None
    tail = x[-100:]  # ~100 samples suffice for the MODE
    assert abs(mode_value(tail, step) - 0.2275) <= 1.5 * step
    y = np.random.default_rng(1).normal(2.0, 0.1, 20000)
    assert mode_value(y, None) == pytest.approx(2.0, abs=0.02)


def test_warmup_found_on_exponential_drift() -> None:
    x, _ = _warming_accel()
    fr = frame_stats(x, RATE, 1000)
    assert fr["mean"].size == x.size // 1000
    warm, tol, settled = warmup_time(fr["t_s"], fr["mean"], fr["std"], 1000, tolerance=0.002)
    # 0.05 exp(-t / 240 s) < 0.002 after t = 240 ln 25 = 773 s
    assert warm is not None and 600 < warm < 950
    assert settled == pytest.approx(0.2275, abs=0.002)
    # a drift that never ends is reported as never settled
    ramp = fr["mean"] + np.linspace(0, 0.05, fr["mean"].size)
    assert warmup_time(fr["t_s"], ramp, fr["std"], 1000, tolerance=0.002)[0] is None
    # default tolerance: from the settled scatter
    warm2, tol2, _ = warmup_time(fr["t_s"], fr["mean"], fr["std"], 1000)
    assert warm2 is not None and 500 < warm2 < 1500 and tol2 > 0


def test_normality_measures() -> None:
    rng = np.random.default_rng(3)
    g = normality(rng.normal(0, 1, 20000), None)
    u = normality(rng.uniform(-1, 1, 20000), None)
    assert abs(g["excess_kurtosis"]) < 0.1 and g["ks_d"] < 0.02 and g["overlap"] > 0.95
    assert u["excess_kurtosis"] < -1.0 and u["ks_d"] > 0.04 and u["overlap"] < g["overlap"]
    q = normality(np.round(rng.normal(0, 2, 20000)), 1.0)  # quantised Gaussian is still Gaussian
    assert q["ks_d"] < 0.02 and q["overlap"] > 0.95


def test_spectrum_bandwidth() -> None:
    rng = np.random.default_rng(4)
    n = 60000
    t = np.arange(n) / 100.0
    x = np.sin(2 * np.pi * 1.5 * t) + 0.5 * np.sin(2 * np.pi * 3.0 * t) + rng.normal(0, 0.05, n)
    sp = spectrum(x, 100.0)
    assert 2.9 <= sp["bandwidth_hz"] <= 3.5
    assert sp["f95_hz"] == pytest.approx(3.0, abs=0.2)  # 80 % of the power is at 1.5 Hz, the rest at 3 Hz
    white = spectrum(rng.normal(size=n), 100.0)
    assert white["f95_hz"] > 40.0


def test_stats_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    x, step = _warming_accel()
    x = x[::4][: 40000]  # 15 Hz, ~44 min, keeps the test quick
    p = tmp_path / "imu.csv"
    with open(p, "w") as f:
        f.write("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for i, v in enumerate(x):
            f.write(f"{i / 15:.4f},{v:.6f},0.0,-9.81,0.001,0,0\n")
    png1, png2 = tmp_path / "frames.png", tmp_path / "spec.png"
    assert main(["stats", str(p), "--frame", "250", "--json", "--plot", str(png1), "--spectrum-plot", str(png2),
                 "--accel-tolerance", "0.002", "--channels", "accel_x"]) == 0
    doc = json.loads(capsys.readouterr().out)
    c = doc["channels"]["accel_x"]
    assert list(doc["channels"]) == ["accel_x"] and doc["frame"] == 250
    assert c["resolution"] == pytest.approx(step, rel=1e-3)
    assert c["warmup_s"] is not None and 500 < c["warmup_s"] < 1000
    assert len(c["frames"]["mean"]) == 40000 // 250
    assert png1.stat().st_size > 10_000 and png2.stat().st_size > 10_000
    assert main(["stats", str(p)]) == 0
    out = capsys.readouterr().out
    assert "accel_x" in out and "MODE" in out
    assert main(["stats", str(p), "--frame", "1"]) == 2


def test_loaders_neutral_mapped_mcap() -> None:
    # the bundled drive's raw CSV: no header, accel g, gyro deg/s, time in ms
    src = bundled_drive_source_dir() / "imu_1934.csv"
    cols = "accel_x=0:g,accel_y=1:g,accel_z=2:g,gyro_x=3:deg/s,gyro_y=4:deg/s,gyro_z=5:deg/s,t=6:ms"
    log = load_imu(src, columns=cols)
    assert log.rate_hz == pytest.approx(100.0, rel=0.01)
    assert log.channels["accel_z"][:100].mean() == pytest.approx(1.005 * 9.80665, abs=0.1)
    assert log.channels["gyro_x"].dtype == np.float64
    mc = load_imu(bundled_drive_path())
    assert mc.n == log.n - 2  # the importer skips the first and the last line
    assert mc.rate_hz == pytest.approx(100.0, rel=0.01)
    w = mc.window(10.0, 20.0)
    assert w.n == pytest.approx(1000, abs=3)
    with pytest.raises(UsageError, match="unknown channel"):
        parse_columns("speed=3")
    with pytest.raises(UsageError, match="unit"):
        parse_columns("gyro_x=3:g")
    with pytest.raises(UsageError):
        load_imu(src)  # no header, no mapping


def test_allan_on_bundled_standstill(capsys: pytest.CaptureFixture[str]) -> None:
    """The drive's first 30 s are a standstill (engine idling): the analyses run on a recording."""
    assert main(["allan", str(bundled_drive_path()), "--end", "30", "--channels", "gyro_z", "accel_z", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    n = doc["channels"]["gyro_z"]["terms"]["N"]
    assert n["unit"] == "deg/sqrt(h)" and 0.1 < n["value"] < 100 and math.isfinite(n["std"])
    assert doc["duration_s"] == pytest.approx(30, abs=0.1)
