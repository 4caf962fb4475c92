"""Overlapping Allan deviation (IEEE Std 647 / NIST SP 1065 eq. 11) with EDF confidence intervals.

The input is a rate-like signal sampled uniformly at ``rate_hz`` (angular rate in rad/s, specific
force in m/s^2, ...).  Its time integral ("phase": angle, velocity) is formed once with a
cumulative sum; every averaging time tau = m / rate_hz then costs one vectorised second
difference over all channels.  That is what makes a 1,000,000 x 6 log take well under a second.

Confidence intervals use the equivalent degrees of freedom of the overlapping estimator
(NIST SP 1065 Table 5, the "simple" formulas) for the noise type that dominates at each tau,
identified from the local log-log slope, and the chi-squared distribution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

FloatArray = NDArray[np.float64]

ONE_SIGMA = math.erf(1 / math.sqrt(2))  # 0.6827


@dataclass(frozen=True)
class AllanResult:
    """Allan deviation per channel: arrays are (n_taus,) or (n_taus, n_channels)."""

    rate_hz: float
    taus_s: FloatArray
    m: NDArray[np.int64]
    adev: FloatArray
    adev_lo: FloatArray
    adev_hi: FloatArray
    edf: FloatArray
    n_terms: NDArray[np.int64]
    n_samples: int

    @property
    def avar(self) -> FloatArray:
        return self.adev**2


def tau_factors(
    n_samples: int,
    spacing: str | Sequence[float] = "octave",
    rate_hz: float = 1.0,
    per_decade: int = 10,
    max_fraction: float = 0.25,
) -> NDArray[np.int64]:
    """Averaging factors m (tau = m / rate_hz).

    spacing: "octave" (1, 2, 4, ...), "dense" (about ``per_decade`` log-spaced points per decade),
    "all" (every m) or explicit taus in seconds.  The largest m is ``max_fraction`` of the
    record so every estimate averages at least two full clusters.
    """
    if n_samples < 4:
        raise ValueError(f"need at least 4 samples for an Allan deviation, got {n_samples}")
    m_max = max(1, int(n_samples * max_fraction))
    if isinstance(spacing, str):
        if spacing == "octave":
            m = 2 ** np.arange(0, int(math.log2(m_max)) + 1)
        elif spacing == "dense":
            k = np.arange(0, int(math.log10(m_max) * per_decade) + 1)
            m = np.unique(np.round(10 ** (k / per_decade)))
        elif spacing == "all":
            m = np.arange(1, m_max + 1)
        else:
            raise ValueError(f"unknown tau spacing {spacing!r} (octave, dense, all or a list of taus)")
    else:
        m = np.unique(np.round(np.asarray(spacing, dtype=float) * rate_hz))
    m = m[(m >= 1) & (m <= (n_samples - 1) // 2)]
    if m.size == 0:
        raise ValueError("no valid averaging time for this record length")
    return np.asarray(m, dtype=np.int64)


def integrate(x: FloatArray, rate_hz: float) -> FloatArray:
    """Channel-major "phase" (n_channels, n+1): cumulative integral of the mean-removed signal.

    The mean is removed first (it cancels in the second difference) to keep the
    cumulative sum small and the differences exact to float64 rounding.
    """
    x2 = np.asarray(x, dtype=np.float64)
    if x2.ndim == 1:
        x2 = x2[:, None]
    xt = x2.T.copy()  # channel-major copy: contiguous rows make every later pass fast
    xt -= xt.mean(axis=1, keepdims=True)
    phase = np.empty((xt.shape[0], xt.shape[1] + 1))
    phase[:, 0] = 0.0
    np.cumsum(xt, axis=1, out=phase[:, 1:])
    phase /= rate_hz
    return phase


_BLOCK = 16384  # columns per pass: keeps the working set in cache


def overlapping_avar(phase: FloatArray, rate_hz: float, m: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.int64]]:
    """Overlapping Allan variance (n_taus, n_channels) from channel-major phase, and term counts."""
    c, n_phase = phase.shape
    out = np.empty((m.size, c))
    n_terms = n_phase - 2 * m
    buf = np.empty((c, _BLOCK))
    for i, mj in enumerate(m.tolist()):
        n = n_phase - 2 * mj
        acc = np.zeros(c)
        for k0 in range(0, n, _BLOCK):
            k1 = min(n, k0 + _BLOCK)
            d = buf[:, : k1 - k0]
            # x[k+2m] - 2 x[k+m] + x[k], in place (no temporaries)
            np.subtract(phase[:, 2 * mj + k0 : 2 * mj + k1], phase[:, mj + k0 : mj + k1], out=d)
            d -= phase[:, mj + k0 : mj + k1]
            d += phase[:, k0:k1]
            acc += np.einsum("ij,ij->i", d, d)
        out[i] = acc / (2.0 * n * (mj / rate_hz) ** 2)
    return out, n_terms.astype(np.int64)


def edf_overlapping(n_phase: int, m: NDArray[np.int64], alpha: NDArray[np.int64]) -> FloatArray:
    """Equivalent degrees of freedom of the overlapping Allan variance (NIST SP 1065 Table 5).

    alpha is the power-law exponent of the rate-noise PSD (S(f) ~ f^alpha): +2 white phase
    (quantisation), 0 white rate (ARW/VRW), -1 flicker (bias instability), -2 random walk (RRW).
    Arrays broadcast: m (n_taus, 1), alpha (n_taus, n_channels).
    """
    N = float(n_phase)
    mm = np.broadcast_to(np.asarray(m, dtype=float).reshape(-1, 1), np.shape(alpha))
    al = np.asarray(alpha)
    edf = np.empty(al.shape)
    wp = (N + 1) * (N - 2 * mm) / (2 * (N - mm))
    a = np.maximum((N - 1) / (2 * mm), 1.0 + 1e-9)
    b = (2 * mm + 1) * (N - 1) / 4
    fp = np.exp(np.sqrt(np.log(a) * np.log(b)))
    wf = (3 * (N - 1) / (2 * mm) - 2 * (N - 2) / N) * (4 * mm**2) / (4 * mm**2 + 5)
    ff = np.where(mm == 1, 2 * (N - 2) / (2.3 * N - 4.9), 5 * N**2 / (4 * mm * (N + 3 * mm)))
    rf = (N - 2) / (mm * (N - 3) ** 2) * ((N - 1) ** 2 - 3 * mm * (N - 1) + 4 * mm**2)
    for value, arr in ((2, wp), (1, fp), (0, wf), (-1, ff), (-2, rf)):
        sel = al == value
        edf[sel] = arr[sel]
    return np.maximum(edf, 1.0)


def noise_alpha(taus_s: FloatArray, adev: FloatArray) -> NDArray[np.int64]:
    """Dominant power-law noise per tau from the local log-log slope mu of adev (alpha = -2 mu - 1)."""
    lt = np.log(taus_s)
    la = np.log(np.maximum(adev, 1e-300))
    if lt.size < 2:
        return np.zeros(adev.shape, dtype=np.int64)
    slope = np.gradient(la, lt, axis=0)
    alpha = np.rint(np.clip(-2.0 * slope - 1.0, -2, 2))
    alpha[alpha == 1] = 2  # flicker phase is rare in inertial sensors; treat as white phase
    return alpha.astype(np.int64)


def confidence(adev: FloatArray, edf: FloatArray, ci: float = ONE_SIGMA) -> tuple[FloatArray, FloatArray]:
    """Chi-squared confidence interval (lo, hi) of a deviation for the given EDF (SP 1065 eq. 45)."""
    lo_q = (1 - ci) / 2
    chi_lo = stats.chi2.ppf(lo_q, edf)
    chi_hi = stats.chi2.ppf(1 - lo_q, edf)
    return adev * np.sqrt(edf / chi_hi), adev * np.sqrt(edf / chi_lo)


def allan(
    x: FloatArray,
    rate_hz: float,
    taus: str | Sequence[float] = "octave",
    ci: float = ONE_SIGMA,
    max_fraction: float = 0.25,
) -> AllanResult:
    """Overlapping Allan deviation of ``x`` (n,) or (n, channels) sampled at ``rate_hz``."""
    if rate_hz <= 0:
        raise ValueError("rate_hz must be > 0")
    x2 = np.asarray(x, dtype=np.float64)
    if x2.ndim == 1:
        x2 = x2[:, None]
    if not np.all(np.isfinite(x2)):
        raise ValueError("Allan deviation needs finite samples (drop or fill NaN first)")
    n = x2.shape[0]
    m = tau_factors(n, taus, rate_hz, max_fraction=max_fraction)
    phase = integrate(x2, rate_hz)
    avar, n_terms = overlapping_avar(phase, rate_hz, m)
    adev = np.sqrt(avar)
    taus_s = m / rate_hz
    alpha = noise_alpha(taus_s, adev)
    edf = edf_overlapping(n + 1, m, alpha)
    lo, hi = confidence(adev, edf, ci)
    return AllanResult(
        rate_hz=float(rate_hz),
        taus_s=taus_s,
        m=m,
        adev=adev,
        adev_lo=lo,
        adev_hi=hi,
        edf=edf,
        n_terms=n_terms,
        n_samples=n,
    )
