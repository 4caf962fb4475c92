"""Frame statistics of static IMU data (seed-brief section 3): what a sensor does over hours.

* frame means/stds of N samples (default 1000): warm-up drift and in-run stability;
* resolution: the quantisation step of the output;
* static bias from the MODE of the quantised signal (the thesis' estimator: robust to
  outliers and good from ~100 samples);
* warm-up time: after it, every frame mean stays within a tolerance of the settled value;
* PDF against a Gaussian (skewness, excess kurtosis, Kolmogorov-Smirnov D, histogram overlap);
* Welch spectrum and the useful bandwidth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal
from scipy import stats as sps

from navd.analysis.inputs import SI_UNIT, ImuLog, kind

FloatArray = NDArray[np.float64]


def frame_stats(x: FloatArray, rate_hz: float, frame: int = 1000) -> dict[str, FloatArray]:
    """Mean and std of consecutive frames of ``frame`` samples; t_s is the frame centre (from start)."""
    n = (x.size // frame) * frame
    if n == 0:
        raise ValueError(f"fewer samples ({x.size}) than one frame ({frame})")
    f = x[:n].reshape(-1, frame)
    t = (np.arange(f.shape[0]) * frame + frame / 2) / rate_hz
    return {"t_s": t, "mean": f.mean(axis=1), "std": f.std(axis=1, ddof=1)}


def resolution(x: FloatArray) -> float | None:
    """Quantisation step of the signal, None when it is not visibly quantised."""
    u = np.unique(x)
    if u.size < 2:
        return None
    d = np.diff(u)
    dmin = float(d.min())
    # levels may be skipped (diffs are multiples of the step), but in quantised data most
    # neighbouring levels are one step apart; continuous data has no such common gap
    small = d[d < 1.5 * dmin]
    if small.size < 0.3 * d.size:
        return None
    # mean, not median: a step rounded for printing (0.0076 -> 0.007/0.008) averages back
    return float(np.mean(small))


def mode_value(x: FloatArray, step: float | None) -> float:
    """MODE of the signal: the most frequent level if quantised, else the histogram peak."""
    if step is not None:
        vals, counts = np.unique(x, return_counts=True)
        return float(vals[int(np.argmax(counts))])
    lo, hi = np.percentile(x, [0.5, 99.5])
    if hi <= lo:
        return float(np.median(x))
    iqr = float(np.subtract(*np.percentile(x, [75, 25])))
    width = 2 * iqr / max(x.size, 1) ** (1 / 3) if iqr > 0 else (hi - lo) / 50
    bins = int(np.clip((hi - lo) / width, 10, 2000))
    h, e = np.histogram(x, bins=bins, range=(lo, hi))
    i = int(np.argmax(h))
    return float(0.5 * (e[i] + e[i + 1]))


def warmup_time(
    t_s: FloatArray, means: FloatArray, frame_std: FloatArray, frame: int, tolerance: float | None = None,
    smooth: int = 9,
) -> tuple[float | None, float, float]:
    """(warm-up end [s] or None if never settled, tolerance used, settled value).

    The frame means are smoothed by a running median of ``smooth`` frames (single spiky
    frames are not drift).  Settled value: median of the last quarter.  Default tolerance:
    three times the larger of the settled scatter (robust std of the smoothed means over the
    last half) and the white-noise standard error of one frame mean.
    """
    k = means.size
    sm = _running_median(means, smooth) if k >= smooth else means
    settled = float(np.median(sm[-max(1, k // 4) :]))
    if tolerance is None:
        tail = sm[k // 2 :]
        mad = float(np.median(np.abs(tail - np.median(tail)))) * 1.4826 if tail.size > 2 else 0.0
        se = float(np.median(frame_std)) / math.sqrt(frame)
        tolerance = 3.0 * max(mad, se)
    outside = np.flatnonzero(np.abs(sm - settled) > tolerance)
    if outside.size == 0:
        return 0.0, tolerance, settled
    last = int(outside[-1])
    if last >= k - max(1, k // 4):
        return None, tolerance, settled
    half_frame = (t_s[1] - t_s[0]) / 2 if t_s.size > 1 else 0.0
    return float(t_s[last] + half_frame), tolerance, settled


def _running_median(x: FloatArray, w: int) -> FloatArray:
    pad = w // 2
    xp = np.pad(x, pad, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(xp, w)
    return np.median(win, axis=1)


def normality(x: FloatArray, step: float | None) -> dict[str, float]:
    """How Gaussian the PDF is (after removing a linear trend)."""
    n = x.size
    tt = np.arange(n)
    y = x - np.polyval(np.polyfit(tt, x, 1), tt) if n > 2 else x - x.mean()
    sd = float(y.std())
    if sd == 0:
        return {"skewness": 0.0, "excess_kurtosis": 0.0, "ks_d": 1.0, "overlap": 0.0}
    # the KS test against a continuous law needs de-quantised data: dither by one step
    rng = np.random.default_rng(0)
    yd = y + (rng.uniform(-0.5, 0.5, n) * step if step else 0.0)
    ks = sps.kstest(yd / yd.std(), "norm").statistic
    if step:
        edges = np.arange(y.min() - step / 2, y.max() + step, step)
    else:
        edges = np.histogram_bin_edges(y, bins="fd")
    if edges.size > 4000:
        edges = np.linspace(edges[0], edges[-1], 4001)
    h, e = np.histogram(y, bins=edges)
    p_emp = h / n
    p_gauss = np.diff(sps.norm.cdf(e, loc=0.0, scale=sd))
    overlap = float(1.0 - 0.5 * np.sum(np.abs(p_emp - p_gauss)))
    return {
        "skewness": float(sps.skew(y)),
        "excess_kurtosis": float(sps.kurtosis(y)),
        "ks_d": float(ks),
        "overlap": overlap,
    }


def spectrum(x: FloatArray, rate_hz: float, nperseg: int = 2048, margin_db: float = 6.0) -> dict[str, Any]:
    """Welch PSD (one-sided, unit^2/Hz) and two bandwidth measures.

    bandwidth_hz: highest frequency where the (log-smoothed) PSD is ``margin_db`` above the
    noise floor (median PSD of the top fifth of the band): where signal stops and white
    sensor noise begins.  f95_hz: frequency below which 95 % of the AC power lies.
    """
    nper = int(min(nperseg, max(256, x.size // 8), x.size))  # short records: average >= 8 segments
    f, p = signal.welch(x, fs=rate_hz, nperseg=nper, detrend="constant")
    floor = float(np.median(p[f >= 0.8 * f[-1]])) if f.size > 5 else float(np.median(p))
    smooth = np.convolve(p, np.ones(5) / 5, mode="same") if p.size > 10 else p
    above = np.flatnonzero(smooth[1:] > floor * 10 ** (margin_db / 10)) + 1
    bw = float(f[above[-1]]) if above.size else float(f[1] if f.size > 1 else 0.0)
    c = np.cumsum(p[1:])
    f95 = float(f[1:][np.searchsorted(c, 0.95 * c[-1])]) if c.size and c[-1] > 0 else 0.0
    return {"f_hz": f, "psd": p, "floor": floor, "bandwidth_hz": bw, "f95_hz": f95}


def channel_stats(
    x: FloatArray, rate_hz: float, frame: int = 1000, tolerance: float | None = None, normality_window_s: float = 300.0
) -> dict[str, Any]:
    step = resolution(x)
    fr = frame_stats(x, rate_hz, frame)
    warm, tol, settled = warmup_time(fr["t_s"], fr["mean"], fr["std"], frame, tolerance)
    # the PDF over "a few minutes" of settled data (the thesis' statement is about that span)
    w = int(min(x.size, normality_window_s * rate_hz))
    start = int((warm or 0.0) * rate_hz)
    start = min(start, x.size - w)
    return {
        "n": int(x.size),
        "mean": float(x.mean()),
        "std": float(x.std(ddof=1)),
        "median": float(np.median(x)),
        "mode": mode_value(x, step),
        "mode_first_100": mode_value(x[:100], step) if x.size >= 100 else None,
        "resolution": step,
        "warmup_s": warm,
        "warmup_tolerance": tol,
        "settled_mean": settled,
        "frames": fr,
        "normality": normality(x[start : start + w], step),
        "spectrum": spectrum(x, rate_hz),
    }


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [float(a) for a in v]
    if isinstance(v, dict):
        return {k: _jsonable(a) for k, a in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def stats_report(
    log: ImuLog, channels: Sequence[str] | None = None, frame: int = 1000, tolerance: dict[str, float] | None = None
) -> dict[str, Any]:
    """The ``navd stats --json`` document; tolerance per sensor kind (gyro/accel/mag), SI."""
    out: dict[str, Any] = {}
    for name in log.names(channels):
        tol = (tolerance or {}).get(kind(name))
        d = channel_stats(log.channels[name], log.rate_hz, frame, tol)
        d["unit"] = SI_UNIT[kind(name)]
        out[name] = _jsonable(d)
    return {"rate_hz": log.rate_hz, "frame": frame, "source": log.source, "duration_s": float(log.t_s[-1] - log.t_s[0]), "channels": out}
