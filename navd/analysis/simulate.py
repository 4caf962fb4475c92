"""Synthetic inertial-sensor noise with known Allan terms (for tests, benchmarks and plots).

All coefficients are SI, as in :mod:`navd.analysis.noise_fit`: white rate N [y sqrt(s)],
bias instability B [y] (flicker, one-sided PSD B^2 / (pi f), IEEE Std 952), rate random walk
K [y / sqrt(s)], first-order Gauss-Markov (steady-state std q [y], correlation time tc [s]).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def flicker(n: int, rate_hz: float, b: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """Flicker (1/f) noise whose Allan deviation floor is 0.664 B (FFT shaping, 2x padded)."""
    m = 2 * n
    f = np.fft.rfftfreq(m, 1.0 / rate_hz)
    psd = np.zeros_like(f)
    psd[1:] = b**2 / (math.pi * f[1:])  # one-sided
    spec = np.fft.rfft(rng.standard_normal(m)) * np.sqrt(psd * rate_hz / 2.0)
    return np.fft.irfft(spec, m)[:n]


def imu_noise(
    n: int,
    rate_hz: float,
    n_wn: float = 0.0,
    b: float = 0.0,
    k: float = 0.0,
    gm_std: float = 0.0,
    gm_tau_s: float = 100.0,
    channels: int = 1,
    seed: int = 0,
) -> NDArray[np.float64]:
    """(n, channels) samples of white + flicker + random-walk (+ Gauss-Markov) rate noise."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    out = np.zeros((n, channels))
    for c in range(channels):
        x = np.zeros(n)
        if n_wn:
            x += rng.standard_normal(n) * n_wn * math.sqrt(rate_hz)
        if b:
            x += flicker(n, rate_hz, b, rng)
        if k:
            x += np.cumsum(rng.standard_normal(n)) * k * math.sqrt(dt)
        if gm_std:
            phi = math.exp(-dt / gm_tau_s)
            w = rng.standard_normal(n) * gm_std * math.sqrt(1 - phi**2)
            g = np.empty(n)
            g[0] = rng.standard_normal() * gm_std
            for i in range(1, n):  # short loops only (tests); scipy.signal.lfilter would do too
                g[i] = phi * g[i - 1] + w[i]
            x += g
        out[:, c] = x
    return out
