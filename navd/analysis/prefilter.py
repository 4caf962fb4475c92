"""IMU pre-filters against high-frequency noise (seed-brief section 4).

Three kinds, selected by ``[prefilter] kind``:

* ``cheby2``: Chebyshev type II low-pass (scipy.signal), designed from the pass/stop band and
  ripple/attenuation (or a fixed order); flat pass band, equiripple stop band.
* ``wavelet``: wavelet denoising (PyWavelets): decompose to ``level``, shrink the detail
  coefficients with the universal or BayesShrink threshold, reconstruct.
* ``cheby2+lkf``: the thesis' best: the Chebyshev II output smoothed by a linear Kalman filter
  per channel (random-walk signal model, process density q, measurement std r).  With
  constant q and r the filter runs at its steady-state gain from the first sample, which
  makes it a first-order recursion that is cheap to run live and exact to run backwards.

Every kind has a causal streaming form (:class:`Prefilter`, :class:`ImuPrefilter`: the live
loop; state carried between blocks, no look-ahead) and a zero-phase offline form
(:func:`filter_offline`: forward-backward; the RTS smoother for the LKF).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from navd.config import PrefilterConfig
from navd.model.errors import UsageError
from navd.model.samples import ImuSample

FloatArray = NDArray[np.float64]

KINDS = ("none", "cheby2", "wavelet", "cheby2+lkf")


# ----------------------------------------------------------------------------- design


def cheby2_sos(
    rate_hz: float,
    pass_hz: float,
    stop_hz: float,
    ripple_db: float = 1.0,
    attenuation_db: float = 40.0,
    order: int = 0,
) -> FloatArray:
    """Second-order sections of the Chebyshev II low-pass.

    order 0: the lowest order with at most ``ripple_db`` loss below ``pass_hz`` and at least
    ``attenuation_db`` above ``stop_hz`` (scipy.signal.cheb2ord).  A fixed order puts the
    ``attenuation_db`` edge at ``stop_hz``.
    """
    nyq = rate_hz / 2.0
    if not 0 < pass_hz < stop_hz:
        raise ValueError(f"[prefilter] pass_hz ({pass_hz}) must be > 0 and below stop_hz ({stop_hz})")
    if stop_hz >= nyq:
        raise ValueError(f"[prefilter] stop_hz ({stop_hz}) must be below half the IMU rate ({nyq:g} Hz)")
    if order <= 0:
        order, wn = signal.cheb2ord(pass_hz, stop_hz, ripple_db, attenuation_db, fs=rate_hz)
    else:
        wn = stop_hz
    return np.asarray(signal.cheby2(int(order), attenuation_db, wn, btype="low", output="sos", fs=rate_hz))


def lkf_gain(process_density: float, meas_std: float, rate_hz: float) -> float:
    """Steady-state Kalman gain of the random-walk level model x_k = x_k-1 + w, z = x + v."""
    q = process_density**2 / rate_hz
    r = meas_std**2
    p_pred = (q + math.sqrt(q * q + 4 * q * r)) / 2.0
    return p_pred / (p_pred + r)


def lkf_gains(cfg: PrefilterConfig, kinds: Sequence[str], rate_hz: float) -> FloatArray:
    """Per-channel LKF gain from the [prefilter] densities (gyro given in deg/s)."""
    ga = lkf_gain(cfg.lkf_accel_process_mps2_sqrts, cfg.lkf_accel_meas_mps2, rate_hz)
    gg = lkf_gain(math.radians(cfg.lkf_gyro_process_degps_sqrts), math.radians(cfg.lkf_gyro_meas_degps), rate_hz)
    return np.array([gg if k == "gyro" else ga for k in kinds])


# ----------------------------------------------------------------------------- wavelet


def wavelet_denoise(
    x: FloatArray, wavelet: str = "db4", level: int = 4, rule: str = "universal", mode: str = "soft"
) -> FloatArray:
    """Wavelet shrinkage of each column of x (n,) or (n, c); output has x's shape.

    The noise std is estimated per channel from the finest details (MAD / 0.6745).
    """
    try:
        import pywt  # optional (the wavelet prefilter is off by default): pip install 'navd[analysis]'
    except ImportError:
        raise UsageError("the wavelet prefilter needs PyWavelets (pip install 'navd[analysis]')") from None
    x2 = np.asarray(x, dtype=float)
    one = x2.ndim == 1
    cols = x2[:, None] if one else x2
    w = pywt.Wavelet(wavelet)
    n = cols.shape[0]
    lev = max(1, min(level, pywt.dwt_max_level(n, w.dec_len)))
    coeffs = pywt.wavedec(cols, w, level=lev, mode="symmetric", axis=0)
    sigma = np.median(np.abs(coeffs[-1]), axis=0) / 0.6745
    new = [coeffs[0]]
    for d in coeffs[1:]:
        if rule == "universal":
            thr = sigma * math.sqrt(2.0 * math.log(max(n, 2)))
        elif rule == "bayes":
            sx = np.sqrt(np.maximum(np.var(d, axis=0) - sigma**2, 0.0))
            thr = np.where(sx > 0, sigma**2 / np.maximum(sx, 1e-300), np.max(np.abs(d), axis=0))
        else:
            raise ValueError(f"[prefilter] threshold: unknown rule {rule!r}")
        new.append(np.column_stack([pywt.threshold(d[:, j], float(thr[j]), mode=mode) for j in range(d.shape[1])]))
    out = pywt.waverec(new, w, mode="symmetric", axis=0)[:n]
    return out[:, 0] if one else out


# ----------------------------------------------------------------------------- offline


def filter_offline(x: FloatArray, rate_hz: float, cfg: PrefilterConfig, kinds: Sequence[str] | None = None) -> FloatArray:
    """Zero-phase (non-causal) pre-filter of x (n, c) for offline analysis."""
    x2 = np.asarray(x, dtype=float)
    one = x2.ndim == 1
    cols = x2[:, None] if one else x2
    kinds = list(kinds) if kinds is not None else ["accel"] * cols.shape[1]
    if cfg.kind == "none":
        y = cols.copy()
    elif cfg.kind == "wavelet":
        y = wavelet_denoise(cols, cfg.wavelet, cfg.level, cfg.threshold, cfg.threshold_mode)
    elif cfg.kind in ("cheby2", "cheby2+lkf"):
        sos = cheby2_sos(rate_hz, cfg.pass_hz, cfg.stop_hz, cfg.ripple_db, cfg.attenuation_db, cfg.order)
        padlen = min(cols.shape[0] - 1, 3 * (2 * sos.shape[0] + 1))
        y = signal.sosfiltfilt(sos, cols, axis=0, padlen=padlen)
        if cfg.kind == "cheby2+lkf":
            # forward steady-state KF then its RTS smoother = the first-order recursion run
            # forward and backward
            for j, k in enumerate(lkf_gains(cfg, kinds, rate_hz)):
                y[:, j] = signal.filtfilt([k], [1.0, -(1.0 - k)], y[:, j], padlen=min(y.shape[0] - 1, 30))
    else:
        raise ValueError(f"[prefilter] kind: unknown {cfg.kind!r} (known: {', '.join(KINDS)})")
    return y[:, 0] if one else y


# ----------------------------------------------------------------------------- causal / live


class Prefilter:
    """Causal streaming pre-filter for blocks of (n, c) samples; state carries across blocks."""

    def __init__(self, cfg: PrefilterConfig, rate_hz: float, kinds: Sequence[str]) -> None:
        self.cfg = cfg
        self.rate_hz = float(rate_hz)
        self.kinds = list(kinds)
        c = len(self.kinds)
        self._sos: FloatArray | None = None
        self._zi: FloatArray | None = None
        self._gain: FloatArray | None = None
        self._lkf: FloatArray | None = None
        self._win: FloatArray | None = None
        self._filled = 0
        if cfg.kind in ("cheby2", "cheby2+lkf"):
            self._sos = cheby2_sos(rate_hz, cfg.pass_hz, cfg.stop_hz, cfg.ripple_db, cfg.attenuation_db, cfg.order)
        if cfg.kind == "cheby2+lkf":
            self._gain = lkf_gains(cfg, self.kinds, rate_hz)
        if cfg.kind == "wavelet":
            self._win = np.zeros((cfg.wavelet_window, c))
        elif cfg.kind not in KINDS:
            raise ValueError(f"[prefilter] kind: unknown {cfg.kind!r} (known: {', '.join(KINDS)})")

    @property
    def delay_s(self) -> float:
        """Approximate group delay at low frequency (what the live loop lags the sensor by)."""
        d = 0.0
        if self._sos is not None:
            w, gd = signal.group_delay(signal.sos2tf(self._sos), w=[max(self.cfg.pass_hz / 10, 1e-3)], fs=self.rate_hz)
            d += float(gd[0]) / self.rate_hz
        if self._gain is not None:
            k = float(np.min(self._gain))
            d += (1.0 - k) / k / self.rate_hz
        return d

    def process(self, x: FloatArray) -> FloatArray:
        blk = np.atleast_2d(np.asarray(x, dtype=float))
        if blk.shape[1] != len(self.kinds):
            raise ValueError(f"expected {len(self.kinds)} channels, got {blk.shape[1]}")
        kind = self.cfg.kind
        if kind == "none" or blk.shape[0] == 0:
            return blk.copy()
        if kind == "wavelet":
            return self._wavelet(blk)
        assert self._sos is not None
        if self._zi is None:  # start in steady state at the first sample: no start-up transient
            zi0 = signal.sosfilt_zi(self._sos)
            self._zi = zi0[:, :, None] * blk[0][None, None, :]
        y, self._zi = signal.sosfilt(self._sos, blk, axis=0, zi=self._zi)
        if self._gain is not None:
            if self._lkf is None:
                self._lkf = y[0].copy()
            out = np.empty_like(y)
            state = self._lkf
            for j, k in enumerate(self._gain):
                yj, zf = signal.lfilter([k], [1.0, -(1.0 - k)], y[:, j], zi=[(1.0 - k) * state[j]])
                out[:, j] = yj
                state[j] = yj[-1]
            y = out
        return np.asarray(y)

    def _wavelet(self, blk: FloatArray) -> FloatArray:
        assert self._win is not None
        cfg = self.cfg
        out = np.empty_like(blk)
        n_win = self._win.shape[0]
        for i in range(blk.shape[0]):
            self._win[:-1] = self._win[1:]
            self._win[-1] = blk[i]
            self._filled = min(self._filled + 1, n_win)
            if self._filled < 16:
                out[i] = blk[i]
                continue
            seg = self._win[n_win - self._filled :]
            out[i] = wavelet_denoise(seg, cfg.wavelet, cfg.level, cfg.threshold, cfg.threshold_mode)[-1]
        return out


class ImuPrefilter:
    """Live pre-filter of ImuSample streams: ``push(sample) -> filtered sample`` (same t, seq)."""

    def __init__(self, cfg: PrefilterConfig, rate_hz: float) -> None:
        self.cfg = cfg
        self._mag = cfg.magnetometer
        self._f6 = Prefilter(cfg, rate_hz, ["accel"] * 3 + ["gyro"] * 3)
        self._fm: Prefilter | None = Prefilter(cfg, rate_hz, ["mag"] * 3) if self._mag else None

    @property
    def delay_s(self) -> float:
        return self._f6.delay_s

    def push(self, s: ImuSample) -> ImuSample:
        if self.cfg.kind == "none":
            return s
        y = self._f6.process(np.array([[*s.accel_mps2, *s.gyro_radps]]))[0]
        kw: dict[str, Any] = {"accel_mps2": [float(v) for v in y[:3]], "gyro_radps": [float(v) for v in y[3:]]}
        if self._fm is not None and s.mag_ut is not None:
            kw["mag_ut"] = [float(v) for v in self._fm.process(np.array([s.mag_ut]))[0]]
        return replace(s, **kw)
