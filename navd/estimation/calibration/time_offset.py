"""Online IMU-to-GNSS time offset: the IMU clock error found while driving, without a reference.

The offset ``delta`` is what must be added to the IMU times to put them on the GNSS
(position) time base.  Two parts, both from the data the engine already has:

1. ``delta_v``, IMU against the receiver's *velocity*: the course change between two
   consecutive fixes (from their velocities) equals the heading change the gyro measured
   over the same interval, on the IMU timeline shifted by ``delta_v``.  For every candidate
   offset on a grid (``[-range_s, +range_s]``, 5 ms) the weighted squared residual is
   accumulated (a constant gyro bias is a nuisance parameter, eliminated in closed form);
   the minimum, refined by a parabola, is the estimate.  The yaw rate is the gyro along the
   low-passed specific-force direction (the local vertical), so no mounting is needed.
2. ``lag``, the receiver velocity behind its own positions (u-blox NAV-PVT velocities lag
   by ~0.1 s): in windows of ``window`` consecutive fixes the positions minus the
   integrated velocities are regressed on the velocity change (``p - int v = lag (v - v0)``
   plus a quadratic drift per window that absorbs the slowly wandering receiver error).

``delta = delta_v - lag``.  Only turning and accelerating carry information; the std
comes from the curvature of the cost and the residual scatter, and the estimate counts as
``ready`` once that std is small and the minimum is inside the range.  Exponential
forgetting (``forget_s``) makes the sums a sliding window.  Pure and deterministic:
python floats and numpy on the fused sample stream, no clock, no randomness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Vec = tuple[float, float, float]

EARTH_RADIUS_M = 6371000.0
GRID_STEP_S = 0.005
F_LOWPASS_TAU_S = 2.0  # low-pass of the specific force: the local vertical for the yaw rate
HIST_MARGIN_S = 1.5  # IMU heading history kept beyond the offset range
MAX_EPOCH_GAP_S = 1.6  # two fixes further apart than this are not paired
MAX_COURSE_STEP_RAD = 1.0  # a course change beyond this between fixes is not used (reversal, glitch)
COURSE_MODEL_STD_RAD = 0.004  # unmodelled course noise (sideslip, lever arm, vibration) per fix
MIN_PAIRS = 40  # fix pairs (with forgetting) before an estimate counts
FIT_HALF_S = 0.05  # half width of the parabola fit around the minimum of the cost
LAG_MAX_S = 0.5  # the receiver velocity lag is kept in [0, this] (as the filter's lag state)
# The lag's std is the residual scatter of its windows: from a few windows of one manoeuvre it is no std
# at all (Kingston: 7 ms from the 3 windows of the first drive-off, 0.22 s from 5 windows, 0.3-0.4 s
# later, with 1 Hz urban fixes).  Below this many windows the lag, and so the offset, is not ready.
MIN_LAG_WINDOWS = 10  # ~2 min of moving fixes at 1 Hz (20-fix windows, half overlap)


@dataclass(frozen=True)
class TimeOffsetEstimate:
    """The current estimate (s); ``ready`` when it may be applied."""

    offset_s: float  # IMU time offset to the GNSS positions (delta_v - lag)
    std_s: float
    offset_vel_s: float  # IMU against the receiver velocity (delta_v)
    offset_vel_std_s: float
    vel_lag_s: float  # receiver velocity behind its positions
    vel_lag_std_s: float
    pairs: float  # fix pairs used (effective, with forgetting)
    ready: bool


class TimeOffsetEstimator:
    """Feed it the fused IMU stream (``push_imu``) and the GNSS fixes (``push_gnss``) in time order."""

    def __init__(self, range_s: float = 0.6, center_s: float = 0.0, min_speed_mps: float = 3.0,
                 forget_s: float = 900.0, ready_std_s: float = 0.06, window: int = 20) -> None:
        self.range_s = float(range_s)
        self.center_s = float(center_s)
        n = int(round(self.range_s / GRID_STEP_S))
        self.grid = self.center_s + np.arange(-n, n + 1) * GRID_STEP_S  # candidate offsets, s
        self.min_speed = float(min_speed_mps)
        self.forget_s = float(forget_s)
        self.ready_std = float(ready_std_s)
        self.window = int(window)
        # IMU heading history (raw IMU time, integrated yaw rate about the local vertical)
        self._ht: list[float] = []
        self._hpsi: list[float] = []
        self._psi = 0.0
        self._last: tuple[float, float] | None = None  # (t, yaw rate)
        self._f: list[float] | None = None
        # fixes waiting for the IMU to pass t + range
        self._queue: list[tuple[float, float, float, float, float, float]] = []  # t, lat, lon, vn, ve, std
        self._prev: tuple[float, float, float, float, float, float] | None = None
        # sums over fix pairs (per candidate): weight, weighted residual, weighted squared residual
        m = len(self.grid)
        self._s0 = np.zeros(m)
        self._s1 = np.zeros(m)
        self._s2 = np.zeros(m)
        self._n = 0.0
        self._t_sums = -math.inf
        # lag regression: sum z^2, sum z x, sum x^2, dof (with forgetting)
        self._win: list[tuple[float, float, float, float, float]] = []  # t, lat, lon, vn, ve
        self._la = 0.0
        self._lb = 0.0
        self._lc = 0.0
        self._ldof = 0.0
        self._t_lag = -math.inf
        self.used_pairs = 0
        self.used_windows = 0
        self._est: TimeOffsetEstimate | None = None

    # ------------------------------------------------------------------ inputs
    def push_imu(self, t: float, f: Vec, w: Vec) -> None:
        """One IMU sample (vehicle or body frame: only the direction of f matters), raw IMU time."""
        fl = self._f
        last = self._last
        if fl is None or last is None:
            fl = self._f = [f[0], f[1], f[2]]
            dt = 0.0
        else:
            dt = t - last[0]
            if dt <= 0.0:
                return
            k = dt / F_LOWPASS_TAU_S if dt < F_LOWPASS_TAU_S else 1.0
            fl[0] += k * (f[0] - fl[0])
            fl[1] += k * (f[1] - fl[1])
            fl[2] += k * (f[2] - fl[2])
        l0, l1, l2 = fl
        nf = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if nf < 1.0:  # free fall or garbage: no vertical
            return
        rate = -(w[0] * l0 + w[1] * l1 + w[2] * l2) / nf  # about the local down axis
        if last is not None and dt > 0.0:
            self._psi += 0.5 * (rate + last[1]) * dt
        self._last = (t, rate)
        ht = self._ht
        ht.append(t)
        self._hpsi.append(self._psi)
        if len(ht) > 64:
            lim = t - 2.0 * self.range_s - HIST_MARGIN_S - MAX_EPOCH_GAP_S
            if ht[0] < lim:
                cut = 1
                while ht[cut] < lim:
                    cut += 1
                del ht[:cut]
                del self._hpsi[:cut]
        q = self._queue
        if q and q[0][0] - self.center_s + self.range_s + 0.05 <= t:
            while q and q[0][0] - self.center_s + self.range_s + 0.05 <= t:
                self._process(q.pop(0))

    def push_gnss(self, t: float, lat_deg: float, lon_deg: float, vel_ne_mps: tuple[float, float] | None,
                  vel_std_mps: float) -> None:
        """A fix (GNSS time); without velocity it only breaks the pairing."""
        if vel_ne_mps is None or not all(math.isfinite(v) for v in vel_ne_mps) or \
                not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            self._queue.append((t, math.nan, math.nan, math.nan, math.nan, math.nan))
            return
        self._queue.append((t, lat_deg, lon_deg, float(vel_ne_mps[0]), float(vel_ne_mps[1]),
                            max(float(vel_std_mps), 0.02)))

    # ------------------------------------------------------------------ processing
    def _process(self, fx: tuple[float, float, float, float, float, float]) -> None:
        prev, self._prev = self._prev, fx
        t, lat, lon, vn, ve, sv = fx
        self._lag_window(fx)
        if prev is None or not math.isfinite(vn) or not math.isfinite(prev[3]):
            return
        t0 = prev[0]
        if not 0.05 < t - t0 <= MAX_EPOCH_GAP_S:
            return
        s1, s0 = math.hypot(vn, ve), math.hypot(prev[3], prev[4])
        if min(s0, s1) < self.min_speed:
            return
        dc = math.atan2(ve, vn) - math.atan2(prev[4], prev[3])
        dc = (dc + math.pi) % (2.0 * math.pi) - math.pi
        if abs(dc) > MAX_COURSE_STEP_RAD:
            return
        ht = self._ht
        c, rs = self.center_s, self.range_s
        if not ht or ht[0] > t0 - c - rs or ht[-1] < t - c + rs:
            return  # IMU history does not cover every candidate (start, gap)
        hta = np.asarray(ht)
        hpa = np.asarray(self._hpsi)
        g = self.grid
        # IMU sample for GNSS time t is at raw time t - delta
        dpsi = np.interp(t - g, hta, hpa) - np.interp(t0 - g, hta, hpa)
        r = dc - dpsi
        var = (sv / s1) ** 2 + (prev[5] / s0) ** 2 + 2.0 * COURSE_MODEL_STD_RAD**2
        w = 1.0 / var
        lam = math.exp(-(t - self._t_sums) / self.forget_s) if math.isfinite(self._t_sums) else 1.0
        self._t_sums = t
        self._s0 = lam * self._s0 + w
        self._s1 = lam * self._s1 + w * r
        self._s2 = lam * self._s2 + w * r * r
        self._n = lam * self._n + 1.0
        self.used_pairs += 1
        self._est = None

    def _lag_window(self, fx: tuple[float, float, float, float, float, float]) -> None:
        """Collect consecutive moving fixes; every half window, regress p - int v on v - v0."""
        t, lat, lon, vn, ve, _ = fx
        win = self._win
        if not math.isfinite(vn) or math.hypot(vn, ve) < 1.0 or (win and t - win[-1][0] > MAX_EPOCH_GAP_S):
            win.clear()
            if not math.isfinite(vn) or math.hypot(vn, ve) < 1.0:
                return
        win.append((t, lat, lon, vn, ve))
        W = self.window
        if len(win) < W:
            return
        a = np.asarray(win[-W:], dtype=float)
        del win[: len(win) - W // 2]  # next window overlaps by half
        tt = a[:, 0] - a[0, 0]
        lat0 = math.radians(a[0, 1])
        pn = np.radians(a[:, 1] - a[0, 1]) * EARTH_RADIUS_M
        pe = np.radians(a[:, 2] - a[0, 2]) * EARTH_RADIUS_M * math.cos(lat0)
        dt = np.diff(tt)
        M = np.stack([np.ones(W), tt, tt * tt], 1)
        Q = np.eye(W) - M @ np.linalg.pinv(M)
        lam = math.exp(-(t - self._t_lag) / self.forget_s) if math.isfinite(self._t_lag) else 1.0
        self._t_lag = t
        za = zb = zc = 0.0
        for p, v in ((pn, a[:, 3]), (pe, a[:, 4])):
            integ = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))
            x = Q @ (p - integ)
            z = Q @ (v - v[0])
            za += float(z @ z)
            zb += float(z @ x)
            zc += float(x @ x)
        # overlapping windows share half their fixes: count each one's information half
        self._la = lam * self._la + 0.5 * za
        self._lb = lam * self._lb + 0.5 * zb
        self._lc = lam * self._lc + 0.5 * zc
        self._ldof = lam * self._ldof + 0.5 * 2.0 * (W - 4)
        self.used_windows += 1
        self._est = None

    # ------------------------------------------------------------------ output
    def estimate(self) -> TimeOffsetEstimate | None:
        """The current estimate, or None before any usable data."""
        if self._est is not None:
            return self._est
        if self._n < 3.0:
            return None
        s0 = np.maximum(self._s0, 1e-300)
        J = self._s2 - self._s1 * self._s1 / s0  # bias eliminated
        i = int(np.argmin(J))
        g = self.grid
        h = GRID_STEP_S
        inside = 0 < i < len(g) - 1
        dv = float(g[i])
        std_v = math.inf
        if inside:
            # least-squares parabola over +-FIT_HALF_S around the grid minimum (a 3-point curvature
            # jumps with the noise of a flat minimum)
            k = int(round(FIT_HALF_S / h))
            lo, hi = max(i - k, 0), min(i + k + 1, len(g))
            x = g[lo:hi] - g[i]
            c2, c1, _ = np.polyfit(x, J[lo:hi], 2)
            curv = 2.0 * float(c2)
            if curv > 0.0:
                dv = float(g[i]) + min(max(-float(c1) / curv, -k * h), k * h)
                dof = max(self._n - 2.0, 1.0)
                chi2 = max(float(J[i]) / dof, 1.0)  # residual scatter beyond the assumed noise inflates the std
                std_v = math.sqrt(2.0 * chi2 / curv)
        lag, std_l = 0.0, math.inf
        if self._la > 0.0:
            lag = self._lb / self._la
            if self._ldof > 2.0 and self.used_windows >= MIN_LAG_WINDOWS:
                s2 = max(self._lc - self._lb * self._lb / self._la, 0.0) / self._ldof
                std_l = math.sqrt(s2 / self._la)
            lag = min(max(lag, 0.0), LAG_MAX_S)
        std = math.hypot(std_v, std_l)
        ready = (inside and self._n >= MIN_PAIRS and std <= self.ready_std
                 and abs(dv - lag - self.center_s) <= self.range_s)
        self._est = TimeOffsetEstimate(dv - lag, std, dv, std_v, lag, std_l, self._n, ready)
        return self._est

    def diagnostics(self) -> dict[str, float | bool | None]:
        e = self.estimate()
        if e is None:
            return {"ready": False, "pairs": self._n, "offset_s": None}
        return {"ready": e.ready, "offset_s": e.offset_s, "std_s": _finite(e.std_s), "offset_vel_s": e.offset_vel_s,
                "offset_vel_std_s": _finite(e.offset_vel_std_s), "vel_lag_s": e.vel_lag_s,
                "vel_lag_std_s": _finite(e.vel_lag_std_s), "pairs": e.pairs, "windows": self.used_windows}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None
