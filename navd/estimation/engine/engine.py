"""The engine: a fixed-rate, delayed-horizon driver around the pure estimation library.

    eng = Engine(config, filter_name=None)   # None: config.engine.filter
    eng.push(sample)                         # ImuSample | GnssFix | WheelSpeed, any arrival order
    out = eng.advance_to(t_s)                # -> [NavState | Event]; fuses inputs older than t_s - horizon
    out = eng.finish()                       # flush everything (offline end of data)
    eng.diagnostics()                        # mode, test ratios, counters

Inputs are fused in sensor-time order on the delayed horizon ``t_s - [engine]
horizon_s``: IMU samples (rotated body -> vehicle FRD by ``[imu]
mounting_rpy_deg``) are integrated into steps on the ``[engine] rate_hz`` grid;
a GNSS fix or wheel speed is applied at its own epoch (the IMU interval is split
there).  After each grid step a NavState is emitted whose ``t_fused`` is the
horizon time and whose ``t`` is the newest IMU time available (at most the
horizon ahead): an output predictor carries the fused state forward through the
buffered IMU samples (PX4's scheme), so a state's age is processing latency.

Deterministic: no clock, no randomness except the filters' seeded generators;
the same pushes and advance_to calls in the same order give bit-identical outputs.
Samples older than what has already been fused are counted (``late_dropped``)
and dropped, never silently.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from typing import Any

import numpy as np

from navd.config import filter_params
from navd.estimation.alignment import (
    AttitudeKF,
    WindowStats,
    level_from_gravity,
    mag_heading,
    mounting_matrix,
)
from navd.estimation.base import (
    FilterSetup,
    GnssMeasurement,
    ImuStep,
    InitialState,
    NavFilter,
    NavSolution,
    SpeedMeasurement,
    UpdateResult,
    create_filter,
)
from navd.estimation.geo import LocalFrame, wrap_pi
from navd.estimation.imu_steps import ImuHistory, StepIntegrator
from navd.estimation.measurements import GnssAdmission, check_fix, to_measurement
from navd.estimation.noise import ImuNoise
from navd.estimation.zvu import StandstillDetector
from navd.model.constants import RAD_TO_DEG, STANDARD_GRAVITY_MPS2
from navd.model.samples import Event, GnssFix, ImuSample, NavBiases, NavState, NavStd, WheelSpeed

__all__ = ["Engine"]

_PRIO_IMU, _PRIO_GNSS, _PRIO_WHEEL = 0, 1, 2


class Engine:
    def __init__(self, config: Any, filter_name: str | None = None) -> None:
        self.cfg = config
        self.filter_name = filter_name or config.engine.filter
        self.rate_hz = float(config.engine.rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.horizon = float(config.engine.horizon_s)
        self.noise = ImuNoise.from_config(config.noise)
        self.C_vb = mounting_matrix(config.imu.mounting_rpy_deg)
        self._C = tuple(tuple(float(v) for v in row) for row in self.C_vb)
        self.lever = np.array(config.gnss.antenna_lever_arm_m, float)
        al, zc, fu = config.alignment, config.zvu, config.fusion
        self.al, self.zc, self.fu = al, zc, fu
        # check the filter name now (clear error instead of a failure at first fix)
        self._setup_probe = FilterSetup(self.rate_hz, int(config.engine.seed), self.noise, LocalFrame(),
                                        filter_params(config, self.filter_name),
                                        self.lever)
        create_filter(self.filter_name, self._setup_probe)

        self._heap: list[tuple[float, int, int, Any]] = []
        self._seq = 0
        self._pending: list[tuple[float, int, int, Any]] = []
        self.hist = ImuHistory()
        self.integ = StepIntegrator(self.dt)
        self.t_fused = -math.inf  # newest time fused (integrator time)
        self.t_first_imu: float | None = None

        n_static = max(2, int(round(al.static_window_s * self.rate_hz)))
        self.static = WindowStats(n_static)
        self.leveled = False
        self.warm_done = not al.warmup_detect
        self._wframe = [0.0, 0.0, 0.0, 0.0]  # sum f_x, f_y, f_z, n of the current static frame
        self._wprev: list[float] | None = None
        self.roll = 0.0
        self.pitch = 0.0
        self.gyro_bias = np.zeros(3)
        self._gbz = 0.0
        self.static_f = np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2])
        self.att = AttitudeKF(self.noise.gyro_density, al.attitude_r_mps2, al.attitude_q_reduction,
                              al.attitude_gain_rule_mps)
        self.zvu = StandstillDetector(self.rate_hz, zc.window_s, zc.accel_std_max_mps2,
                                      math.radians(zc.gyro_std_max_degps), zc.gnss_speed_max_mps,
                                      zc.wheel_speed_max_mps)
        self.stationary = False
        self._gacc = [0.0] * 5  # sum f_x dt, f_y dt, f_z dt, w_z dt, dt since the last GNSS epoch
        self._gprev: GnssMeasurement | None = None
        self.n_vel_rejected = 0
        self._att_acc = [0.0] * 7
        self._att_n = 0
        self._att_every = max(1, int(round(self.rate_hz / 10.0)))
        self.t_last_zvu = -math.inf
        self.admission = GnssAdmission(fu.gnss_admit_s)
        self.origin: LocalFrame | None = None
        self.last_meas: GnssMeasurement | None = None
        self.heading: tuple[float, float] | None = None  # (rad, std) before the filter starts
        self.filter: NavFilter | None = None
        self._set_att: Any = None
        self.mode = "warming"
        self.t_last_gnss_ok = -math.inf
        self.t_reject_start: float | None = None
        self.glitch_prev: GnssMeasurement | None = None
        self.gnss_lost = False
        self.t_last_wheel = -math.inf
        self.speed_hist: deque[tuple[float, float]] = deque()
        self.speed = 0.0
        self.yaw_rate = 0.0
        self.last_step: ImuStep | None = None
        self.last_sol: NavSolution | None = None
        self.distance = 0.0
        self.counters: dict[str, int] = {
            "imu": 0, "gnss": 0, "wheel": 0, "steps": 0, "states": 0, "late_dropped": 0, "bad_sample": 0,
            "gnss_bad": 0, "gnss_accepted": 0, "gnss_rejected": 0, "gnss_skipped_zvu": 0, "wheel_accepted": 0,
            "wheel_rejected": 0, "zvu_updates": 0, "resets": 0, "imu_gaps": 0,
        }
        self.bad_reasons: dict[str, int] = {}
        self.ratios: dict[str, float] = {}
        self.nis: dict[str, float] = {}
        self._reject_event_t: dict[str, float] = {}
        self._out: list[NavState | Event] = []
        self._bias_key: tuple[list[float], list[float]] | None = None
        self._bias_body: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
        # set to a list to record every (t, UpdateResult) (tests, consistency studies)
        self.update_log: list[tuple[float, UpdateResult]] | None = None

    # ------------------------------------------------------------------ inputs
    def push(self, sample: ImuSample | GnssFix | WheelSpeed) -> None:
        """Queue a sample (any order).  Samples older than the fused time are counted and dropped."""
        t = float(sample.t)
        if not math.isfinite(t):
            self.counters["bad_sample"] += 1
            return
        if isinstance(sample, ImuSample):
            prio = _PRIO_IMU
            a, g = sample.accel_mps2, sample.gyro_radps
            if len(a) != 3 or len(g) != 3 or not math.isfinite(a[0] + a[1] + a[2] + g[0] + g[1] + g[2]):
                self.counters["bad_sample"] += 1
                return
            self.counters["imu"] += 1
            (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = self._C
            a0, a1, a2 = a
            g0, g1, g2 = g
            f = (c00 * a0 + c01 * a1 + c02 * a2, c10 * a0 + c11 * a1 + c12 * a2, c20 * a0 + c21 * a1 + c22 * a2)
            w = (c00 * g0 + c01 * g1 + c02 * g2, c10 * g0 + c11 * g1 + c12 * g2, c20 * g0 + c21 * g1 + c22 * g2)
            mag = None
            m = sample.mag_ut
            if m is not None and all(math.isfinite(v) for v in m):
                C = self._C
                mag = tuple(C[i][0] * m[0] + C[i][1] * m[1] + C[i][2] * m[2] for i in range(3))
            if t <= self.t_fused:
                self.counters["late_dropped"] += 1
                return
            self.hist.push(t, f[0], w[2])
            item: Any = (f, w, mag)
        elif isinstance(sample, GnssFix):
            prio = _PRIO_GNSS
            self.counters["gnss"] += 1
            item = sample
            if t < self.t_fused - 1.0:
                self.counters["late_dropped"] += 1
                return
        elif isinstance(sample, WheelSpeed):
            prio = _PRIO_WHEEL
            self.counters["wheel"] += 1
            item = sample
            if t < self.t_fused - 1.0:
                self.counters["late_dropped"] += 1
                return
        else:
            self.counters["bad_sample"] += 1
            return
        self._seq += 1
        heapq.heappush(self._heap, (t, prio, self._seq, item))

    def advance_to(self, t_s: float) -> list[NavState | Event]:
        """Fuse every queued input with t <= t_s - horizon; returns the new states and events."""
        return self._run(t_s - self.horizon)

    def finish(self) -> list[NavState | Event]:
        """Fuse everything queued (end of data); measurements after the last IMU sample are dropped."""
        out = self._run(math.inf)
        n = len(self._pending)
        if n:
            self.counters["late_dropped"] += n
            self._pending.clear()
        return out

    def _run(self, t_cut: float) -> list[NavState | Event]:
        self._out = []
        heap = self._heap
        while heap and heap[0][0] <= t_cut:
            t, prio, seq, item = heapq.heappop(heap)
            if prio == _PRIO_IMU:
                self._imu(t, item)
            else:
                self._pending.append((t, prio, seq, item))
        if math.isfinite(self.t_fused):
            self.hist.trim(self.t_fused - 2.0)
        out, self._out = self._out, []
        return out

    # ------------------------------------------------------------------ processing
    def _imu(self, t: float, item: tuple[Any, Any, Any]) -> None:
        f, w, mag = item
        if self.t_first_imu is None:
            self.t_first_imu = t
        pending = self._pending
        cuts = [p[0] for p in pending if p[0] <= t] if pending else []
        integ = self.integ
        steps = integ.add_steps(t, f, w, mag, cuts)
        self.counters["imu_gaps"] = integ.gaps
        self.t_fused = integ.t
        if not steps:
            if pending and pending[0][0] <= t:
                self._apply_measurements(t)  # (only for the very first sample)
            return
        for step, on_grid, ft, wt in steps:
            self._step(step, ft, wt)
            if self._pending:
                self._apply_measurements(step.t)
            if on_grid:
                self._emit_state(step)

    def _step(self, step: ImuStep, ft: tuple[float, float, float], wt: tuple[float, float, float]) -> None:
        """One filter step; ``ft``/``wt`` are the step's mean f and w as python floats."""
        self.counters["steps"] += 1
        self.last_step = step
        self.zvu.push_imu(ft, wt)
        self.yaw_rate = wt[2] - self._gbz
        # static coarse alignment (and re-levelling at every new standstill before navigation)
        if not self.leveled:
            self.static.push(ft + wt)
            self._try_level(step.t)
        stat = self.zvu.stationary(step.t) if self.zc.enabled else False
        if not self.warm_done:
            self._warmup(step.t, ft, stat or not self.zc.enabled)
        if stat != self.stationary and self.filter is not None:
            self._event(step.t, "zvu.start" if stat else "zvu.end", "standstill detected" if stat else "moving")
        self.stationary = stat
        dt = step.dt
        ga = self._gacc
        ga[0] += ft[0] * dt
        ga[1] += ft[1] * dt
        ga[2] += ft[2] * dt
        ga[3] += wt[2] * dt
        ga[4] += dt
        if self.leveled:
            # the attitude KF runs at ~10 Hz on the accumulated increments (a car's attitude is slow)
            acc = self._att_acc
            acc[0] += ft[0] * dt
            acc[1] += ft[1] * dt
            acc[2] += ft[2] * dt
            acc[3] += wt[0] * dt
            acc[4] += wt[1] * dt
            acc[5] += wt[2] * dt
            acc[6] += dt
            self._att_n += 1
            if self._att_n >= self._att_every:
                T = acc[6]
                self.att.predict((acc[3] / T, acc[4] / T, acc[5] / T), T, stat)
                ch = self._speed_change_1s(step.t)
                self.att.update((acc[0] / T, acc[1] / T, acc[2] / T), self.speed, self.yaw_rate, ch, stat)
                self.roll, self.pitch = self.att.roll_pitch()
                self._att_acc = [0.0] * 7
                self._att_n = 0
        flt = self.filter
        if flt is None:
            return
        flt.set_stationary(step.t, stat)
        flt.predict(step)
        if self._set_att is not None:
            self._set_att(self.roll, self.pitch)
        if stat and step.t - self.t_last_zvu >= self.zc.update_period_s:
            self.t_last_zvu = step.t
            self.counters["zvu_updates"] += 1
            self._note(flt.update_zero_velocity(step.t, self.zc.velocity_std_mps), step.t)
            self._note(flt.update_zero_rate(step.t, math.radians(self.zc.rate_std_degps)), step.t)
        self._filter_events(step.t)
        sol = flt.solution()
        pe, ve = sol.pos_enu_m.tolist(), sol.vel_enu_mps.tolist()
        if not math.isfinite(pe[0] + pe[1] + ve[0] + ve[1] + sol.heading_rad):
            self._hard_reset(step.t, "non-finite solution")
            return
        self.last_sol = sol
        self.speed = math.hypot(ve[0], ve[1])
        self.speed_hist.append((step.t, self.speed))
        while self.speed_hist and self.speed_hist[0][0] < step.t - 1.0 - 1e-9:
            self.speed_hist.popleft()
        self._update_mode(step.t)

    def _warmup(self, t: float, f: tuple[float, ...], static: bool) -> None:
        """Frame statistics of the static signal: warm-up ends when the mean specific force of
        consecutive frames stops drifting (the MotionNode needs 10-20 minutes)."""
        w = self._wframe
        if not static:  # frames must be static: start over
            self._wframe, self._wprev = [0.0, 0.0, 0.0, 0.0], None
            return
        w[0] += f[0]
        w[1] += f[1]
        w[2] += f[2]
        w[3] += 1.0
        if w[3] * self.dt < self.al.warmup_frame_s:
            return
        mean = [w[0] / w[3], w[1] / w[3], w[2] / w[3]]
        self._wframe = [0.0, 0.0, 0.0, 0.0]
        prev, self._wprev = self._wprev, mean
        if prev is None:
            return
        drift = max(abs(a - b) for a, b in zip(mean, prev, strict=True))
        if drift < self.al.warmup_drift_max_mps2:
            self.warm_done = True
            self._event(t, "warmup.done", f"accelerometer frame means settled (drift {drift * 1000:.2f} mm/s^2 "
                        f"per {self.al.warmup_frame_s:.0f} s frame)", {"drift_mps2": drift})

    def _speed_change_1s(self, t: float) -> float | None:
        if self.stationary:
            return 0.0
        if not self.speed_hist or t - self.speed_hist[0][0] < 0.5:
            return None
        return self.speed_hist[-1][1] - self.speed_hist[0][1]

    def _try_level(self, t: float) -> None:
        if not self.static.full:
            return
        std = self.static.std()
        quiet = bool(np.all(std[:3] < self.al.static_accel_std_max_mps2)) and bool(
            np.all(std[3:] < math.radians(self.al.static_gyro_std_max_degps)))
        started_long_ago = self.t_first_imu is not None and t - self.t_first_imu > 10.0 * self.al.static_window_s
        if not quiet and not started_long_ago:
            return
        m = self.static.mean()
        self.static_f = m[:3]
        self.roll, self.pitch = level_from_gravity(m[:3])
        self.gyro_bias = m[3:] if quiet else np.zeros(3)
        self._gbz = float(self.gyro_bias[2])
        self.att.init(self.roll, self.pitch, self.gyro_bias, math.radians(1.0 if quiet else 5.0))
        self.leveled = True
        self._event(t, "alignment.level",
                    f"roll {self.roll * RAD_TO_DEG:.2f} deg, pitch {self.pitch * RAD_TO_DEG:.2f} deg"
                    + ("" if quiet else " (no standstill found: levelled while moving)"),
                    {"roll_deg": self.roll * RAD_TO_DEG, "pitch_deg": self.pitch * RAD_TO_DEG, "static": quiet})

    # ------------------------------------------------------------------ measurements
    def _apply_measurements(self, t_end: float) -> None:
        keep = []
        for p in self._pending:
            if p[0] < t_end - 1.0:  # stale (IMU gap): applying it a second late would corrupt the state
                self.counters["late_dropped"] += 1
            elif p[0] <= t_end + 1e-9:
                if p[1] == _PRIO_GNSS:
                    self._gnss(p[3])
                else:
                    self._wheel(p[3])
            else:
                keep.append(p)
        self._pending = keep

    def _bad(self, reason: str) -> None:
        self.counters["gnss_bad"] += 1
        self.bad_reasons[reason] = self.bad_reasons.get(reason, 0) + 1

    def _gnss(self, fix: GnssFix) -> None:
        chk = check_fix(fix, self.fu.gnss_min_sats, self.fu.gnss_max_hdop)
        admitted = self.admission.push(float(fix.t), chk.ok)
        if not chk.ok:
            self._bad(chk.reason)
            return
        if self.origin is None:
            alt = fix.alt_m if fix.alt_m is not None and math.isfinite(fix.alt_m) else 0.0
            self.origin = LocalFrame(float(fix.lat_deg), float(fix.lon_deg), float(alt))  # type: ignore[arg-type]
        meas = to_measurement(fix, self.origin, self.fu, self.fu.gnss_gate_sigma)
        if meas.speed_mps is not None:
            self.zvu.push_gnss_speed(meas.t, meas.speed_mps)
        self._gnss_attitude(meas)
        if self.filter is None:
            self.last_meas = meas
            if meas.speed_mps is not None:
                self.speed = meas.speed_mps
                self.speed_hist.append((meas.t, meas.speed_mps))
                while self.speed_hist and self.speed_hist[0][0] < meas.t - 1.0 - 1e-9:
                    self.speed_hist.popleft()
            if admitted:
                self._try_start(meas)
            return
        if self.stationary:
            # at standstill ZVU holds the state: position drift stays 0 (fix used only as freshness)
            self.counters["gnss_skipped_zvu"] += 1
            self.t_last_gnss_ok = meas.t
            self._set_regained(meas.t)
            return
        results = self.filter.update_gnss(meas)
        rejected = False
        pos_rejected = False
        for r in results:
            self._note(r, meas.t)
            if not r.accepted and r.kind.startswith("gnss.") and r.kind != "gnss.distance":
                rejected = True
                if r.kind == "gnss.pos":
                    pos_rejected = True
        self._filter_events(meas.t)
        vel_rej = any((not r.accepted) and r.kind in ("gnss.vel", "gnss.speed") for r in results)
        self.n_vel_rejected = self.n_vel_rejected + 1 if vel_rej else 0
        if self.n_vel_rejected >= self.fu.reset_after_rejected_fixes:
            self.filter.reset_to_gnss(meas)
            self.counters["resets"] += 1
            self._filter_events(meas.t)
            self._event(meas.t, "filter.reset",
                        f"reset to GNSS: velocity rejected at {self.n_vel_rejected} consecutive fixes")
            self.n_vel_rejected = 0
            self.t_reject_start = None
            self.t_last_gnss_ok = meas.t
            self._set_regained(meas.t)
            return
        if not rejected:
            self.counters["gnss_accepted"] += 1
            self.t_last_gnss_ok = meas.t
            self.t_reject_start = None
            self.glitch_prev = None
            self._set_regained(meas.t)
            return
        self.counters["gnss_rejected"] += 1
        if not pos_rejected:
            self.t_last_gnss_ok = meas.t  # position agreed; only a velocity/course part was rejected
            self._set_regained(meas.t)
            return
        if self.t_reject_start is None:
            self.t_reject_start = meas.t
        sol = self.filter.solution()
        dist = float(np.hypot(*(meas.pos_enu_m[:2] - sol.pos_enu_m[:2])))
        glitch = self.fu.glitch_radius_m > 0 and dist > self.fu.glitch_radius_m
        reason = ""
        if meas.t - self.t_reject_start >= self.fu.reset_after_rejected_s:
            reason = f"GNSS rejected for {meas.t - self.t_reject_start:.1f} s"
        elif glitch and self.glitch_prev is not None and float(
                np.hypot(*(meas.pos_enu_m[:2] - self.glitch_prev.pos_enu_m[:2]))) < max(
                self.fu.glitch_radius_m, 3.0 * (meas.t - self.glitch_prev.t) * (self.speed + 5.0)):
            reason = f"jump of {dist:.1f} m beyond the glitch radius, confirmed by two fixes"
        self.glitch_prev = meas if glitch else None
        if reason:
            self.filter.reset_to_gnss(meas)
            self.counters["resets"] += 1
            self._filter_events(meas.t)
            self._event(meas.t, "filter.reset", "reset to GNSS: " + reason, {"distance_m": dist})
            self.t_reject_start = None
            self.glitch_prev = None
            self.t_last_gnss_ok = meas.t
            self._set_regained(meas.t)

    def _gnss_attitude(self, meas: GnssMeasurement) -> None:
        """Gravity update of the attitude KF over one GNSS interval: mean specific force minus
        the along-track acceleration (GNSS speed difference) and the centripetal term."""
        prev, self._gprev = self._gprev, meas
        ga, self._gacc = self._gacc, [0.0] * 5
        if not (self.al.gnss_aided_attitude and self.leveled) or prev is None or self.stationary:
            return
        T = ga[4]
        if not 0.5 <= meas.t - prev.t <= 2.0 or T <= 0.0 or abs(T - (meas.t - prev.t)) > 0.05:
            return
        if meas.speed_mps is None or prev.speed_mps is None or min(meas.speed_mps, prev.speed_mps) < 2.0:
            return
        v_mean = 0.5 * (meas.speed_mps + prev.speed_mps)
        a_along = (meas.speed_mps - prev.speed_mps) / T
        w_z = ga[3] / T - float(self.gyro_bias[2])
        f_grav = np.array([ga[0] / T - a_along, ga[1] / T - v_mean * w_z, ga[2] / T])
        s = self.al.gnss_aided_attitude_std_mps2
        self.att.update_gravity(f_grav, (s, 1.5 * s, 1.5 * s))
        self.roll, self.pitch = self.att.roll_pitch()

    def _set_regained(self, t: float) -> None:
        if self.gnss_lost:
            self.gnss_lost = False
            self._event(t, "gnss.regained", "GNSS measurements accepted again")

    def _try_start(self, meas: GnssMeasurement) -> None:
        """Start the navigation filter once warmed up, levelled, GNSS admitted and heading known."""
        if not self.leveled or not self.warm_done:
            return
        if self.heading is None:
            src = self.al.heading_source
            spd = meas.speed_mps if meas.speed_mps is not None else 0.0
            step = self.last_step
            mag = step.mag_ut if step is not None else None
            if src in ("magnetometer", "auto") and mag is not None and self.stationary:
                self.heading = (wrap_pi(mag_heading(mag, self.roll, self.pitch,
                                                    math.radians(self.al.mag_declination_deg))),
                                math.radians(3.0))
            elif src in ("gnss", "auto") and spd > self.al.heading_min_speed_mps and meas.course_rad is not None:
                std = max(meas.vel_std_mps / spd, math.radians(self.al.heading_course_std_deg))
                self.heading = (meas.course_rad, std)
            else:
                return
        assert self.origin is not None
        setup = FilterSetup(self.rate_hz, int(self.cfg.engine.seed), self.noise, self.origin,
                            filter_params(self.cfg, self.filter_name), self.lever)
        flt = create_filter(self.filter_name, setup)
        psi, psi_std = self.heading
        vel = meas.vel_enu_mps if meas.vel_enu_mps is not None else np.zeros(3)
        vel = np.where(np.isfinite(vel), vel, 0.0)
        s, c = math.sin(psi), math.cos(psi)
        lv = self.lever
        pos = meas.pos_enu_m - np.array([lv[0] * s + lv[1] * c, lv[0] * c - lv[1] * s, -lv[2]])
        if not math.isfinite(pos[2]):
            pos[2] = 0.0
        init = InitialState(
            t=meas.t, roll_rad=self.roll, pitch_rad=self.pitch, heading_rad=psi, heading_std_rad=psi_std,
            pos_enu_m=pos, pos_std_m=float(meas.pos_std_enu_m[0]), vel_enu_mps=vel, vel_std_mps=meas.vel_std_mps,
            gyro_bias_radps=np.array(self.gyro_bias, float), accel_bias_mps2=np.zeros(3),
            static_f_mps2=np.array(self.static_f, float),
        )
        flt.initialize(init)
        flt.set_stationary(meas.t, self.stationary)
        self.filter = flt
        self._set_att = getattr(flt, "set_attitude", None)
        self.t_last_gnss_ok = meas.t
        self.last_sol = flt.solution()
        self._event(meas.t, "alignment.done",
                    f"navigating with {self.filter_name}: heading {math.degrees(psi) % 360:.1f} deg "
                    f"(+-{math.degrees(psi_std):.1f})",
                    {"heading_deg": math.degrees(psi) % 360.0, "heading_std_deg": math.degrees(psi_std),
                     "roll_deg": self.roll * RAD_TO_DEG, "pitch_deg": self.pitch * RAD_TO_DEG})

    def _wheel(self, ws: WheelSpeed) -> None:
        spd = ws.speed_mps
        if spd is None:
            vals = [v for v in ws.wheel_mps if math.isfinite(v)]
            spd = sum(vals) / len(vals) if vals else None
        if spd is None or not math.isfinite(spd):
            self.counters["bad_sample"] += 1
            return
        self.zvu.push_wheel_speed(float(ws.t), float(spd))
        if self.filter is None or not self.fu.use_wheel_speed or self.stationary:
            return
        if ws.t - self.t_last_wheel < self.fu.wheel_period_s:
            return
        self.t_last_wheel = float(ws.t)
        r = self.filter.update_speed(SpeedMeasurement(float(ws.t), float(spd), self.fu.wheel_std_mps,
                                                      self.fu.wheel_gate_sigma))
        self._note(r, float(ws.t))
        self.counters["wheel_accepted" if r.accepted else "wheel_rejected"] += 1

    def _note(self, r: UpdateResult, t: float) -> None:
        if self.update_log is not None:
            self.update_log.append((t, r))
        self.ratios[r.kind] = r.test_ratio
        if r.dof:
            self.nis[r.kind] = r.nis
        if not r.accepted and r.test_ratio > 1.0 and not r.kind.startswith("zvu") and r.kind != "gnss.distance":
            last = self._reject_event_t.get(r.kind, -math.inf)
            if t - last >= 5.0:
                self._reject_event_t[r.kind] = t
                self._event(t, "measurement.rejected", f"{r.kind} test ratio {r.test_ratio:.2f}",
                            {"kind": r.kind, "test_ratio": r.test_ratio})

    def _filter_events(self, t: float) -> None:
        if self.filter is None:
            return
        for kind, detail in self.filter.pop_events():
            if kind == "filter.reset":
                self.counters["resets"] += 1
                if detail.startswith("position"):
                    continue  # reported by the engine with its reason
            self._event(t, kind, detail)

    def _hard_reset(self, t: float, why: str) -> None:
        self.counters["resets"] += 1
        self.filter = None
        self._set_att = None
        self.heading = None
        self.last_sol = None
        self._event(t, "filter.reset", f"filter re-initialised: {why}")

    # ------------------------------------------------------------------ modes and outputs
    def _update_mode(self, t: float) -> None:
        age = t - self.t_last_gnss_ok
        if age > self.fu.gnss_timeout_s and not self.gnss_lost:
            self.gnss_lost = True
            self._event(t, "gnss.lost", f"no accepted GNSS for {age:.1f} s")
        if self.stationary:
            self.mode = "zvu"
        elif self.gnss_lost:
            self.mode = "degraded" if age > self.fu.degraded_after_s else "outage"
        else:
            self.mode = "navigating"

    def _event(self, t: float, kind: str, detail: str, data: dict[str, Any] | None = None) -> None:
        self._out.append(Event(t=t, kind=kind, detail=detail, data=data))

    def _emit_state(self, step: ImuStep) -> None:
        t_f = step.t
        t_out = min(self.hist.newest, t_f + self.horizon)
        if t_out < t_f:
            t_out = t_f
        self.counters["states"] += 1
        if self.filter is None or self.last_sol is None:
            self._emit_aligning(step, t_out)
            return
        sol = self.last_sol
        # output predictor: carry the fused state over (t_f, t_out] with the buffered IMU
        e, n, u = sol.pos_enu_m.tolist()
        ve, vn, vu = sol.vel_enu_mps.tolist()
        psi = sol.heading_rad
        dtp = t_out - t_f
        if dtp > 0 and not self.stationary:
            i_f, i_w = self.hist.integrals(t_f, t_out)
            dpsi = i_w - float(sol.gyro_bias_radps[2]) * dtp
            ab = float(sol.accel_bias_mps2[0]) + STANDARD_GRAVITY_MPS2 * math.sin(sol.pitch_rad)
            dv = i_f - ab * dtp
            v = math.hypot(ve, vn)
            course = math.atan2(ve, vn) if v > 0.1 else psi
            vm = v + 0.5 * dv
            cm = course + 0.5 * dpsi
            e += vm * dtp * math.sin(cm)
            n += vm * dtp * math.cos(cm)
            u += vu * dtp
            v2 = max(v + dv, 0.0) if v > 0.1 else v
            c2 = course + dpsi
            ve, vn = v2 * math.sin(c2), v2 * math.cos(c2)
            psi = psi + dpsi
        if sol.lat_deg is not None and sol.lon_deg is not None and dtp <= 0:
            lat, lon, alt = sol.lat_deg, sol.lon_deg, sol.alt_m
        else:
            assert self.origin is not None
            lat, lon, alt = self.origin.to_lla((e, n, u))
        spd = math.hypot(ve, vn)
        distance = sol.distance_m if sol.distance_m is not None else 0.0
        a3, g3 = sol.accel_bias_mps2.tolist(), sol.gyro_bias_radps.tolist()
        key = (a3, g3)
        if key != self._bias_key:  # biases change only at updates: rotate once per change
            C = self._C  # vehicle -> body is C^T
            self._bias_key = key
            self._bias_body = (
                tuple(C[0][i] * a3[0] + C[1][i] * a3[1] + C[2][i] * a3[2] for i in range(3)),
                tuple(C[0][i] * g3[0] + C[1][i] * g3[1] + C[2][i] * g3[2] for i in range(3)))
        ba, bg = self._bias_body
        extra = sol.extra
        self._out.append(NavState(
            t=t_out, mode=self.mode, filter=self.filter_name, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_enu_mps=[ve, vn, vu], speed_mps=spd, heading_deg=(psi * RAD_TO_DEG) % 360.0,
            roll_deg=sol.roll_rad * RAD_TO_DEG, pitch_deg=sol.pitch_rad * RAD_TO_DEG, distance_m=max(distance, 0.0),
            std=NavStd(position_m=sol.pos_std_m, velocity_mps=sol.vel_std_mps,
                       heading_deg=sol.heading_std_rad * RAD_TO_DEG),
            biases=NavBiases(accel_mps2=list(ba), gyro_radps=list(bg)),
            t_fused=t_f, extra=extra or None,
        ))

    def _emit_aligning(self, step: ImuStep, t_out: float) -> None:
        warm = self.t_first_imu is not None and step.t - self.t_first_imu < self.al.warmup_s
        self.mode = "warming" if (warm or not self.leveled or not self.warm_done) else "aligning"
        m = self.last_meas
        lat = lon = alt = None
        vel = [0.0, 0.0, 0.0]
        pos_std = 1e6
        if m is not None and self.admission.admitted:
            lat, lon, alt = m.lat_deg, m.lon_deg, m.alt_m
            pos_std = float(m.pos_std_enu_m[0])
            if m.vel_enu_mps is not None:
                vel = [float(m.vel_enu_mps[0]), float(m.vel_enu_mps[1]), 0.0]
        self._out.append(NavState(
            t=t_out, mode=self.mode, filter=self.filter_name, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_enu_mps=vel, speed_mps=math.hypot(vel[0], vel[1]),
            heading_deg=None, roll_deg=self.roll * RAD_TO_DEG if self.leveled else None,
            pitch_deg=self.pitch * RAD_TO_DEG if self.leveled else None, distance_m=0.0,
            std=NavStd(position_m=pos_std, velocity_mps=10.0, heading_deg=180.0), t_fused=step.t,
        ))

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, Any]:
        """Mode, filter, latest test ratios / NIS per measurement kind and counters (JSON-able)."""
        d: dict[str, Any] = {
            "mode": self.mode,
            "filter": self.filter_name,
            "t_fused": self.t_fused if math.isfinite(self.t_fused) else None,
            "t_newest_imu": self.hist.newest if self.hist.t else None,
            "queued": len(self._heap),
            "pending_measurements": len(self._pending),
            "leveled": self.leveled,
            "gnss_admitted": self.admission.admitted,
            "stationary": self.stationary,
            "test_ratios": dict(sorted(self.ratios.items())),
            "nis": dict(sorted(self.nis.items())),
            "counters": dict(self.counters),
            "gnss_bad_reasons": dict(sorted(self.bad_reasons.items())),
            "attitude": {"updates": self.att.updates, "skipped_gain_rule": self.att.skipped,
                         "roll_std_deg": self.att.roll_pitch_std()[0] * RAD_TO_DEG,
                         "pitch_std_deg": self.att.roll_pitch_std()[1] * RAD_TO_DEG},
        }
        return d
