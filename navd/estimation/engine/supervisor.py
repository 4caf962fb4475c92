"""The supervisor: starts, feeds and resets the navigation filter, and decides the mode.

It owns the one GNSS policy of navd (live daemon, replay, ``navd evaluate``,
the benchmarks and the tests all run it):

* quality checks and admission (good fixes spanning ``[fusion] gnss_admit_s``);
* the filter starts at an admitted fix once warmed up, levelled and with a heading;
* at standstill a fix only refreshes GNSS freshness (ZVU holds the state);
* gating is the filter's; a velocity rejected at ``reset_after_rejected_fixes``
  consecutive fixes, a position rejected for ``reset_after_rejected_s`` or a
  jump beyond ``glitch_radius_m`` confirmed by two fixes resets the filter to GNSS;
* ``gnss.lost`` after ``gnss_timeout_s`` without an accepted fix, ``gnss.regained``;
* wheel speed at ``wheel_period_s`` while moving; ZVU/ZIHR updates at standstill.

The mode follows :mod:`navd.estimation.engine.modes`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from navd.config import filter_params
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
from navd.estimation.engine.aligner import Aligner
from navd.estimation.engine.modes import Mode, ModeInputs, next_mode
from navd.estimation.engine.outbox import Outbox
from navd.estimation.geo import LocalFrame
from navd.estimation.measurements import GnssAdmission, check_fix, to_measurement
from navd.estimation.noise import ImuNoise
from navd.estimation.zvu import StandstillDetector
from navd.model.constants import RAD_TO_DEG
from navd.model.samples import GnssFix, WheelSpeed

LATE_MIN_S = 1e-6  # a fix applied later than its epoch by more than this is carried forward
REJECT_EVENT_PERIOD_S = 5.0
# How fast an unaided state can drift off (attitude error of a few degrees, accelerometer bias):
# a fix further than glitch_radius + a t^2 / 2 from the state, t after GNSS last agreed, is the
# GNSS jumping, not the state drifting (issue 14: a 5 km jump in a second is not followed).
GLITCH_DRIFT_MPS2 = 1.0
VEL_FROM_POS_MIN_DT_S = 0.05  # velocity from two positions only between fixes this far apart ...
VEL_FROM_POS_MAX_DT_S = 2.5  # ... and at most this
VEL_FROM_POS_ACCEL_MPS2 = 1.0  # typical car acceleration: the error of a differenced velocity's epoch  # at most one measurement.rejected event per kind in this time


# what a user is told the first time a fix needs a fallback (the counter keeps the number)
_FLAG_DETAIL = {
    "no_accuracy": "GNSS fixes carry no std or HDOP: using the [fusion] no_accuracy_* std of their fix quality",
    "zero_sats": "a GNSS fix reports 0 satellites used: its std is inflated by [fusion] zero_sats_std_scale",
}


def standstill_bias_std(noise_std_radps: float) -> float:
    """Error of a gyro bias taken as the mean rate over a standstill window (rad/s).

    The window's white noise (its std of the mean) and the Earth rate the mean holds: at rest a
    gyro reads its bias plus Earth's rotation, 15 deg/h, whose horizontal part points north, in a
    direction the body frame does not know before the heading is; it is not removed, so all of it
    counts as error.  A MEMS bias dwarfs it; a tactical IMU's (the HG1700: 1 deg/h) does not, and
    a start std of twice the bias instability (2 deg/h) held a 10 deg/h error as known (Kingston:
    -13.7 deg/h on the forward axis at the start, still -13.2 deg/h 150 s later)."""
    from navd.estimation.filters.ins.earth import OMEGA_IE_RADPS

    return math.hypot(noise_std_radps, OMEGA_IE_RADPS)


WHEEL_EPOCH_MAX_GAP_S = 2.0  # the speed change between wheel samples further apart says nothing of the rate


def wheel_epoch_std_mps(prev: tuple[float, float] | None, t: float, speed_mps: float) -> float:
    """Speed std of a wheel/vehicle speed sample whose epoch within its sampling interval is not known.

    A slow source (OBD-II polled at 1 Hz, a logger that writes once a second) stamps a value that the
    ECU formed somewhere in the interval before or after the stamp: with the epoch uniform over the
    interval T, its std is T/sqrt(12), and while the car accelerates at a the speed is wrong by a
    times that.  ``a`` from this sample and the previous one.  For CAN wheel speeds (10-100 Hz)
    this is millimetres per second; for Kingston's 1 Hz OBD speed, braking at 1.5 m/s^2, 0.43 m/s
    (its stamps lead the reference speed by about half a second)."""
    if prev is None:
        return 0.0
    dt = t - prev[0]
    if not (0.0 < dt <= WHEEL_EPOCH_MAX_GAP_S):
        return 0.0
    return abs(speed_mps - prev[1]) / dt * (dt / math.sqrt(12.0))


class Supervisor:
    def __init__(self, config: Any, filter_name: str, rate_hz: float, noise: ImuNoise, lever: np.ndarray,
                 aligner: Aligner, outbox: Outbox, counters: dict[str, int]) -> None:
        self.cfg = config
        self.filter_name = filter_name
        self.rate_hz = rate_hz
        self.noise = noise
        self.lever = lever
        self.fu, self.zc = config.fusion, config.zvu
        self.aligner = aligner
        self.out = outbox
        self.counters = counters
        zc = self.zc
        self.zvu = StandstillDetector(rate_hz, zc.window_s, zc.accel_std_max_mps2,
                                      math.radians(zc.gyro_std_max_degps), zc.gnss_speed_max_mps,
                                      zc.wheel_speed_max_mps)
        self.stationary = False
        self.t_last_zvu = -math.inf
        self.admission = GnssAdmission(self.fu.gnss_admit_s)
        self.origin: LocalFrame | None = None
        self.last_meas: GnssMeasurement | None = None
        self.filter: NavFilter | None = None
        self._set_att: Any = None
        self.last_sol: NavSolution | None = None
        self.mode = Mode.WARMING
        self.t_last_gnss_ok = -math.inf
        self.t_reject_start: float | None = None
        self.glitch_prev: GnssMeasurement | None = None
        self.gnss_lost = False
        self.n_vel_rejected = 0
        self.t_last_wheel = -math.inf
        self._prev_wheel: tuple[float, float] | None = None  # (t, speed) of the previous wheel sample
        # saved biases (calibration.prior.bias_prior, in the filter's frame, set by the engine): the filter's
        # start values when no standstill measured the gyro bias
        self.bias_prior: Callable[[], tuple[np.ndarray, np.ndarray, float] | None] | None = None
        self._prev_pos: tuple[float, np.ndarray] | None = None  # (t, ENU) of the last good fix
        self.bad_reasons: dict[str, int] = {}
        self.ratios: dict[str, float] = {}
        self.nis: dict[str, float] = {}
        self._reject_event_t: dict[str, float] = {}
        # set to a list to record every (t, UpdateResult) (tests, consistency studies)
        self.update_log: list[tuple[float, UpdateResult]] | None = None

    def make_filter(self, origin: LocalFrame) -> NavFilter:
        setup = FilterSetup(self.rate_hz, int(self.cfg.engine.seed), self.noise, origin,
                            filter_params(self.cfg, self.filter_name), self.lever)
        return create_filter(self.filter_name, setup)

    # ------------------------------------------------------------------ per step
    def set_standstill(self, t: float, stat: bool) -> None:
        if stat != self.stationary and self.filter is not None:
            self.out.event(t, "zvu.start" if stat else "zvu.end", "standstill detected" if stat else "moving")
        self.stationary = stat

    def filter_step(self, step: ImuStep) -> None:
        """Predict, ZVU/ZIHR at standstill, check the solution, update the mode."""
        flt = self.filter
        if flt is None:
            return
        stat = self.stationary
        al = self.aligner
        flt.set_stationary(step.t, stat)
        flt.predict(step)
        if self._set_att is not None:
            self._set_att(al.roll, al.pitch)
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
        al.observe_speed(step.t, math.hypot(ve[0], ve[1]))
        self._update_mode(step.t)

    # ------------------------------------------------------------------ GNSS policy
    def _bad(self, reason: str) -> None:
        self.counters["gnss_bad"] += 1
        self.bad_reasons[reason] = self.bad_reasons.get(reason, 0) + 1

    def gnss(self, fix: GnssFix, last_step: ImuStep | None, t_now: float | None = None) -> None:
        """A fix at its epoch; ``t_now`` > its epoch: it arrived late in the horizon and is applied now,
        carried forward by its own velocity (first order) so the state is not pulled back in time."""
        chk = check_fix(fix, self.fu.gnss_min_sats, self.fu.gnss_max_hdop)
        admitted = self.admission.push(float(fix.t), chk.ok)
        if not chk.ok:
            self._bad(chk.reason)
            return
        for flag in chk.flags:  # used with a fallback: counted in diagnostics, said once per kind
            key = f"gnss_{flag}"
            self.counters[key] = self.counters.get(key, 0) + 1
            if self.counters[key] == 1:
                self.out.event(float(fix.t), f"gnss.{flag}", _FLAG_DETAIL.get(flag, flag), {"flag": flag})
        if self.origin is None:
            alt = fix.alt_m if fix.alt_m is not None and math.isfinite(fix.alt_m) else 0.0
            self.origin = LocalFrame(float(fix.lat_deg), float(fix.lon_deg), float(alt))  # type: ignore[arg-type]
        meas = to_measurement(fix, self.origin, self.fu, self.fu.gnss_gate_sigma)
        if t_now is not None and t_now - meas.t > LATE_MIN_S:
            meas = self._carry_forward(meas, t_now)
        if meas.speed_mps is not None:
            self.zvu.push_gnss_speed(meas.t, meas.speed_mps)
        # (after the standstill detector: a differenced speed is too noisy to tell a stop)
        prev, self._prev_pos = self._prev_pos, (meas.t, meas.pos_enu_m)
        if meas.vel_enu_mps is None and prev is not None:
            meas = self._velocity_from_positions(meas, prev, float(fix.t))
        al = self.aligner
        al.gnss_attitude(meas, self.stationary)
        if self.filter is None:
            self.last_meas = meas
            if meas.speed_mps is not None:
                al.observe_speed(meas.t, meas.speed_mps)
            if admitted:
                self._try_start(meas, last_step)
            return
        if self.stationary:
            # at standstill ZVU holds the state: position drift stays 0 (fix used only as freshness)
            self.counters["gnss_skipped_zvu"] += 1
            self._accepted_at(meas.t)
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
        if not vel_rej:
            self.n_vel_rejected = 0
        elif self._fit_to_reset(meas):
            self.n_vel_rejected += 1
        # (a rejected velocity of a fix that reports itself poor is no evidence of a lock-out: count kept)
        if self.n_vel_rejected >= self.fu.reset_after_rejected_fixes:
            n = self.n_vel_rejected
            self._reset_to_gnss(meas, f"velocity rejected at {n} consecutive fixes", None)
            self.n_vel_rejected = 0
            return
        if not rejected:
            self.counters["gnss_accepted"] += 1
            self.t_reject_start = None
            self.glitch_prev = None
            self._accepted_at(meas.t)
            return
        self.counters["gnss_rejected"] += 1
        if not pos_rejected:
            self._accepted_at(meas.t)  # position agreed; only a velocity/course part was rejected
            return
        self._position_rejected(meas)

    def _velocity_from_positions(self, meas: GnssMeasurement, prev: tuple[float, np.ndarray],
                                 t_fix: float) -> GnssMeasurement:
        """A receiver without velocity (GLL-only, a CSV of positions): velocity, speed and course from
        this fix and the previous one.  Their slowly wandering error cancels in the difference (its
        white share does not); the difference is the velocity half an interval ago, which the std
        carries (a car's acceleration of ~1 m/s^2 over half the interval)."""
        dt = meas.t - prev[0]
        d = meas.pos_enu_m[:2] - prev[1][:2]
        if not (VEL_FROM_POS_MIN_DT_S <= dt <= VEL_FROM_POS_MAX_DT_S) or not math.isfinite(float(d[0] + d[1])):
            return meas
        ve, vn = float(d[0]) / dt, float(d[1]) / dt
        white = math.sqrt(2.0 * max(1.0 - float(self.fu.gnss_correlated_share), 0.05)) * float(meas.pos_std_enu_m[0])
        std = math.hypot(white / dt, VEL_FROM_POS_ACCEL_MPS2 * 0.5 * dt)
        std = min(max(std, self.fu.vel_std_floor_mps), self.fu.vel_std_cap_mps)
        key = "gnss_vel_from_positions"
        self.counters[key] = self.counters.get(key, 0) + 1
        if self.counters[key] == 1:
            self.out.event(t_fix, "gnss.vel_from_positions",
                           "GNSS fixes carry no velocity: velocity and course from successive positions",
                           {"flag": "vel_from_positions"})
        spd = math.hypot(ve, vn)
        return dataclasses.replace(meas, vel_enu_mps=np.array((ve, vn, math.nan)), vel_std_mps=std, speed_mps=spd,
                                   course_rad=math.atan2(ve, vn) if spd > 0.0 else None)

    def _carry_forward(self, meas: GnssMeasurement, t_now: float) -> GnssMeasurement:
        """A late fix moved to ``t_now`` along its velocity (without velocity: only its time)."""
        self.counters["gnss_late"] = self.counters.get("gnss_late", 0) + 1
        dt = t_now - meas.t
        pos = meas.pos_enu_m
        v = meas.vel_enu_mps
        if v is not None and math.isfinite(v[0] + v[1]):
            vu = float(v[2]) if math.isfinite(v[2]) else 0.0
            pos = pos + np.array((float(v[0]) * dt, float(v[1]) * dt, vu * dt))
            assert self.origin is not None
            alt = meas.alt_m + vu * dt
            lat, lon, _ = self.origin.to_lla(pos if math.isfinite(pos[2]) else np.array((pos[0], pos[1], 0.0)))
            return dataclasses.replace(meas, t=t_now, lat_deg=float(lat), lon_deg=float(lon), alt_m=alt, pos_enu_m=pos)
        return dataclasses.replace(meas, t=t_now)

    def _position_rejected(self, meas: GnssMeasurement) -> None:
        """Reset after a long rejection or a confirmed jump (two fixes that agree with each other)."""
        assert self.filter is not None
        if self.t_reject_start is None:
            self.t_reject_start = meas.t
        sol = self.filter.solution()
        dist = float(np.hypot(*(meas.pos_enu_m[:2] - sol.pos_enu_m[:2])))
        fu = self.fu
        glitch = fu.glitch_radius_m > 0 and dist > fu.glitch_radius_m
        unaided_s = meas.t - self.t_last_gnss_ok
        # the state cannot have drifted that far since GNSS last agreed: the GNSS jumped; only a jump
        # that lasts reset_after_rejected_s is followed (below), not one confirmed by two fixes
        drift_ok = dist <= fu.glitch_radius_m + 0.5 * GLITCH_DRIFT_MPS2 * unaided_s ** 2
        reason = ""
        if meas.t - self.t_reject_start >= fu.reset_after_rejected_s:
            reason = f"GNSS rejected for {meas.t - self.t_reject_start:.1f} s"
        elif glitch and drift_ok and self.glitch_prev is not None and float(
                np.hypot(*(meas.pos_enu_m[:2] - self.glitch_prev.pos_enu_m[:2]))) < max(
                fu.glitch_radius_m, 3.0 * (meas.t - self.glitch_prev.t) * (self.aligner.speed + 5.0)):
            reason = f"jump of {dist:.1f} m beyond the glitch radius, confirmed by two fixes"
        self.glitch_prev = meas if glitch else None
        if reason and self._fit_to_reset(meas):
            self._reset_to_gnss(meas, reason, {"distance_m": dist})
            self.glitch_prev = None

    def _fit_to_reset(self, meas: GnssMeasurement) -> bool:
        """A fix the filter may be reset to: its own horizontal std (per axis) within the glitch radius.

        A reset replaces the state by the fix.  A receiver that reports a std beyond the radius the
        supervisor takes as the largest believable state error (a coasting or multipath solution:
        Kingston's urban fixes at 763-769 s report 35-67 m and are 8-33 m off, with a stale velocity)
        would make the reset itself a jump of that size, and the next good fix another one back; its
        rejected velocity or position is therefore no evidence that the filter is locked out.  Such
        fixes still reach the filter with their large std (little weight)."""
        r = self.fu.glitch_radius_m
        return r <= 0.0 or float(meas.pos_std_enu_m[0]) <= r

    def _reset_to_gnss(self, meas: GnssMeasurement, reason: str, data: dict[str, Any] | None) -> None:
        assert self.filter is not None
        self.filter.reset_to_gnss(meas)
        self.counters["resets"] += 1
        self._filter_events(meas.t)
        self.out.event(meas.t, "filter.reset", "reset to GNSS: " + reason, data)
        self.t_reject_start = None
        self._accepted_at(meas.t)

    def _accepted_at(self, t: float) -> None:
        self.t_last_gnss_ok = t
        if self.gnss_lost:
            self.gnss_lost = False
            self.out.event(t, "gnss.regained", "GNSS measurements accepted again")

    def _try_start(self, meas: GnssMeasurement, last_step: ImuStep | None) -> None:
        """Start the navigation filter once warmed up, levelled, GNSS admitted and heading known."""
        al = self.aligner
        if not al.leveled or not al.warm_done:
            return
        mag = last_step.mag_ut if last_step is not None else None
        heading = al.initial_heading(meas, mag, self.stationary)
        if heading is None:
            return
        assert self.origin is not None
        flt = self.make_filter(self.origin)
        psi, psi_std = heading
        vel = meas.vel_enu_mps if meas.vel_enu_mps is not None else np.zeros(3)
        vel = np.where(np.isfinite(vel), vel, 0.0)
        s, c = math.sin(psi), math.cos(psi)
        lv = self.lever
        pos = meas.pos_enu_m - np.array([lv[0] * s + lv[1] * c, lv[0] * c - lv[1] * s, -lv[2]])
        if not math.isfinite(pos[2]):
            pos[2] = 0.0
        bg, ba, bg_std = np.array(al.gyro_bias, float), np.zeros(3), None
        bg_meas_std = standstill_bias_std(al.gyro_bias_noise_std) if np.any(bg != 0.0) else None
        saved = self.bias_prior() if self.bias_prior is not None else None
        if saved is not None:
            ba = saved[1]
            if not np.any(bg != 0.0):  # no standstill at start: the saved gyro bias, not zero
                bg, bg_std = saved[0], saved[2]
        init = InitialState(
            t=meas.t, roll_rad=al.roll, pitch_rad=al.pitch, heading_rad=psi, heading_std_rad=psi_std,
            pos_enu_m=pos, pos_std_m=float(meas.pos_std_enu_m[0]), vel_enu_mps=vel, vel_std_mps=meas.vel_std_mps,
            gyro_bias_radps=bg, accel_bias_mps2=ba, static_f_mps2=np.array(al.static_f, float),
            gyro_bias_std_radps=bg_std, gyro_bias_meas_std_radps=bg_meas_std,
        )
        flt.initialize(init)
        flt.set_stationary(meas.t, self.stationary)
        self.filter = flt
        self._set_att = getattr(flt, "set_attitude", None)
        self.t_last_gnss_ok = meas.t
        self.last_sol = flt.solution()
        self.out.event(meas.t, "alignment.done",
                       f"navigating with {self.filter_name}: heading {math.degrees(psi) % 360:.1f} deg "
                       f"(+-{math.degrees(psi_std):.1f})",
                       {"heading_deg": math.degrees(psi) % 360.0, "heading_std_deg": math.degrees(psi_std),
                        "roll_deg": al.roll * RAD_TO_DEG, "pitch_deg": al.pitch * RAD_TO_DEG})

    # ------------------------------------------------------------------ wheel speed
    def wheel(self, ws: WheelSpeed) -> None:
        spd = ws.speed_mps
        if spd is None:
            vals = [v for v in ws.wheel_mps if math.isfinite(v)]
            spd = sum(vals) / len(vals) if vals else None
        if spd is None or not math.isfinite(spd):
            self.counters["bad_sample"] += 1
            return
        self.zvu.push_wheel_speed(float(ws.t), float(spd))
        prev, self._prev_wheel = self._prev_wheel, (float(ws.t), float(spd))
        if self.filter is None or not self.fu.use_wheel_speed or self.stationary:
            return
        if ws.t - self.t_last_wheel < self.fu.wheel_period_s:
            return
        self.t_last_wheel = float(ws.t)
        std = self.fu.wheel_std_mps if ws.speed_std_mps is None else max(ws.speed_std_mps, self.fu.wheel_std_mps)
        std = math.hypot(std, wheel_epoch_std_mps(prev, float(ws.t), float(spd)))
        r = self.filter.update_speed(SpeedMeasurement(float(ws.t), float(spd), std,
                                                      self.fu.wheel_gate_sigma))
        self._note(r, float(ws.t))
        self.counters["wheel_accepted" if r.accepted else "wheel_rejected"] += 1

    # ------------------------------------------------------------------ bookkeeping
    def _note(self, r: UpdateResult, t: float) -> None:
        if self.update_log is not None:
            self.update_log.append((t, r))
        self.ratios[r.kind] = r.test_ratio
        if r.dof:
            self.nis[r.kind] = r.nis
        if not r.accepted and r.test_ratio > 1.0 and not r.kind.startswith("zvu") and r.kind != "gnss.distance":
            last = self._reject_event_t.get(r.kind, -math.inf)
            if t - last >= REJECT_EVENT_PERIOD_S:
                self._reject_event_t[r.kind] = t
                self.out.event(t, "measurement.rejected", f"{r.kind} test ratio {r.test_ratio:.2f}",
                               {"kind": r.kind, "test_ratio": r.test_ratio})

    def _filter_events(self, t: float) -> None:
        if self.filter is None:
            return
        for kind, detail in self.filter.pop_events():
            if kind == "filter.reset":
                self.counters["resets"] += 1
                if detail.startswith("position"):
                    continue  # reported by the engine with its reason
            self.out.event(t, kind, detail)

    def restart(self, t: float, why: str) -> None:
        """Drop the filter and align again (the engine's frame changed under it)."""
        self._hard_reset(t, why)

    def _hard_reset(self, t: float, why: str) -> None:
        self.counters["resets"] += 1
        self.filter = None
        self._set_att = None
        self.aligner.heading = None
        self.last_sol = None
        self.out.event(t, "filter.reset", f"filter re-initialised: {why}")

    # ------------------------------------------------------------------ modes
    def _update_mode(self, t: float) -> None:
        age = t - self.t_last_gnss_ok
        if age > self.fu.gnss_timeout_s and not self.gnss_lost:
            self.gnss_lost = True
            self.out.event(t, "gnss.lost", f"no accepted GNSS for {age:.1f} s")
        self._set_mode(True, False, age)

    def aligning_mode(self, t: float, t_first_imu: float | None) -> Mode:
        """The mode while no filter runs (at every output step)."""
        warm = t_first_imu is not None and t - t_first_imu < self.aligner.al.warmup_s
        return self._set_mode(False, warm, t - self.t_last_gnss_ok)

    def _set_mode(self, running: bool, warming: bool, age: float) -> Mode:
        al = self.aligner
        self.mode = next_mode(ModeInputs(running, warming, al.leveled, al.warm_done, self.stationary,
                                         self.gnss_lost, age, self.fu.degraded_after_s))
        return self.mode
