"""The engine: a fixed-rate, delayed-horizon driver around the pure estimation library.

    eng = Engine(config, filter_name=None)   # None: config.engine.filter
    eng.push(sample)                         # ImuSample | GnssFix | WheelSpeed, any arrival order
    out = eng.advance_to(t_s)                # -> [NavState | Event]; fuses inputs older than t_s - horizon
    out = eng.finish()                       # flush everything (offline end of data)
    eng.diagnostics()                        # mode, test ratios, counters

Inputs are fused in sensor-time order on the delayed horizon ``t_s - [engine]
horizon_s``: IMU samples (rotated body -> vehicle FRD by ``[imu]
mounting_rpy_deg``, or by the orientation the mounting search finds) are integrated into steps on the ``[engine] rate_hz`` grid;
a GNSS fix or wheel speed is applied at its own epoch (the IMU interval is split
there).  After each grid step a NavState is emitted whose ``t_fused`` is the
horizon time and whose ``t`` is the newest IMU time available (at most the
horizon ahead).

The parts (PX4's ekf2 / interface split): :mod:`.horizon` buffers the inputs,
:mod:`.aligner` does warm-up, levelling and the attitude KF, :mod:`.supervisor`
starts/feeds/resets the filter under the one GNSS policy and decides the mode
(:mod:`.modes`), :mod:`.predictor` turns a fused state into the published one.
This module only wires them, in a fixed order.

Deterministic: no clock, no randomness except the filters' seeded generators;
the same pushes and advance_to calls in the same order give bit-identical outputs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from navd.estimation.base import ImuStep, UpdateResult
from navd.estimation.calibration.mount_search import MountSearch
from navd.estimation.calibration.prior import (
    Calibration,
    PriorCheck,
    apply_prior,
    bias_prior,
    prior_time_offset_std,
)
from navd.estimation.calibration.time_offset import TimeOffsetEstimator
from navd.estimation.engine.aligner import Aligner, Vec
from navd.estimation.engine.horizon import Horizon
from navd.estimation.engine.outbox import Outbox
from navd.estimation.engine.predictor import OutputPredictor
from navd.estimation.engine.supervisor import Supervisor
from navd.estimation.geo import LocalFrame
from navd.estimation.noise import ImuNoise
from navd.model.samples import Event, GnssFix, ImuSample, NavState, WheelSpeed

__all__ = ["Engine"]

OFFSET_APPLY_PERIOD_S = 30.0  # the applied IMU time offset changes at most this often
OFFSET_APPLY_MIN_S = 0.01  # ... and only by more than this
LEVER_MEAN_STD_MAX_M = 0.2  # a lever-arm estimate joins the drive's mean once its std is below this


class Engine:
    def __init__(self, config: Any, filter_name: str | None = None, prior: Calibration | None = None) -> None:
        # a saved calibration (calibration.prior) becomes the configuration of a calibrated start;
        # PriorCheck later tests it against what the drive says
        self.prior = prior
        self.prior_notes: list[str] = []
        self._prior_check: PriorCheck | None = None
        if prior is not None:
            config, self.prior_notes = apply_prior(config, prior)
            self._prior_check = PriorCheck(prior, prior_time_offset_std(prior))
        self.cfg = config
        self.filter_name = filter_name or config.engine.filter
        self.rate_hz = float(config.engine.rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.horizon = float(config.engine.horizon_s)
        self.noise = ImuNoise.from_config(config.noise)
        # [imu] mounting_rpy_deg is a hint; None: the aligner's mounting search finds the orientation
        self.mount = MountSearch(config.imu.mounting_rpy_deg)
        self.C_vb = self.mount.C
        self._mount_version = self.mount.version
        C = tuple(tuple(float(v) for v in row) for row in self.C_vb)
        self.lever = np.array(config.gnss.antenna_lever_arm_m, float)
        self.al, self.zc = config.alignment, config.zvu
        self.counters: dict[str, int] = {
            "imu": 0, "gnss": 0, "wheel": 0, "steps": 0, "states": 0, "late_dropped": 0, "bad_sample": 0,
            "gnss_bad": 0, "gnss_accepted": 0, "gnss_rejected": 0, "gnss_skipped_zvu": 0, "wheel_accepted": 0,
            "wheel_rejected": 0, "zvu_updates": 0, "resets": 0, "imu_gaps": 0,
        }
        self._outbox = Outbox()
        self.buffer = Horizon(C, self.dt, self.counters)
        self.aligner = Aligner(self.al, self.rate_hz, self.noise, self._outbox, self.mount)
        self.supervisor = Supervisor(config, self.filter_name, self.rate_hz, self.noise, self.lever,
                                     self.aligner, self._outbox, self.counters)
        self.predictor = OutputPredictor(C, self.filter_name)
        if prior is not None and (prior.gyro_bias_radps is not None or prior.accel_bias_mps2 is not None):
            self.supervisor.bias_prior = lambda: bias_prior(prior, self.C_vb)  # the mounting of the moment
        # check the filter name now (clear error instead of a failure at first fix)
        self.supervisor.make_filter(LocalFrame())
        self.t_first_imu: float | None = None
        self.last_step: ImuStep | None = None
        # IMU-to-GNSS time offset: the configured prior, refined online (calibration.time_offset)
        im = config.imu
        self.buffer.set_time_offset(float(getattr(im, "time_offset_s", 0.0)))
        self._outbox.shift_s = self.buffer.time_offset_s
        self.offset_est: TimeOffsetEstimator | None = None
        if getattr(im, "estimate_time_offset", False):
            self.offset_est = TimeOffsetEstimator(range_s=float(im.time_offset_range_s),
                                                  center_s=self.buffer.time_offset_s,
                                                  ready_std_s=float(im.time_offset_apply_std_s))
        self._t_offset_applied = -math.inf
        # the IMU -> rear-axle lever arm is a constant of the installation, but its INS estimate wanders
        # over a drive (weakly observable, confounded with the time offset; the forward one moved from
        # -0.37 m to +0.08 m over the bundled drive at a std of 3-8 cm): what is saved is the mean of the
        # converged estimates (std < LEVER_MEAN_STD_MAX_M) at the GNSS fixes (sum, n per axis)
        self._lever_sums: dict[str, list[float]] = {"x": [0.0, 0.0], "z": [0.0, 0.0]}
        self._t_pub_last = -math.inf  # newest published t_fused (GNSS timeline)

    # ------------------------------------------------------------------ the public surface
    @property
    def t_fused(self) -> float:
        """Newest time fused (s, sensor time)."""
        return self.buffer.t_fused

    @property
    def mode(self) -> str:
        return self.supervisor.mode.value

    @property
    def bad_reasons(self) -> dict[str, int]:
        return self.supervisor.bad_reasons

    @property
    def update_log(self) -> list[tuple[float, UpdateResult]] | None:
        """Set to a list to record every (t, UpdateResult) (tests, consistency studies)."""
        return self.supervisor.update_log

    @update_log.setter
    def update_log(self, log: list[tuple[float, UpdateResult]] | None) -> None:
        self.supervisor.update_log = log

    def push(self, sample: ImuSample | GnssFix | WheelSpeed) -> None:
        """Queue a sample (any order).  Samples older than the fused time are counted and dropped."""
        self.buffer.push(sample)

    def advance_to(self, t_s: float) -> list[NavState | Event]:
        """Fuse every queued input with t <= t_s - horizon; returns the new states and events."""
        # a positive offset moves the fixes earlier on the IMU timeline: wait for them as long
        return self._run(t_s - self.horizon - max(self.buffer.time_offset_s, 0.0))

    def finish(self) -> list[NavState | Event]:
        """Fuse everything queued (end of data); measurements after the last IMU sample are dropped."""
        out = self._run(math.inf)
        self.buffer.drop_pending()
        return out

    # ------------------------------------------------------------------ processing
    def _run(self, t_cut: float) -> list[NavState | Event]:
        self._outbox.take()
        for t, item in self.buffer.ready(t_cut):
            self._imu(t, item)
        self.buffer.trim()
        return self._outbox.take()

    def _imu(self, t: float, item: tuple[Vec, Vec, Any]) -> None:
        if self.t_first_imu is None:
            self.t_first_imu = t
            if self.prior is not None:
                self._outbox.event(t, "calibration.prior", "saved calibration used: " +
                                   ("; ".join(self.prior_notes) or "nothing applicable"),
                                   {"notes": self.prior_notes, "source": self.prior.source})
        if self.offset_est is not None:
            self.offset_est.push_imu(t, item[0], item[1])
        buf = self.buffer
        steps = buf.integrate(t, item)
        if not steps:
            if buf.pending and buf.pending[0][0] <= t:
                self._apply_measurements(t)  # (only for the very first sample)
            return
        for step, on_grid, ft, wt in steps:
            self._step(step, ft, wt)
            if buf.pending:
                self._apply_measurements(step.t)
            if on_grid:
                self._emit_state(step)
        if self.mount.version != self._mount_version:
            self._mounting_changed(t)

    def _mounting_changed(self, t: float) -> None:
        """The mounting search chose (or re-chose) the IMU orientation: rotate what is buffered;
        a filter that ran in the old frame starts again."""
        self._mount_version = self.mount.version
        if np.array_equal(self.mount.C, self.C_vb):
            return
        self.C_vb = self.mount.C
        C = tuple(tuple(float(v) for v in row) for row in self.C_vb)
        self.buffer.set_mounting(C)
        self.predictor.set_mounting(C)
        if self.supervisor.filter is not None:
            self.supervisor.restart(t, "the IMU mounting was re-searched")
        pc = self._prior_check
        if pc is not None and self.prior is not None and self.prior.mounting_rpy_deg is not None \
                and "mounting" not in pc.rejected:
            pc.rejected["mounting"] = "re-searched"
            self._outbox.event(t, "calibration.prior_rejected", "saved IMU mounting disagrees with the drive "
                               "(the mounting search re-searched it): re-learned", {"item": "mounting"})

    def _apply_measurements(self, t_end: float) -> None:
        sup = self.supervisor
        self.buffer.apply_due(t_end, lambda fix: self._gnss(fix, t_end), sup.wheel)

    def _gnss(self, fix: GnssFix, t_end: float) -> None:
        """A fix (already on the IMU timeline) to the supervisor; feeds and applies the offset estimate."""
        self.supervisor.gnss(fix, self.last_step, t_end)
        self._lever_sample()
        if self._prior_check is not None:
            self._check_prior(float(fix.t))
        est = self.offset_est
        if est is None or fix.lat_deg is None or fix.lon_deg is None:
            return
        off = self.buffer.time_offset_s
        vel = fix.vel_ne_mps
        if vel is None and fix.speed_mps is not None and fix.course_deg is not None:
            c = math.radians(fix.course_deg)
            vel = [fix.speed_mps * math.cos(c), fix.speed_mps * math.sin(c)]
        est.push_gnss(float(fix.t) + off, float(fix.lat_deg), float(fix.lon_deg),
                      (float(vel[0]), float(vel[1])) if vel is not None else None,
                      float(fix.vel_std_mps) if fix.vel_std_mps is not None else 0.1)
        e = est.estimate()
        if e is None or not e.ready or float(fix.t) - self._t_offset_applied < OFFSET_APPLY_PERIOD_S:
            return
        if abs(e.offset_s - off) <= max(OFFSET_APPLY_MIN_S, 3.0 * e.std_s):
            return
        self._t_offset_applied = float(fix.t)
        self._outbox.event(float(fix.t), "calibration.time_offset",
                           f"IMU time offset {e.offset_s * 1e3:+.0f} ms (+-{e.std_s * 1e3:.0f}) applied "
                           f"(was {off * 1e3:+.0f} ms)",
                           {"offset_s": e.offset_s, "std_s": e.std_s, "previous_s": off})
        self.counters["time_offset_applied"] = self.counters.get("time_offset_applied", 0) + 1
        self.buffer.set_time_offset(e.offset_s)
        self._outbox.shift_s = e.offset_s
        if self.supervisor.filter is not None:  # a filter estimating the rest of the offset keeps its total
            self.supervisor.filter.shift_time_offset(e.offset_s - off)

    def _lever_sample(self) -> None:
        """One sample of the lever-arm estimate (absolute: configured + INS state) for the drive's mean."""
        sol = self.supervisor.last_sol
        ex = sol.extra if sol is not None and sol.extra else None
        if ex is None or ex.get("mounting_aligned", 0.0) < 1.0:
            return
        odo_lever = self.cfg.ins.odo_lever_arm_m
        for axis, state in ((0, "x"), (2, "z")):
            std = ex.get(f"nhc_lever_{state}_std_m", 0.0)
            if 0.0 < std < LEVER_MEAN_STD_MAX_M:
                v = float(odo_lever[axis]) + float(ex[f"nhc_lever_{state}_m"])
                acc = self._lever_sums[state]
                acc[0] += v
                acc[1] += 1.0

    def _learned(self) -> dict[str, tuple[float, float]]:
        """What the online estimates say now: item -> (value, std), SI (rad for the mounting)."""
        out: dict[str, tuple[float, float]] = {}
        e = self.offset_est.estimate() if self.offset_est is not None else None
        if e is not None and e.ready:
            out["time_offset"] = (e.offset_s, e.std_s)
        sol = self.supervisor.last_sol
        ex = sol.extra if sol is not None and sol.extra else {}
        if ex.get("mounting_aligned", 0.0) >= 1.0:
            out["mount_pitch"] = (math.radians(ex["mount_pitch_deg"]), 0.0)
            out["mount_yaw"] = (math.radians(ex["mount_yaw_deg"]), 0.0)
        if "gnss_vel_delay_std_s" in ex:
            out["gnss_vel_delay"] = (ex["gnss_vel_delay_s"], ex["gnss_vel_delay_std_s"])
        return out

    def _check_prior(self, t: float) -> None:
        assert self._prior_check is not None
        for _item, detail, data in self._prior_check.check(self._learned()):
            self._outbox.event(t, "calibration.prior_rejected", detail, data)

    def calibration(self) -> Calibration | None:
        """What was learned so far, as the next start's prior (None: nothing learned yet)."""
        from navd.estimation.calibration.prior import compose_mounting

        sol = self.supervisor.last_sol
        ex = sol.extra if sol is not None and sol.extra else {}
        kw: dict[str, Any] = {}
        if self.mount.known and ex.get("mounting_aligned", 0.0) >= 1.0:
            kw["mounting_rpy_deg"] = compose_mounting(self.C_vb, math.radians(ex["mount_pitch_deg"]),
                                                      math.radians(ex["mount_yaw_deg"]))
            hint = self.prior.base_mounting_rpy_deg if self.prior is not None and self.prior.mounting_rpy_deg \
                is not None and "mounting" not in (self._prior_check.rejected if self._prior_check else {}) \
                else self.mount.hint
            kw["base_mounting_rpy_deg"] = tuple(float(v) for v in hint) if hint is not None else None
        e = self.offset_est.estimate() if self.offset_est is not None else None
        if e is not None and e.ready:
            kw["time_offset_s"], kw["time_offset_std_s"] = e.offset_s, e.std_s
        elif self.prior is not None and self.prior.time_offset_s is not None:  # nothing new: keep what was saved
            kw["time_offset_s"], kw["time_offset_std_s"] = self.prior.time_offset_s, self.prior.time_offset_std_s
        if "gnss_vel_delay_std_s" in ex:
            kw["gnss_vel_delay_s"], kw["gnss_vel_delay_std_s"] = ex["gnss_vel_delay_s"], ex["gnss_vel_delay_std_s"]
        if "odo_scale" in ex:
            kw["odo_scale"] = ex["odo_scale"]
        odo_lever = self.cfg.ins.odo_lever_arm_m
        for axis, name, state in ((0, "forward", "x"), (2, "down", "z")):
            if ex.get(f"nhc_lever_{state}_std_m", 0.0) > 0.0 and ex.get("mounting_aligned", 0.0) >= 1.0:
                total, n = self._lever_sums[state]
                # the drive's mean of the converged estimates (else the last); the std is the filter's
                kw[f"nhc_lever_{name}_m"] = total / n if n > 0 else \
                    float(odo_lever[axis]) + float(ex[f"nhc_lever_{state}_m"])
                kw[f"nhc_lever_{name}_std_m"] = float(ex[f"nhc_lever_{state}_std_m"])
        if sol is not None and ex:  # the filter's biases are in the vehicle frame: saved in the IMU's axes
            C_bv = np.asarray(self.C_vb, float).T
            kw["gyro_bias_radps"] = tuple(float(v) for v in C_bv @ np.asarray(sol.gyro_bias_radps, float))
            kw["accel_bias_mps2"] = tuple(float(v) for v in C_bv @ np.asarray(sol.accel_bias_mps2, float))
            if "gyro_bias_std_degph" in ex:
                kw["gyro_bias_std_radps"] = math.radians(float(ex["gyro_bias_std_degph"]) / 3600.0)
        p = self.prior
        if p is not None:  # what this run did not re-learn is carried over, unless the drive rejected it
            rejected = self._prior_check.rejected if self._prior_check is not None else {}
            if "mounting_rpy_deg" not in kw and p.mounting_rpy_deg is not None \
                    and not {"mounting", "mount_pitch", "mount_yaw"} & rejected.keys():
                kw["mounting_rpy_deg"], kw["base_mounting_rpy_deg"] = p.mounting_rpy_deg, p.base_mounting_rpy_deg
            if "gnss_vel_delay_s" not in kw and p.gnss_vel_delay_s is not None and "gnss_vel_delay" not in rejected:
                kw["gnss_vel_delay_s"], kw["gnss_vel_delay_std_s"] = p.gnss_vel_delay_s, p.gnss_vel_delay_std_s
            for name in ("odo_scale", "gyro_bias_radps", "accel_bias_mps2", "gyro_bias_std_radps",
                         "nhc_lever_forward_m", "nhc_lever_forward_std_m", "nhc_lever_down_m", "nhc_lever_down_std_m"):
                if name not in kw and getattr(p, name) is not None:
                    kw[name] = getattr(p, name)
        if not kw:
            return None
        return Calibration(filter=self.filter_name, **kw)

    def _step(self, step: ImuStep, ft: Vec, wt: Vec) -> None:
        """One filter step; ``ft``/``wt`` are the step's mean f and w as python floats."""
        self.counters["steps"] += 1
        self.last_step = step
        sup, al = self.supervisor, self.aligner
        sup.zvu.push_imu(ft, wt)
        al.level_step(step.t, ft, wt, self.t_first_imu)
        stat = sup.zvu.stationary(step.t) if self.zc.enabled else False
        al.warmup_step(step.t, ft, stat or not self.zc.enabled)
        sup.set_standstill(step.t, stat)
        al.attitude_step(step.t, step.dt, ft, wt, stat)
        sup.filter_step(step)

    def _emit_state(self, step: ImuStep) -> None:
        t_f = step.t
        t_out = min(self.buffer.hist.newest, t_f + self.horizon)
        if t_out < t_f:
            t_out = t_f
        # published on the GNSS timeline: the applied offset and what the filter estimates beyond it
        flt = self.supervisor.filter
        shift = self.buffer.time_offset_s + (flt.time_offset_residual_s() if flt is not None else 0.0)
        if t_f + shift <= self._t_pub_last:  # the offset moved back: no state twice for one time
            self.counters["states_skipped_offset"] = self.counters.get("states_skipped_offset", 0) + 1
            return
        self._t_pub_last = t_f + shift
        self.counters["states"] += 1
        sup = self.supervisor
        sol = sup.last_sol
        if sup.filter is None or sol is None:
            al = self.aligner
            mode = sup.aligning_mode(t_f, self.t_first_imu).value
            self._outbox.state(self.predictor.aligning_state(
                t_f, t_out, mode, sup.last_meas, sup.admission.admitted,
                (al.roll, al.pitch) if al.leveled else None, t_shift=shift))
            return
        self._outbox.state(self.predictor.state(sol, t_f, t_out, self.buffer.hist, sup.stationary, sup.origin,
                                                sup.mode.value, t_shift=shift, extra=self._offset_extra()))

    def _offset_extra(self) -> dict[str, float] | None:
        if self.offset_est is None and self.buffer.time_offset_s == 0.0:
            return None
        out = {"imu_time_offset_s": self.buffer.time_offset_s}
        e = self.offset_est.estimate() if self.offset_est is not None else None
        if e is not None and math.isfinite(e.std_s):
            out["imu_time_offset_est_s"] = e.offset_s
            out["imu_time_offset_std_s"] = e.std_s
        return out

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, Any]:
        """Mode, filter, latest test ratios / NIS per measurement kind and counters (JSON-able)."""
        buf, sup = self.buffer, self.supervisor
        return {
            "mode": sup.mode.value,
            "filter": self.filter_name,
            "t_fused": buf.t_fused if math.isfinite(buf.t_fused) else None,
            "t_newest_imu": buf.hist.newest if buf.hist.t else None,
            "queued": buf.queued,
            "pending_measurements": len(buf.pending),
            "leveled": self.aligner.leveled,
            "gnss_admitted": sup.admission.admitted,
            "stationary": sup.stationary,
            "test_ratios": dict(sorted(sup.ratios.items())),
            "nis": dict(sorted(sup.nis.items())),
            "counters": dict(self.counters),
            "gnss_bad_reasons": dict(sorted(sup.bad_reasons.items())),
            "attitude": self.aligner.diagnostics(),
            "mounting": self.mount.diagnostics(),
            "time_offset": {"applied_s": buf.time_offset_s,
                            **(self.offset_est.diagnostics() if self.offset_est is not None else {})},
        }
