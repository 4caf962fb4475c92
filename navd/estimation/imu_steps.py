"""IMU samples -> fixed-rate filter steps (pure python floats: this runs for every sample).

:class:`StepIntegrator` integrates the piecewise-linear interpolation of the
vehicle-frame samples (trapezoid: exact for linear signals) into steps on a
grid ``t0 + k dt`` and also cuts at requested times (GNSS epochs), so a fix is
applied at its own epoch.  :class:`ImuHistory` keeps cumulative integrals of
the samples so the output predictor can integrate any interval in O(log n).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from navd.estimation.base import ImuStep

Vec = tuple[float, float, float]


class StepIntegrator:
    def __init__(self, dt: float, max_gap_s: float = 0.25) -> None:
        self.dt = dt
        self.max_gap_s = max_gap_s
        self.t0: float | None = None
        self.k = 1
        self.last: tuple[float, Vec, Vec] | None = None
        self.step_start = 0.0
        self.dv = [0.0, 0.0, 0.0]
        self.dth = [0.0, 0.0, 0.0]
        self.prev_dv: Vec = (0.0, 0.0, 0.0)
        self.prev_dth: Vec = (0.0, 0.0, 0.0)
        self.mag: tuple[float, ...] | None = None
        self.gaps = 0
        self.dropped = 0

    @property
    def t(self) -> float:
        """Time up to which samples were integrated."""
        return self.last[0] if self.last is not None else -math.inf

    def next_grid(self) -> float:
        assert self.t0 is not None
        return self.t0 + self.k * self.dt

    def add(self, t: float, f: Vec, w: Vec, mag: tuple[float, ...] | None, cuts: list[float]) -> list[tuple[ImuStep, bool]]:
        """Add one sample; returns completed steps with a flag ``on_grid``."""
        if mag is not None:
            self.mag = mag
        if self.last is None:
            self.t0 = t
            self.last = (t, f, w)
            self.step_start = t
            return []
        ta, fa, wa = self.last
        if t <= ta:
            self.dropped += 1
            return []
        out: list[tuple[ImuStep, bool]] = []
        span = t - ta
        if span > self.max_gap_s:
            self.gaps += 1
        # boundaries inside (ta, t]
        bounds: list[tuple[float, bool]] = []
        while self.next_grid() <= t + 1e-12:
            bounds.append((self.next_grid(), True))
            self.k += 1
        for c in cuts:
            if ta < c <= t:
                bounds.append((c, False))
        bounds.sort()
        u = ta
        fu, wu = fa, wa
        for b, grid in bounds:
            if b <= self.step_start + 1e-9 or b <= u - 1e-12:
                continue
            r = (b - ta) / span
            fb = (fa[0] + r * (f[0] - fa[0]), fa[1] + r * (f[1] - fa[1]), fa[2] + r * (f[2] - fa[2]))
            wb = (wa[0] + r * (w[0] - wa[0]), wa[1] + r * (w[1] - wa[1]), wa[2] + r * (w[2] - wa[2]))
            self._acc(u, b, fu, fb, wu, wb)
            out.append((self._emit(b), grid))
            u, fu, wu = b, fb, wb
        self._acc(u, t, fu, f, wu, w)
        self.last = (t, f, w)
        return out

    def _acc(self, u: float, v: float, fu: Vec, fv: Vec, wu: Vec, wv: Vec) -> None:
        h = 0.5 * (v - u)
        dv, dth = self.dv, self.dth
        dv[0] += h * (fu[0] + fv[0])
        dv[1] += h * (fu[1] + fv[1])
        dv[2] += h * (fu[2] + fv[2])
        dth[0] += h * (wu[0] + wv[0])
        dth[1] += h * (wu[1] + wv[1])
        dth[2] += h * (wu[2] + wv[2])

    def _emit(self, t_end: float) -> ImuStep:
        dt = t_end - self.step_start
        dv = np.array(self.dv)
        dth = np.array(self.dth)
        step = ImuStep(
            t=t_end, dt=dt, f_mps2=dv / dt, w_radps=dth / dt, dv_mps=dv, dtheta_rad=dth,
            dv_prev_mps=np.array(self.prev_dv), dtheta_prev_rad=np.array(self.prev_dth),
            mag_ut=np.array(self.mag) if self.mag is not None else None,
        )
        self.prev_dv = (self.dv[0], self.dv[1], self.dv[2])
        self.prev_dth = (self.dth[0], self.dth[1], self.dth[2])
        self.dv = [0.0, 0.0, 0.0]
        self.dth = [0.0, 0.0, 0.0]
        self.step_start = t_end
        return step


class ImuHistory:
    """Time-sorted vehicle-frame samples with cumulative integrals of f_x and w_z (trapezoid)."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.fx: list[float] = []
        self.wz: list[float] = []
        self.cf: list[float] = []
        self.cw: list[float] = []

    @property
    def newest(self) -> float:
        return self.t[-1] if self.t else -math.inf

    def push(self, t: float, fx: float, wz: float) -> None:
        if not self.t or t > self.t[-1]:
            if self.t:
                h = 0.5 * (t - self.t[-1])
                self.cf.append(self.cf[-1] + h * (fx + self.fx[-1]))
                self.cw.append(self.cw[-1] + h * (wz + self.wz[-1]))
            else:
                self.cf.append(0.0)
                self.cw.append(0.0)
            self.t.append(t)
            self.fx.append(fx)
            self.wz.append(wz)
            return
        i = bisect.bisect_left(self.t, t)
        if i < len(self.t) and self.t[i] == t:
            return  # duplicate time
        self.t.insert(i, t)
        self.fx.insert(i, fx)
        self.wz.insert(i, wz)
        self.cf.insert(i, 0.0)
        self.cw.insert(i, 0.0)
        for j in range(max(i, 1), len(self.t)):
            h = 0.5 * (self.t[j] - self.t[j - 1])
            self.cf[j] = self.cf[j - 1] + h * (self.fx[j] + self.fx[j - 1])
            self.cw[j] = self.cw[j - 1] + h * (self.wz[j] + self.wz[j - 1])

    def _at(self, c: list[float], t: float) -> float:
        ts = self.t
        if t <= ts[0]:
            return c[0]
        if t >= ts[-1]:
            return c[-1]
        i = bisect.bisect_right(ts, t)
        r = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        return c[i - 1] + r * (c[i] - c[i - 1])

    def integrals(self, ta: float, tb: float) -> tuple[float, float]:
        """(integral of f_x, integral of w_z) over [ta, tb]."""
        if not self.t or tb <= ta:
            return 0.0, 0.0
        return self._at(self.cf, tb) - self._at(self.cf, ta), self._at(self.cw, tb) - self._at(self.cw, ta)

    def trim(self, t_keep: float) -> None:
        """Drop samples older than t_keep (keeps one before it)."""
        i = bisect.bisect_left(self.t, t_keep) - 1
        if i > 256:
            del self.t[:i], self.fx[:i], self.wz[:i], self.cf[:i], self.cw[:i]
