"""A self-contained driver for the INS filters: alignment, standstill, GNSS epochs.

This is what ``ins`` needs around it when it runs without navd's Engine (the
benchmark, the outage study script, the tests): samples in time order in,
solutions out.  Pure (no I/O, no clock).

* IMU samples (body frame, rates) are rotated into the vehicle frame with the
  mounting matrix and turned into increments (trapezoid of consecutive rates);
  every IMU interval is one mechanisation step.
* A GNSS fix is applied at its own epoch: the IMU interval containing it is
  split there.
* Alignment without user input: the filter starts at the first admitted fix;
  at standstill roll/pitch come from gravity (mean specific force over
  ``level_window_s``); when already moving they come from the same mean with
  the kinematic acceleration (GNSS speed change, speed x yaw rate) removed.
  Heading comes from the GNSS course once the car drives faster than
  ``align_speed_mps`` (the filter does that itself).
* Standstill: wheel speed when fresh, else IMU variance + GNSS speed + INS
  speed; then ZVU and zero-rate/heading-hold updates at ``zupt_rate_hz``.
* GNSS admission (``admission_s`` of good fixes), gating in the filter, reset
  to GNSS after ``glitch_reset_s`` of rejected fixes.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from navd.estimation.base import FilterSetup, GnssMeasurement, ImuStep, InitialState, SpeedMeasurement
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.ukf import InsUkfFilter
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.samples import GnssFix, ImuSample, WheelSpeed

_ZERO3 = np.zeros(3)


@dataclass
class Output:
    """Solutions sampled at ``out_rate_hz`` (arrays, NED internally, ENU here)."""

    t: list[float] = field(default_factory=list)
    lat_deg: list[float] = field(default_factory=list)
    lon_deg: list[float] = field(default_factory=list)
    alt_m: list[float] = field(default_factory=list)
    vel_enu: list[tuple[float, float, float]] = field(default_factory=list)
    heading_deg: list[float] = field(default_factory=list)
    pos_std_m: list[float] = field(default_factory=list)
    vel_std_mps: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)


class InsRunner:
    """Feeds one INS filter from time-ordered samples (see module docstring)."""

    def __init__(
        self,
        params: InsParams,
        mounting: np.ndarray | None = None,
        ukf: bool = False,
        out_rate_hz: float = 10.0,
        outages: Sequence[tuple[float, float]] = (),
        uere_m: float = 4.0,
    ) -> None:
        self.p = params
        self.C_vb = np.eye(3) if mounting is None else np.asarray(mounting, dtype=float)
        self._C = tuple(tuple(float(v) for v in row) for row in self.C_vb)
        self._n_imu = 0
        self.ukf = ukf
        self.filter: InsFilter | None = None
        self.outages = list(outages)
        self.uere_m = uere_m
        self.out = Output()
        self._out_dt = 1.0 / out_rate_hz
        self._t_out = -math.inf
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # t, f_v, w_v
        self._dth_prev = _ZERO3
        self._dv_prev = _ZERO3
        self._pending: deque[GnssFix] = deque()
        n_win = max(2, int(round(params.still_window_s * 100)))
        self._win: deque[tuple[float, float, float, float, float, float]] = deque(maxlen=n_win)
        self._short: deque[tuple[float, float, float, float]] = deque(maxlen=20)  # f_v, w_z over 0.2 s
        self._still_f: np.ndarray | None = None
        self._lvl: deque[tuple[float, float, float, float, float, float]] = deque(maxlen=max(2, int(params.level_window_s * 100)))
        self._good_since: float | None = None
        self._admitted = False
        self._last_fix: GnssFix | None = None
        self._prev_fix: GnssFix | None = None
        self._t_accept = -math.inf
        self._t_wheel = -math.inf
        self._wheel_speed = 0.0
        self._t_wheel_used = -math.inf
        self.still = False
        self._t_zupt = -math.inf
        self.origin: LocalFrame | None = None
        self.counters: dict[str, int] = {}
        self.t = -math.inf

    # ---------------------------------------------------------------- input
    def push(self, sample: ImuSample | GnssFix | WheelSpeed) -> None:
        if isinstance(sample, ImuSample):
            self._imu(sample)
        elif isinstance(sample, GnssFix):
            if any(a <= sample.t <= b for a, b in self.outages):
                self._count("gnss.masked")
                return
            self._pending.append(sample)
        elif isinstance(sample, WheelSpeed):
            self._wheel(sample)

    def run(self, samples: Iterable[ImuSample | GnssFix | WheelSpeed]) -> Output:
        for s in samples:
            self.push(s)
        return self.out

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # ---------------------------------------------------------------- IMU
    def _imu(self, s: ImuSample) -> None:
        C = self._C
        a, g = s.accel_mps2, s.gyro_radps
        f_v = np.array((C[0][0] * a[0] + C[0][1] * a[1] + C[0][2] * a[2], C[1][0] * a[0] + C[1][1] * a[1] + C[1][2] * a[2],
                        C[2][0] * a[0] + C[2][1] * a[1] + C[2][2] * a[2]))
        w_v = np.array((C[0][0] * g[0] + C[0][1] * g[1] + C[0][2] * g[2], C[1][0] * g[0] + C[1][1] * g[1] + C[1][2] * g[2],
                        C[2][0] * g[0] + C[2][1] * g[1] + C[2][2] * g[2]))
        self._win.append((f_v[0], f_v[1], f_v[2], w_v[0], w_v[1], w_v[2]))
        self._short.append((f_v[0], f_v[1], f_v[2], w_v[2]))
        self._lvl.append((f_v[0], f_v[1], f_v[2], w_v[0], w_v[1], w_v[2]))
        prev = self._prev
        self._prev = (s.t, f_v, w_v)
        if prev is None:
            self.t = s.t
            return
        t0, f0, w0 = prev
        dt = s.t - t0
        if dt <= 0.0 or dt > 0.5:
            self._count("imu.gap")
            self.t = s.t
            return
        dth = 0.5 * (w0 + w_v) * dt
        dv = 0.5 * (f0 + f_v) * dt
        # GNSS epochs inside (t0, t]: split the interval there
        tc = t0
        while self._pending and self._pending[0].t <= s.t:
            fix = self._pending.popleft()
            if fix.t > tc:
                a_ = (fix.t - tc) / dt
                self._step(fix.t, dth * a_, dv * a_, fix.t - tc)
                tc = fix.t
            self._gnss(fix)
        if s.t > tc:
            a_ = (s.t - tc) / dt
            self._step(s.t, dth * a_, dv * a_, s.t - tc)
        self._n_imu += 1
        if self._n_imu % 5 == 0:  # the standstill decision every 5 samples (window statistics are costly)
            self._update_still(s.t)
        self._output(s.t)

    def _step(self, t: float, dth: np.ndarray, dv: np.ndarray, dt: float) -> None:
        self.t = t
        flt = self.filter
        if flt is None:
            return
        step = ImuStep(t, dt, _ZERO3, _ZERO3, dv, dth, self._dv_prev, self._dth_prev)
        flt.predict(step)
        self._dth_prev, self._dv_prev = dth, dv

    # ------------------------------------------------------------- standstill
    def _window_stats(self) -> tuple[np.ndarray, np.ndarray, int]:
        w = np.asarray(self._win)
        return w.mean(axis=0), w.std(axis=0), len(w)

    def _update_still(self, t: float) -> None:
        p = self.p
        if len(self._win) < self._win.maxlen:  # type: ignore[operator]
            return
        mean, std, n = self._window_stats()
        if t - self._t_wheel < 0.5:
            still = self._wheel_speed < p.still_wheel_mps
        else:
            still = bool(np.max(std[:3]) < p.still_accel_std_mps2 and np.max(std[3:]) < p.still_gyro_std_radps)
            fix = self._last_fix
            if still and fix is not None and t - fix.t < 1.5 and fix.speed_mps is not None:
                still = fix.speed_mps < p.still_max_speed_mps
            flt = self.filter
            if still and flt is not None and flt.heading_known:
                v = flt.kf.x.v
                still = math.hypot(v[0], v[1]) < 2.0 * p.still_max_speed_mps
        flt = self.filter
        if still:
            # leave standstill at once on a yaw rate or a change of specific force (the
            # 0.5 s variance window reacts too late when the car pulls away)
            sh = np.asarray(self._short)
            f_s = sh[:, :3].mean(axis=0)
            bz = flt.kf.x.bg[2] if flt is not None else 0.0
            if abs(float(sh[:, 3].mean()) - bz) > p.still_yaw_rate_radps or self.still and self._still_f is not None and float(np.linalg.norm(f_s - self._still_f)) > p.still_accel_change_mps2:
                still = False
            elif not self.still:
                self._still_f = mean[:3].copy()
        if flt is None:
            self.still = still
            return
        if still != self.still:
            flt.set_stationary(t, still)
            self._count("still.start" if still else "still.end")
        self.still = still
        if still and t - self._t_zupt >= 1.0 / p.zupt_rate_hz - 1e-9:
            self._t_zupt = t
            flt.update_zero_velocity(t, p.zupt_sigma_mps)
            sig = max(float(np.max(std[3:])) / math.sqrt(n) * 2.0, p.zaru_sigma_radps * 0.1)
            flt.update_zero_rate(t, sig)

    # ---------------------------------------------------------------- wheel
    def _wheel(self, w: WheelSpeed) -> None:
        speed = w.speed_mps if w.speed_mps is not None else (float(np.mean(w.wheel_mps)) if w.wheel_mps else None)
        if speed is None:
            return
        self._t_wheel, self._wheel_speed = w.t, abs(float(speed))
        flt = self.filter
        if flt is None or w.t - self._t_wheel_used < 1.0 / self.p.odo_rate_hz - 1e-9:
            return
        self._t_wheel_used = w.t
        flt.update_speed(SpeedMeasurement(w.t, abs(float(speed)), self.p.odo_sigma_mps, self.p.pseudo_gate_sd))

    # ---------------------------------------------------------------- GNSS
    def _fix_ok(self, fix: GnssFix) -> bool:
        if not fix.has_fix or fix.alt_m is None:
            return False
        hs = self._h_std(fix)
        return math.isfinite(hs) and 0.0 < hs <= self.p.max_h_std_m

    def _h_std(self, fix: GnssFix) -> float:
        if fix.h_std_m is not None and fix.h_std_m > 0:
            return float(fix.h_std_m)
        if fix.hdop is not None and fix.hdop > 0:
            return float(fix.hdop) * self.uere_m
        return self.p.gnss_pos_default_sigma_m

    def _measurement(self, fix: GnssFix) -> GnssMeasurement:
        assert self.origin is not None and fix.lat_deg is not None and fix.lon_deg is not None and fix.alt_m is not None
        hs = max(self._h_std(fix), self.p.gnss_pos_sigma_floor_m)
        vs = float(fix.v_std_m) if fix.v_std_m else 1.5 * hs
        vel = None
        if fix.vel_ne_mps is not None:
            vu = float(fix.vel_u_mps) if fix.vel_u_mps is not None else math.nan
            vel = np.array((fix.vel_ne_mps[1], fix.vel_ne_mps[0], vu))
        vstd = float(fix.vel_std_mps) if fix.vel_std_mps else self.p.gnss_vel_default_sigma_mps
        return GnssMeasurement(
            t=fix.t, lat_deg=fix.lat_deg, lon_deg=fix.lon_deg, alt_m=fix.alt_m,
            pos_enu_m=self.origin.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m),
            pos_std_enu_m=np.array((hs, hs, vs)), vel_enu_mps=vel, vel_std_mps=vstd,
            speed_mps=fix.speed_mps, course_rad=None if fix.course_deg is None else math.radians(fix.course_deg),
            gate_sigma=self.p.gate_sd,
        )

    def _gnss(self, fix: GnssFix) -> None:
        self._prev_fix, self._last_fix = self._last_fix, fix
        if not self._fix_ok(fix):
            self._good_since = None
            self._count("gnss.bad")
            return
        if self._good_since is None:
            self._good_since = fix.t
        if not self._admitted:
            if fix.t - self._good_since < self.p.admission_s:
                return
            self._admitted = True
        if self.filter is None:
            self._start(fix)
            return
        meas = self._measurement(fix)
        res = self.filter.update_gnss(meas)
        if any(r.kind == "gnss.pos" and r.accepted for r in res):
            self._t_accept = fix.t
        elif any(r.kind == "gnss.pos" for r in res) and fix.t - self._t_accept > self.p.glitch_reset_s:
            self.filter.reset_to_gnss(meas)
            self._t_accept = fix.t
            self._count("gnss.reset")

    def _start(self, fix: GnssFix) -> None:
        """Initialise the filter at the first admitted fix (see module docstring)."""
        assert fix.lat_deg is not None and fix.lon_deg is not None and fix.alt_m is not None
        self.origin = LocalFrame(fix.lat_deg, fix.lon_deg, fix.alt_m)
        p = self.p
        noise = ImuNoise(p.accel_vrw_mps_sqrts, p.gyro_arw_rad_sqrts, p.accel_bias_sigma_mps2,
                         p.gyro_bias_sigma_radps, p.accel_bias_tau_s, p.gyro_bias_tau_s)
        setup = FilterSetup(rate_hz=100.0, seed=0, noise=noise, origin=self.origin)
        flt: InsFilter = (InsUkfFilter if self.ukf else InsFilter)(setup, params=p)
        lv = np.asarray(self._lvl)
        f = lv[:, :3].mean(axis=0)
        w = lv[:, 3:].mean(axis=0)
        speed = fix.speed_mps or 0.0
        if not self.still and self._prev_fix is not None and self._prev_fix.speed_mps is not None and fix.t > self._prev_fix.t:
            # moving: remove the kinematic acceleration (vehicle frame) before levelling
            a_fwd = (speed - self._prev_fix.speed_mps) / (fix.t - self._prev_fix.t)
            f = f - np.array((a_fwd, speed * w[2], 0.0))
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        heading, hstd = 0.0, math.pi
        vel = np.zeros(3)
        if fix.vel_ne_mps is not None:
            vel = np.array((fix.vel_ne_mps[1], fix.vel_ne_mps[0], fix.vel_u_mps or 0.0))
            if speed >= p.align_speed_mps:
                heading, hstd = math.atan2(vel[0], vel[1]), p.align_heading_sigma_rad
        meas = self._measurement(fix)
        C = np.array(_euler(roll, pitch, heading))
        lever_enu = _ned_to_enu(C @ np.asarray(p.antenna_lever_arm_m))
        init = InitialState(
            t=fix.t, roll_rad=roll, pitch_rad=pitch, heading_rad=heading, heading_std_rad=hstd,
            pos_enu_m=meas.pos_enu_m - lever_enu, pos_std_m=float(meas.pos_std_enu_m[0]),
            vel_enu_mps=vel, vel_std_mps=meas.vel_std_mps + (0.0 if self.still else 0.2),
            gyro_bias_radps=_ZERO3.copy(), accel_bias_mps2=_ZERO3.copy(), static_f_mps2=f,
        )
        flt.initialize(init)
        self.filter = flt
        if self.still:
            flt.set_stationary(fix.t, True)
        self._t_accept = fix.t

    # ---------------------------------------------------------------- output
    def _output(self, t: float) -> None:
        if self.filter is None or t - self._t_out < self._out_dt - 1e-9:
            return
        self._t_out = t
        sol = self.filter.solution()
        o = self.out
        o.t.append(t)
        o.lat_deg.append(float(sol.lat_deg or 0.0))
        o.lon_deg.append(float(sol.lon_deg or 0.0))
        o.alt_m.append(float(sol.alt_m or 0.0))
        o.vel_enu.append((float(sol.vel_enu_mps[0]), float(sol.vel_enu_mps[1]), float(sol.vel_enu_mps[2])))
        o.heading_deg.append(math.degrees(sol.heading_rad))
        o.pos_std_m.append(sol.pos_std_m)
        o.vel_std_mps.append(sol.vel_std_mps)
        o.mode.append("zvu" if self.still else ("navigating" if self.filter.heading_known else "aligning"))

    def diagnostics(self) -> dict[str, Any]:
        d: dict[str, Any] = {"runner": dict(self.counters)}
        if self.filter is not None:
            d.update(self.filter.diagnostics())
        return d


def _euler(roll: float, pitch: float, yaw: float) -> Any:
    from navd.estimation.filters.ins.rotations import euler_to_dcm

    return euler_to_dcm(roll, pitch, yaw)


def _ned_to_enu(v: np.ndarray) -> np.ndarray:
    return np.array((v[1], v[0], -v[2]))
