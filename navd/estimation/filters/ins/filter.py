"""The ``ins`` filter: navd's NavFilter interface over the 3-D error-state INS.

Navigation frame inside: local NED with geodetic position (WGS-84); the
interface's ENU (positions in the setup origin's tangent plane, vel_enu_mps)
is converted at the edges.  IMU steps arrive in the vehicle frame (FRD), so
the mechanisation's body frame is the nominal vehicle frame; the residual
mounting pitch/yaw states rotate it into the true vehicle frame for NHC and
the odometer.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from navd.estimation.base import (
    FilterSetup,
    GnssMeasurement,
    ImuStep,
    InitialState,
    NavFilter,
    NavSolution,
    SpeedMeasurement,
    UpdateResult,
)
from navd.estimation.filters.ins import aiding, earth, nhc_fast
from navd.estimation.filters.ins.ekf import IA, IBA, IBG, ID, IL, ILX, IM, IP, ISO, IT, IV, NX, InsEkf
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.params import DEG_TO_RAD, InsParams
from navd.estimation.filters.ins.rotations import (
    euler_to_quat,
    qmul,
    qnormalize,
    rotvec_to_quat,
)
from navd.estimation.filters.ins.vel_history import VelocityHistory
from navd.estimation.geo import wrap_pi

HEADING_UNKNOWN_RAD = 30.0 * DEG_TO_RAD  # above this heading std the filter aligns itself from GNSS course
PULL_ACCEL_MPS2 = 0.35  # 0.2 s mean horizontal acceleration that releases the standstill holds
PULL_YAW_RATE_RADPS = 1.0 * DEG_TO_RAD  # ... or 0.2 s mean yaw rate
MOUNT_GNSS_LOST_S = 1.5  # no accepted GNSS position for this long: GNSS counts as lost (coarse mounting)
ZARU_MIN_WINDOW_S = 0.1  # a zero-rate update averages at least this long a standstill's rates


def _result(kind: str, accepted: bool, ratio: float, y: np.ndarray | None = None, nis: float = 0.0) -> UpdateResult:
    innov = () if y is None else tuple(float(v) for v in y)
    return UpdateResult(kind, accepted, ratio, nis, len(innov), innov)


class InsFilter(NavFilter):
    """Strapdown error-state EKF with GNSS, NHC, odometer, ZVU/ZIHR and mounting estimation."""

    name = "ins"
    core_cls: type[InsEkf] = InsEkf

    def __init__(self, setup: FilterSetup, params: InsParams | None = None) -> None:
        """``params``: explicit parameters (the simulation's); else ``setup.params``, which must be InsParams."""
        super().__init__(setup)
        self.p = params if params is not None else setup.params_as(InsParams)
        self.kf = self.core_cls(self.p)
        self.t = 0.0
        self.initialized = False
        self.heading_known = False
        self._t_nhc = -math.inf
        self._hold: tuple[float, float, float] | None = None  # lat, lon, h held at standstill
        self._hold_yaw: float | None = None
        self._rate_sum = [0.0, 0.0, 0.0]
        self._rate_sq = [0.0, 0.0, 0.0]
        self._rate_dt = 0.0
        self._rate_n = 0
        self._t_mag = -math.inf
        self._moving_veto = False
        self._speed_veto = False  # the INS speed contradicts the engine's standstill (not started)
        self._zupt_n = 0
        self._t_stop_end = -math.inf
        self._pull = [0.0, 0.0, 0.0]
        self.last_ratio: dict[str, float] = {}
        self.counters: dict[str, int] = {}
        self.distance_m = 0.0
        self._t_gnss_ok = -math.inf
        self.mount_aligned = not self.p.estimate_mounting
        self._lever_held = False  # lever-arm states held while NHC runs before the coarse mounting
        self._mount_acc = [0.0, 0.0, 0.0]
        # INS velocity history (t, vn, ve, vd every >= 10 ms, ~1.3 s): the GNSS velocity is compared
        # with the INS velocity at the fix's epoch minus the lag (state ID)
        self._vhist = VelocityHistory()
        # consider variance of the correlated GNSS error (m^2, horizontal per axis / vertical)
        self._consider_h = 0.0
        self._consider_v = 0.0
        self._t_consider = -math.inf
        self._mount_key: tuple[float, float] | None = None
        self._mount_c = nhc_fast.mount_rows(0.0, 0.0)

    # ------------------------------------------------------------ life cycle
    def initialize(self, init: InitialState) -> None:
        lat, lon, h = self.setup.origin.to_lla(np.asarray(init.pos_enu_m, dtype=float))
        ve, vn, vu = (float(v) for v in init.vel_enu_mps)
        x = Nominal(
            lat=math.radians(lat), lon=math.radians(lon), h=h, v=(vn, ve, -vu),
            q=euler_to_quat(init.roll_rad, init.pitch_rad, init.heading_rad),
        )
        x.bg = [float(v) for v in init.gyro_bias_radps]
        x.ba = [float(v) for v in init.accel_bias_mps2]
        x.vel_delay = self.p.gnss_vel_delay_s
        hstd = float(init.heading_std_rad) if math.isfinite(init.heading_std_rad) else math.pi
        self.heading_known = hstd < HEADING_UNKNOWN_RAD
        bg_known = bool(np.any(np.asarray(init.gyro_bias_radps) != 0.0))
        sig = self.kf.default_sigmas(
            pos_m=max(init.pos_std_m, 0.1), vel_mps=max(init.vel_std_mps, 0.05),
            level_rad=self.p.align_level_sigma_rad, heading_rad=min(hstd, HEADING_UNKNOWN_RAD),
            # a saved bias (calibration prior): its own std and the in-run bias instability, in quadrature
            gyro_bias_radps=(math.hypot(init.gyro_bias_std_radps, self.p.gyro_bias_sigma_radps)
                             if init.gyro_bias_std_radps is not None
                             else max(self.p.gyro_bias_sigma_radps * 2.0, init.gyro_bias_meas_std_radps or 0.0)
                             if bg_known else None),
        )
        self.kf.initialize(x, sig)
        self.t = init.t
        self._t_gnss_ok = init.t  # started at a fix
        self.initialized = True

    def initialize_nominal(self, t: float, x: Nominal, sigmas: np.ndarray, heading_known: bool = True) -> None:
        """Start directly from a geodetic nominal state (used by the INS runner and the tests)."""
        self.kf.initialize(x, sigmas)
        if x.vel_delay == 0.0:
            x.vel_delay = self.p.gnss_vel_delay_s
        self.t = t
        self._t_gnss_ok = t
        self.initialized = True
        self.heading_known = heading_known

    # ------------------------------------------------------------ time update
    def predict(self, step: ImuStep) -> None:
        dt = float(step.dt)
        if dt <= 0.0 or not self.initialized:
            self.t = float(step.t)
            return
        self.kf.predict(step.dtheta_rad.tolist(), step.dv_mps.tolist(), dt)  # python floats
        self.t = float(step.t)
        x = self.kf.x
        self._vhist.add(self.t, x.v)
        if self.stationary and self._zupt_n >= 5:
            self._check_pull_away(dt)
        if self.stationary:
            w = self.kf.last_omega_b
            rs, rq = self._rate_sum, self._rate_sq
            rs[0] += w[0] * dt
            rs[1] += w[1] * dt
            rs[2] += w[2] * dt
            rq[0] += w[0] * w[0] * dt
            rq[1] += w[1] * w[1] * dt
            rq[2] += w[2] * w[2] * dt
            self._rate_dt += dt
            self._rate_n += 1
            if self._hold is not None:
                x.lat, x.lon, x.h = self._hold
        else:
            self.distance_m += math.hypot(x.v[0], x.v[1]) * dt
            self._maybe_nhc()
        if self.p.use_magnetometer and step.mag_ut is not None and self.t - self._t_mag >= 1.0 / self.p.mag_rate_hz:
            self._t_mag = self.t
            m = step.mag_ut
            yaw_m = aiding.mag_yaw(self.kf, (float(m[0]), float(m[1]), float(m[2])), self.p.mag_declination_rad)
            self.update_heading(self.t, yaw_m, self.p.mag_sigma_rad, self.p.mag_gate_sd)

    def _maybe_nhc(self) -> None:
        p = self.p
        if p.nhc_sigma_mps <= 0.0 or not self.heading_known:
            return
        if self.t - self._t_nhc < 1.0 / p.nhc_rate_hz - 1e-9:
            return
        if not self._mount_usable():
            self._t_nhc = self.t
            self._mount_coarse()
            return
        x = self.kf.x
        if math.hypot(x.v[0], x.v[1]) < p.nhc_min_speed_mps:
            return
        if abs(self.kf.last_omega_b[2]) > p.nhc_max_yaw_rate_radps:
            return
        self._t_nhc = self.t
        self._hold_lever_unaligned()
        sv = self._nhc_vertical_sigma(math.hypot(x.v[0], x.v[1]))
        y, H, R = nhc_fast.nhc(self.kf, self._mount_rows(), p.nhc_sigma_mps, sv)
        ok, ratio = self.kf.update(y, H, R, p.pseudo_gate_sd, per_row=True)
        self._count("nhc", ok and ratio <= 1.0, ratio)

    def _nhc_vertical_sigma(self, speed_mps: float) -> float:
        """Std of the vertical NHC row at this speed: ``nhc_sigma_vert_mps`` and, in quadrature, the body's
        pitch against its path (``nhc_path_pitch_sigma_rad``, correlated over ``nhc_path_pitch_tau_s``) as
        the white noise of the same low-frequency density at the NHC rate.

        A misfit correlated over tau, taken as white at rate f, would be averaged f tau times as if
        independent: a grade change's few seconds of it then read as evidence of a pitch or speed
        error (through the grade, the vertical row sees the speed), which an outage keeps."""
        p = self.p
        s = p.nhc_sigma_vert_mps
        if p.nhc_path_pitch_sigma_rad <= 0.0:
            return s
        m = speed_mps * p.nhc_path_pitch_sigma_rad
        return math.sqrt(s * s + 2.0 * p.nhc_path_pitch_tau_s * p.nhc_rate_hz * m * m)

    def _count(self, kind: str, ok: bool, ratio: float) -> None:
        key = kind + (".accepted" if ok else ".rejected")
        self.counters[key] = self.counters.get(key, 0) + 1
        self.last_ratio[kind] = ratio

    # ------------------------------------------------------------ measurements
    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        if not self.initialized:
            return [_result("gnss.pos", False, math.inf)]
        out: list[UpdateResult] = []
        v_ned = None
        if meas.vel_enu_mps is not None:
            ve = np.asarray(meas.vel_enu_mps, dtype=float)
            v_ned = np.array((ve[1], ve[0], -ve[2]))
        if not self.heading_known:
            # no heading yet: wait for driving fast enough, then align on the course
            if v_ned is not None and self._align_heading_from_course(v_ned, meas):
                return [_result("gnss.align", True, 0.0)]
            return [_result("gnss.pos", False, 0.0)]
        gate = meas.gate_sigma
        if not self.stationary:
            std = np.asarray(meas.pos_std_enu_m, dtype=float)
            s_h = float(max(math.hypot(std[0], std[1]) / math.sqrt(2.0), self.p.gnss_pos_sigma_floor_m))
            s_v = float(max(std[2], self.p.gnss_pos_sigma_floor_m))
            y, H, R = aiding.gnss_position(self.kf, math.radians(meas.lat_deg), math.radians(meas.lon_deg), meas.alt_m, s_h, s_v)
            ok, ratio = self.kf.update(y, H, R, gate)
            if ok:
                self._t_gnss_ok = self.t
                self._consider_gnss(s_h, s_v)
            self._count("gnss.pos", ok, ratio)
            out.append(_result("gnss.pos", ok, ratio, y))
        if v_ned is not None and self.p.use_gnss_velocity and self.heading_known and not self.stationary:
            s = max(float(meas.vel_std_mps), self.p.gnss_vel_sigma_floor_mps)
            # the receiver velocity is older than its position (lag state ID), the position older than
            # the IMU time of its epoch by the time offset (state IT): v_gnss(t) = v(t - d)
            d = self.kf.x.vel_delay + self.kf.x.time_offset
            est_t = self.p.time_offset_std_s > 0.0
            a = None
            if d < 0.0:  # ahead of the INS: v(t - d) = v(t) - a d, with the newest acceleration
                a = self._vhist.accel_at(self.t - 0.1, self.kf.x.v)
                v_ned = v_ned + a * d
            elif d > 0.0 or self.p.estimate_gnss_vel_delay or est_t:
                # compare like with like: add the INS velocity change over the lag
                v_ned = v_ned + self._vhist.change(self.t, d, self.kf.x.v)
            if math.isfinite(v_ned[2]):
                y, H, R = aiding.gnss_velocity(self.kf, v_ned, s, 1.5 * s)
            else:
                y, H, R = aiding.gnss_velocity(self.kf, v_ned, s, None)
            if self.p.estimate_gnss_vel_delay or est_t:
                # lag and offset states: y = dv + a(t - d) (d_true - d), a from the velocity history
                if a is None:
                    a = self._vhist.accel_at(self.t - d, self.kf.x.v)
                if self.p.estimate_gnss_vel_delay:
                    H[:, ID] = a[:H.shape[0]]
                if est_t:
                    H[:, IT] = a[:H.shape[0]]
            ok, ratio = self.kf.update(y, H, R, gate)
            self._count("gnss.vel", ok, ratio)
            out.append(_result("gnss.vel", ok, ratio, y))
        return out

    def _consider_gnss(self, s_h: float, s_v: float) -> None:
        """Track the slowly wandering share of the fixes' error (Schmidt-Kalman 'consider' variance).

        Consecutive fixes share that error (first-order Gauss-Markov, time constant
        ``gnss_error_tau_s``), so the filter, which takes them as independent, averages it
        down in P although its estimate carries it: P alone starts every outage
        overconfident.  The estimate is left as it is; the published position std adds
        the share of the fix variance, smoothed over the time constant, and keeps it
        through an outage (the error at its start is carried along)."""
        share = self.p.gnss_correlated_share
        if share <= 0.0:
            return
        t_prev, self._t_consider = self._t_consider, self.t
        k = 1.0 if not math.isfinite(t_prev) else min(max(self.t - t_prev, 0.0) / self.p.gnss_error_tau_s, 1.0)
        self._consider_h += k * (share * s_h * s_h - self._consider_h)
        self._consider_v += k * (share * s_v * s_v - self._consider_v)

    def _align_heading_from_course(self, v_ned: np.ndarray, meas: GnssMeasurement) -> bool:
        """Heading from GNSS course once driving fast enough (no user input); resets position and velocity."""
        speed = math.hypot(v_ned[0], v_ned[1])
        if speed < self.p.align_speed_mps:
            return False
        course = math.atan2(v_ned[1], v_ned[0])
        self.reset_heading(self.t, course, self.p.align_heading_sigma_rad)
        self.reset_to_gnss(meas)
        self._event("ins.aligned", f"heading from GNSS course {math.degrees(course) % 360:.1f} deg at {speed:.1f} m/s")
        return True

    def _mount_usable(self) -> bool:
        """NHC and odometer may run: the coarse mounting is done, or GNSS is lost before it could be
        (without GNSS it cannot be collected, and the configured mounting with its prior std in the
        mounting states constrains the drift far better than no NHC at all)."""
        return self.mount_aligned or self.t - self._t_gnss_ok > MOUNT_GNSS_LOST_S

    def _hold_lever_unaligned(self) -> None:
        """NHC (or the odometer) running before the coarse mounting (GNSS was lost first): the lever-arm
        states stay at their start values until the mounting is aligned.  With the mounting still off by
        its whole residual (degrees), the NHC misfit would go into the lever arm (forward prior 2 m):
        on the bundled drive's cold starts the forward lever ran to +2.5 m and the heading went in the
        turns of the outage (first 60 s outage 20 s after a start: 222 m RMS over 9 starts, 47 m held)."""
        if self.mount_aligned:
            return
        P = self.kf.P
        for i in (IL, ILX):
            P[i, :] = 0.0
            P[:, i] = 0.0
        self._lever_held = True

    def _release_lever(self) -> None:
        """The coarse mounting is in: the held lever-arm states get their prior std back."""
        if not self._lever_held:
            return
        self._lever_held = False
        P = self.kf.P
        P[IL, IL] = self.p.nhc_lever_z_std_m ** 2
        P[ILX, ILX] = self.p.nhc_lever_x_std_m ** 2

    def _mount_coarse(self) -> None:
        """Coarse IMU-to-vehicle pitch/yaw misalignment from the body-frame velocity direction.

        While driving straight with GNSS, the vehicle moves along its own forward
        axis; the direction of the body-frame velocity gives the residual mounting.
        Then NHC and the odometer start and the filter refines the two angles.
        """
        p = self.p
        x = self.kf.x
        vn = np.asarray(x.v)
        speed = math.hypot(vn[0], vn[1])
        if speed < max(p.nhc_min_speed_mps, 3.0) or abs(self.kf.last_omega_b[2]) > 5.0 * DEG_TO_RAD:
            return
        if self.t - self._t_gnss_ok > MOUNT_GNSS_LOST_S:
            return
        v_b = self.kf.dcm().T @ vn
        self._mount_acc[0] += math.atan2(-v_b[2], math.hypot(v_b[0], v_b[1]))
        self._mount_acc[1] += math.atan2(v_b[1], v_b[0])
        self._mount_acc[2] += 1.0
        if self._mount_acc[2] * (1.0 / p.nhc_rate_hz) >= p.mount_coarse_s:
            n = self._mount_acc[2]
            x.mount[0] = self._mount_acc[0] / n
            x.mount[1] = self._mount_acc[1] / n
            P = self.kf.P
            P[IM:IM + 2, :] = 0.0
            P[:, IM:IM + 2] = 0.0
            P[IM, IM] = P[IM + 1, IM + 1] = p.mount_sigma_rad**2
            self.mount_aligned = True
            self._release_lever()
            self._event("ins.mounting", f"coarse mounting pitch {math.degrees(x.mount[0]):.2f} deg, yaw {math.degrees(x.mount[1]):.2f} deg")

    def update_speed(self, meas: SpeedMeasurement) -> UpdateResult:
        if not self.initialized or not self.heading_known or self.stationary or not self._mount_usable():
            return _result("wheel.speed", False, 0.0)
        self._hold_lever_unaligned()
        y, H, R = aiding.odometer(self.kf, float(meas.speed_mps), max(float(meas.std_mps), 1e-3))
        ok, ratio = self.kf.update(y, H, R, meas.gate_sigma)
        self._count("wheel.speed", ok, ratio)
        return _result("wheel.speed", ok, ratio, y)

    def update_zero_velocity(self, t: float, std_mps: float) -> UpdateResult:
        if not self.initialized or self._moving_veto or self._speed_veto:
            return _result("zvu.velocity", False, 0.0)
        y, H, R = aiding.zupt(self.kf, max(std_mps, 1e-4))
        # once the stop has settled (ZVU accepted for a while) a ZVU that no longer fits means
        # the car pulls away before the standstill detector noticed: release the holds at once
        gate = self.p.pseudo_gate_sd if self._zupt_n >= 5 else None
        if gate is None:
            # the stop has not settled yet: the detector may fire while the car still rolls
            # slowly (no GNSS speed in an outage); a ZVU with its static std would then force the
            # roll-out deceleration into tilt and accelerometer bias.  Until settled, the
            # innovation itself inflates R (robust ZVU): a rolling car is pulled to rest
            # gently, a stopped one (innovation << std) gets the full update.
            R = R + np.diag(y * y)
        ok, ratio = self.kf.update(y, H, R, gate, gate_floor=0.03)
        if not ok:
            self._moving_veto = True
            self._release_holds()
            self._event("ins.moving", f"zero-velocity update rejected (test ratio {ratio:.1f}): moving")
        else:
            self._zupt_n += 1
            if self._hold is not None:  # the position stays held (the next step would restore it anyway)
                x = self.kf.x
                x.lat, x.lon, x.h = self._hold
        self._count("zvu.velocity", ok, ratio)
        return _result("zvu.velocity", ok, ratio, y)

    def update_zero_rate(self, t: float, std_radps: float) -> UpdateResult:
        """Zero angular rate (learns the 3-axis gyro bias) and heading hold while stopped."""
        if not self.initialized or self._moving_veto or self._speed_veto:
            return _result("zvu.rate", False, 0.0)
        if self._rate_dt < ZARU_MIN_WINDOW_S:
            # the first update of a stop comes one step after it started: one step's rate (the idle
            # vibration, +-2600 deg/h on the bundled drive's pitch axis) is no mean and shows no
            # spread, and at std_radps it moved that gyro bias by 200-570 deg/h at the stop 261 s in.
            # The rates accumulate on; the next update averages them
            return _result("zvu.rate", False, 0.0)
        T = self._rate_dt
        w = (self._rate_sum[0] / T, self._rate_sum[1] / T, self._rate_sum[2] / T)
        # vibration: the std of the mean rate over the window, per axis (never below std_radps)
        n = max(self._rate_n, 1)
        sig = [max(std_radps, 2.0 * math.sqrt(max(self._rate_sq[i] / T - w[i] * w[i], 0.0) / n)) for i in range(3)]
        self._rate_sum = [0.0, 0.0, 0.0]
        self._rate_sq = [0.0, 0.0, 0.0]
        self._rate_dt = 0.0
        self._rate_n = 0
        y, H, R = aiding.zaru(self.kf, w, 1.0)
        R = np.diag(np.square(np.maximum(sig, 1e-6)))
        ok, ratio = self.kf.update(y, H, R, self.p.pseudo_gate_sd, per_row=True, gate_floor=0.5 * DEG_TO_RAD)
        self._count("zvu.rate", ok, ratio)
        return _result("zvu.rate", ok, ratio, y)

    def update_heading(self, t: float, heading_rad: float, std_rad: float, gate_sd: float | None = None) -> UpdateResult:
        """Absolute heading (magnetometer or dual antenna), gated."""
        if not self.initialized or not self.heading_known:
            return _result("mag.heading", False, 0.0)
        y, H, R = aiding.heading(self.kf, heading_rad, std_rad)
        ok, ratio = self.kf.update(y, H, R, gate_sd)
        self._count("mag.heading", ok, ratio)
        return _result("mag.heading", ok, ratio, y)

    def _check_pull_away(self, dt: float) -> None:
        """Release the standstill holds when the IMU shows the car moving (horizontal acceleration
        or yaw rate, 0.2 s running means) before the engine's standstill detector does."""
        x = self.kf.x
        C = self.kf.dcm()
        a = C @ np.asarray(self.kf.last_f_b)
        a[2] += earth.gravity_mps2(x.lat, x.h)
        k = min(dt / 0.2, 1.0)
        m = self._pull
        m[0] += k * (a[0] - m[0])
        m[1] += k * (a[1] - m[1])
        m[2] += k * (self.kf.last_omega_b[2] - m[2])
        if math.hypot(m[0], m[1]) > PULL_ACCEL_MPS2 or abs(m[2]) > PULL_YAW_RATE_RADPS:
            self._moving_veto = True
            self._release_holds()
            self._event("ins.moving", "standstill released: the IMU shows the car moving")

    def _release_holds(self) -> None:
        self.kf.flush_covariance()
        self._hold = None
        self._hold_yaw = None
        self.kf.hold_heading = False
        self.stationary = False

    def set_stationary(self, t: float, stationary: bool) -> None:
        if not stationary:
            if self.stationary or self._moving_veto:
                self._t_stop_end = t
            self._moving_veto = False
        elif not self.stationary and not self._moving_veto and t - self._t_stop_end > 3.0:
            self._zupt_n = 0  # a new stop (not a flicker of the detector right after one): settle first
        if self._moving_veto:
            return  # the engine still says stopped, the filter saw the car move: stay released
        if stationary and not self.stationary and self.initialized and self._speed_says_moving():
            # the detector fired, but the INS speed is far from zero for its own std, or the car
            # still brakes: a smooth IMU at constant speed or deceleration is quiet too (no GNSS
            # speed in an outage). No standstill yet; asked again every step, so a real stop starts
            # once the INS speed has come down and the deceleration has ended
            if not self._speed_veto:
                self._speed_veto = True
                self.counters["zvu.vetoed"] = self.counters.get("zvu.vetoed", 0) + 1
            return
        self._speed_veto = False
        if stationary and not self.stationary and self.initialized:
            self._pull = [0.0, 0.0, 0.0]
            x = self.kf.x
            self._hold = (x.lat, x.lon, x.h)
            self._hold_yaw = aiding.yaw_of(self.kf.dcm())
            self.kf.flush_covariance()
            self.kf.hold_heading = self.heading_known
            self.kf.hold_yaw = self._hold_yaw
            self._rate_sum = [0.0, 0.0, 0.0]
            self._rate_sq = [0.0, 0.0, 0.0]
            self._rate_dt = 0.0
            self._rate_n = 0
        elif not stationary:
            if self.stationary:
                self.kf.flush_covariance()
            self._hold = None
            self._hold_yaw = None
            self.kf.hold_heading = False
        super().set_stationary(t, stationary)

    def _speed_says_moving(self) -> bool:
        """The INS horizontal speed is above ``still_max_speed_mps`` and more than ``pseudo_gate_sd``
        standard deviations of its own variance along the direction of travel (the gate a settled
        stop's ZVU uses: that ZVU would be rejected as "moving" at once); or the
        INS accelerates horizontally (the pull-away limit, mean over the last 0.2 s): a car braking
        smoothly is as quiet for the detector as a stopped one, and a ZVU while it still decelerates
        turns the deceleration into tilt and accelerometer bias."""
        v = self.kf.x.v
        dv = self._vhist.change(self.t, 0.2, v)
        if math.hypot(float(dv[0]), float(dv[1])) > PULL_ACCEL_MPS2 * 0.2:
            return True
        sp2 = v[0] * v[0] + v[1] * v[1]
        if sp2 <= self.p.still_max_speed_mps**2:
            return False
        self.kf.flush_covariance()
        P = self.kf.P
        var = (v[0] * v[0] * P[IV, IV] + 2.0 * v[0] * v[1] * P[IV, IV + 1] + v[1] * v[1] * P[IV + 1, IV + 1]) / sp2
        return sp2 > self.p.pseudo_gate_sd**2 * (var + self.p.zupt_sigma_mps**2)

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        if not self.initialized:
            return
        kf = self.kf
        yaw = aiding.yaw_of(kf.dcm())
        d = wrap_pi(heading_rad - yaw)
        # rotate the attitude about the navigation-frame down axis
        kf.x.q = qnormalize(qmul(rotvec_to_quat(0.0, 0.0, d), kf.x.q))
        P = kf.P
        P[IA + 2, :] = 0.0
        P[:, IA + 2] = 0.0
        P[IA + 2, IA + 2] = std_rad * std_rad
        if self._hold_yaw is not None:
            self._hold_yaw = heading_rad
        self.heading_known = std_rad < HEADING_UNKNOWN_RAD
        self._event("ins.heading_reset", f"heading set to {math.degrees(heading_rad) % 360:.1f} deg (std {math.degrees(std_rad):.1f})")

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        if not self.initialized:
            return
        kf = self.kf
        x = kf.x
        C = kf.dcm()
        l_n = C @ np.asarray(self.p.antenna_lever_arm_m)
        lat, lon, h = math.radians(meas.lat_deg), math.radians(meas.lon_deg), meas.alt_m
        from navd.estimation.filters.ins.earth import geodetic_add_ned

        x.lat, x.lon, x.h = geodetic_add_ned(lat, lon, h, -l_n[0], -l_n[1], -l_n[2])
        if meas.vel_enu_mps is not None and np.all(np.isfinite(np.asarray(meas.vel_enu_mps)[:2])):
            ve = np.asarray(meas.vel_enu_mps, dtype=float)
            x.v = (float(ve[1]), float(ve[0]), -float(ve[2]) if math.isfinite(ve[2]) else x.v[2])
        P = kf.P
        P[IP:IV + 3, :] = 0.0
        P[:, IP:IV + 3] = 0.0
        std = np.asarray(meas.pos_std_enu_m, dtype=float)
        # the fix's error: its correlated share goes to the consider variance, the rest to P
        share = self.p.gnss_correlated_share
        white = max(1.0 - share, 0.01)
        P[IP:IP + 3, IP:IP + 3] = np.diag((white * std[1] ** 2, white * std[0] ** 2, white * std[2] ** 2))
        if share > 0.0:
            self._consider_h = share * 0.5 * (std[0] ** 2 + std[1] ** 2)
            self._consider_v = share * std[2] ** 2
            self._t_consider = self.t
        s = max(float(meas.vel_std_mps), self.p.gnss_vel_sigma_floor_mps)
        P[IV:IV + 3, IV:IV + 3] = np.eye(3) * s * s
        self._vhist.clear()  # the velocity jumped: no lag compensation across the reset
        self._event("ins.reset_to_gnss", "position and velocity set to the GNSS fix")

    def shift_time_offset(self, delta_s: float) -> None:
        """The engine now applies ``delta_s`` more IMU time offset to the fixes: the residual state keeps
        the same total (offset_applied + residual), its uncertainty is unchanged."""
        if self.p.time_offset_std_s > 0.0:
            x = self.kf.x
            x.time_offset -= float(delta_s)

    def time_offset_residual_s(self) -> float:
        return self.kf.x.time_offset if self.initialized else 0.0

    # ------------------------------------------------------------ outputs
    def vehicle_dcm(self) -> np.ndarray:
        """C_nv: the vehicle frame (body corrected by the estimated mounting) to NED."""
        x = self.kf.x
        return self.kf.dcm() @ aiding.mount_dcm(x.mount[0], x.mount[1]).T

    def _mount_rows(self) -> tuple[tuple[float, float, float], ...]:
        """C_vb of the residual mounting as python floats, cached until the mounting changes."""
        m = self.kf.x.mount
        key = (m[0], m[1])
        if key != self._mount_key:
            self._mount_key = key
            self._mount_c = nhc_fast.mount_rows(key[0], key[1])
        return self._mount_c

    def solution(self) -> NavSolution:
        kf = self.kf
        x = kf.x
        d = kf.P.diagonal().tolist()  # the variances (one call; the hot path reads several)
        lat, lon, h = math.degrees(x.lat), math.degrees(x.lon), x.h
        pos = self.setup.origin.to_enu(lat, lon, h) if self.initialized else np.zeros(3)
        c = kf.dcm_rows()
        m = self._mount_rows()
        # C_nv = C_nb C_vb^T: only the entries the Euler angles need
        c0, c1, c2 = c
        m0, m1, m2 = m
        n00 = c0[0] * m0[0] + c0[1] * m0[1] + c0[2] * m0[2]
        n10 = c1[0] * m0[0] + c1[1] * m0[1] + c1[2] * m0[2]
        n20 = c2[0] * m0[0] + c2[1] * m0[1] + c2[2] * m0[2]
        n21 = c2[0] * m1[0] + c2[1] * m1[1] + c2[2] * m1[2]
        n22 = c2[0] * m2[0] + c2[1] * m2[1] + c2[2] * m2[2]
        pitch = math.atan2(-n20, math.hypot(n21, n22))
        roll = math.atan2(n21, n22)
        yaw = math.atan2(n10, n00)
        # heading variance: d(yaw)/d(phi) of C_nb (aiding.heading_row) through the attitude block
        a, b, e = c0[0], c1[0], c2[0]
        den = a * a + b * b
        r0, r1, r2 = a * e / den, b * e / den, -(a * a + b * b) / den
        P = kf.P
        pa = P[IA:IA + 3, IA:IA + 3].tolist()
        hvar = (r0 * (pa[0][0] * r0 + pa[0][1] * r1 + pa[0][2] * r2)
                + r1 * (pa[1][0] * r0 + pa[1][1] * r1 + pa[1][2] * r2)
                + r2 * (pa[2][0] * r0 + pa[2][1] * r1 + pa[2][2] * r2)) + d[IM + 1]
        v = x.v
        return NavSolution(
            t=self.t,
            pos_enu_m=pos,
            vel_enu_mps=np.array((v[1], v[0], -v[2])),
            roll_rad=roll,
            pitch_rad=pitch,
            heading_rad=yaw % (2 * math.pi),
            pos_std_m=math.sqrt(max(0.5 * (d[IP] + d[IP + 1]), 0.0) + self._consider_h),
            vel_std_mps=math.sqrt(max(0.5 * (d[IV] + d[IV + 1]), 0.0)),
            heading_std_rad=math.sqrt(max(hvar, 0.0)),
            accel_bias_mps2=np.array(x.ba, dtype=float),
            gyro_bias_radps=np.array(x.bg, dtype=float),
            lat_deg=lat,
            lon_deg=lon,
            alt_m=h,
            distance_m=self.distance_m,
            extra=self._extra(d),
            # the body frame's (the IMU steps' frame): pitch_rad is the vehicle's, mounting-corrected
            body_pitch_rad=math.atan2(-c2[0], math.hypot(c2[1], c2[2])),
        )

    def extra(self) -> dict[str, float]:
        return self._extra(self.kf.P.diagonal().tolist())

    def _extra(self, d: list[float]) -> dict[str, float]:
        """The filter-specific outputs from the variances ``d`` (the diagonal of P)."""
        x = self.kf.x
        sg, sa = x.sg, x.sa
        lr = self.last_ratio
        return {
            "odo_scale": x.s_odo,
            "mount_pitch_deg": math.degrees(x.mount[0]),
            "mount_yaw_deg": math.degrees(x.mount[1]),
            "gyro_scale_ppm_x": sg[0] * 1e6,
            "gyro_scale_ppm_y": sg[1] * 1e6,
            "gyro_scale_ppm_z": sg[2] * 1e6,
            "accel_scale_ppm_x": sa[0] * 1e6,
            "accel_scale_ppm_y": sa[1] * 1e6,
            "accel_scale_ppm_z": sa[2] * 1e6,
            "alt_std_m": math.sqrt(max(d[IP + 2], 0.0) + self._consider_v),
            "gnss_consider_std_m": math.sqrt(self._consider_h),
            "gyro_bias_std_degph": math.degrees(math.sqrt(max(d[IBG + 2], 0.0))) * 3600.0,
            "accel_bias_std_mps2": math.sqrt(max(d[IBA + 2], 0.0)),
            "odo_scale_std": math.sqrt(max(d[ISO], 0.0)),
            "nhc_test_ratio": float(lr.get("nhc", 0.0)),
            "zero_rate_test_ratio": float(lr.get("zvu.rate", 0.0)),
            "mounting_aligned": 1.0 if self.mount_aligned else 0.0,
            "gnss_vel_delay_s": x.vel_delay,
            "gnss_vel_delay_std_s": math.sqrt(max(d[ID], 0.0)),
            "nhc_lever_z_m": x.lever_z,
            "nhc_lever_z_std_m": math.sqrt(max(d[IL], 0.0)),
            "nhc_lever_x_m": x.lever_x,
            "nhc_lever_x_std_m": math.sqrt(max(d[ILX], 0.0)),
            "imu_time_offset_residual_s": x.time_offset,
            "imu_time_offset_residual_std_s": math.sqrt(max(d[IT], 0.0)),
        }

    def diagnostics(self) -> dict[str, Any]:
        return {"test_ratios": dict(self.last_ratio), "counters": dict(self.counters), "updates": self.kf.n_updates, "states": NX}

