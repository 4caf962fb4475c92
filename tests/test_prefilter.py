"""Pre-filters: Chebyshev II design meets its bands, wavelet and LKF reduce noise, causal = streaming."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from navd.analysis.prefilter import (
    ImuPrefilter,
    Prefilter,
    cheby2_sos,
    filter_offline,
    lkf_gain,
    wavelet_denoise,
)
from navd.config import Config, ConfigError, PrefilterConfig, loads
from navd.model.samples import ImuSample

RATE = 100.0


def _signal(n: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / RATE
    clean = np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 2.1 * t + 1.0)
    rng = np.random.default_rng(seed)
    return clean, clean + rng.normal(0, 0.3, n)


def test_cheby2_meets_pass_and_stop_band() -> None:
    sos = cheby2_sos(RATE, 5.0, 10.0, ripple_db=1.0, attenuation_db=40.0)
    f, h = signal.sosfreqz(sos, worN=4096, fs=RATE)
    db = 20 * np.log10(np.maximum(np.abs(h), 1e-12))
    assert db[f <= 5.0].min() > -1.0 - 1e-6
    assert db[f >= 10.0].max() < -40.0 + 1e-6
    fixed = cheby2_sos(RATE, 5.0, 10.0, attenuation_db=30.0, order=3)
    assert fixed.shape[0] == 2  # order 3 -> two sections
    with pytest.raises(ValueError, match="stop_hz"):
        cheby2_sos(RATE, 5.0, 60.0)
    with pytest.raises(ValueError, match="pass_hz"):
        cheby2_sos(RATE, 12.0, 10.0)


@pytest.mark.parametrize("kind", ["cheby2", "wavelet", "cheby2+lkf"])
def test_offline_filters_reduce_noise_without_delay(kind: str) -> None:
    clean, noisy = _signal()
    cfg = replace(PrefilterConfig(), kind=kind)
    y = filter_offline(noisy, RATE, cfg)
    err_raw = np.sqrt(np.mean((noisy - clean) ** 2))
    err = np.sqrt(np.mean((y[200:-200] - clean[200:-200]) ** 2))
    assert err < 0.5 * err_raw
    # zero phase: the best alignment with the clean signal is at lag 0
    lags = range(-10, 11)
    xc = [np.dot(np.roll(y, k)[200:-200], clean[200:-200]) for k in lags]
    assert list(lags)[int(np.argmax(xc))] == 0


@pytest.mark.parametrize("kind", ["cheby2", "cheby2+lkf", "wavelet"])
def test_causal_blocks_equal_one_pass_and_lag(kind: str) -> None:
    clean, noisy = _signal(n=1500)
    cfg = replace(PrefilterConfig(), kind=kind, wavelet_window=64)
    x = np.column_stack([noisy, -noisy])
    whole = Prefilter(cfg, RATE, ["accel", "gyro"]).process(x)
    p = Prefilter(cfg, RATE, ["accel", "gyro"])
    parts = np.vstack([p.process(x[i : i + 37]) for i in range(0, x.shape[0], 37)])
    np.testing.assert_allclose(parts, whole, atol=1e-12)
    np.testing.assert_allclose(whole[:, 1], -whole[:, 0], atol=1e-9)
    err_raw = np.sqrt(np.mean((noisy - clean)[300:] ** 2))
    if kind != "wavelet":
        # causal: lags the signal by about its group delay, and no output depends on the future
        k = int(round(p.delay_s * RATE))
        assert 1 <= k <= 20
        err = np.sqrt(np.mean((whole[300:, 0] - clean[300 - k : clean.size - k]) ** 2))
        x2 = x.copy()
        x2[1000:] += 5.0
        changed = Prefilter(cfg, RATE, ["accel", "gyro"]).process(x2)
        np.testing.assert_array_equal(changed[:1000], whole[:1000])
    else:
        err = np.sqrt(np.mean((whole[300:, 0] - clean[300:]) ** 2))
    assert err < 0.8 * err_raw


def test_lkf_gain_limits() -> None:
    assert lkf_gain(1.0, 1e-6, RATE) == pytest.approx(1.0, abs=1e-6)  # perfect sensor: follow it
    assert lkf_gain(1e-6, 1.0, RATE) < 1e-3  # constant signal: average
    k = lkf_gain(0.5, 0.05, RATE)
    assert 0.3 < k < 0.9


def test_wavelet_rules_and_shapes() -> None:
    clean, noisy = _signal()
    for rule in ("universal", "bayes"):
        for mode in ("soft", "hard"):
            y = wavelet_denoise(noisy, "sym8", 5, rule, mode)
            assert y.shape == noisy.shape
            assert np.sqrt(np.mean((y - clean) ** 2)) < np.sqrt(np.mean((noisy - clean) ** 2))
    with pytest.raises(ValueError):
        wavelet_denoise(noisy, rule="magic")


def test_imu_prefilter_on_samples_and_config() -> None:
    cfg = loads('[prefilter]\nkind = "cheby2+lkf"\npass_hz = 4.0\nstop_hz = 9.0\n').prefilter
    f = ImuPrefilter(cfg, RATE)
    rng = np.random.default_rng(0)
    out = []
    for i in range(500):
        s = ImuSample(t=i / RATE, accel_mps2=list(rng.normal(0, 0.3, 3) + [0, 0, -9.81]),
                      gyro_radps=list(rng.normal(0, 0.01, 3)), seq=i)
        out.append(f.push(s))
    assert out[10].t == pytest.approx(10 / RATE) and out[10].seq == 10
    acc = np.array([o.accel_mps2 for o in out[100:]])
    assert acc[:, 2].mean() == pytest.approx(-9.81, abs=0.05)
    assert acc.std(axis=0).max() < 0.1  # 0.3 m/s^2 white noise, 4 Hz pass band of 50 Hz
    passthrough = ImuPrefilter(Config().prefilter, RATE)
    s = ImuSample(t=0.0, accel_mps2=[1.0, 2.0, 3.0], gyro_radps=[0.0, 0.0, 0.0])
    assert passthrough.push(s) is s  # default kind none
    with pytest.raises(ConfigError):
        loads('[prefilter]\nkind = "butterworth"\n')
