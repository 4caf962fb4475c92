"""Error-state extended Kalman filter for the strapdown INS (closed loop).

Error state (25): position NED (m), velocity NED (m/s), attitude error phi
(rad, nav frame), gyro bias (rad/s), accel bias (m/s^2), gyro and accel
scale-factor errors (-), odometer scale-factor error (-), residual IMU-to-
vehicle mounting pitch and yaw (rad), lag of the GNSS velocity (s).

Conventions (one per state group, used consistently by F, H and feedback):
  position / velocity:  dx = estimate - true           (feedback: subtract)
  attitude:             C_est = (I - [phi x]) C_true    (feedback: q <- q(phi) * q)
  sensor errors, odometer scale, mounting, GNSS velocity lag: dx = true - estimate (feedback: add)
Biases and scale factors are first-order Gauss-Markov in the covariance; the
nominal values stay constant between updates (the error state is reset to
zero after each feedback), as in KF-GINS.
"""

from __future__ import annotations

import math

import numpy as np

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.mechanization import Nominal, Vec3, compensate, mechanise
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import qmul, qnormalize, quat_to_dcm, rotvec_to_quat

NX = 25
IP, IV, IA, IBG, IBA, ISG, ISA = 0, 3, 6, 9, 12, 15, 18
ISO = 21  # odometer scale
IM = 22  # mounting pitch, yaw (2)
ID = 24  # lag of the GNSS velocity (s)
VEL_DELAY_MAX_S = 0.5  # the lag estimate is kept in [0, this]
VEL_DELAY_RW_S_SQRTS = 1e-3  # random walk of the lag (receiver settings rarely change)


def skew(v: Vec3 | np.ndarray) -> np.ndarray:
    return np.array(((0.0, -v[2], v[1]), (v[2], 0.0, -v[0]), (-v[1], v[0], 0.0)))


class InsEkf:
    """Nominal strapdown state + error covariance, with closed-loop feedback."""

    name = "ins"

    def __init__(self, params: InsParams) -> None:
        self.p = params
        self.x = Nominal()
        self.P = np.zeros((NX, NX))
        self._I = np.eye(NX)
        self._F = np.zeros((NX, NX))
        self._init_constant_blocks()
        self._qc = self._process_noise_density()
        self._floor = self._variance_floor()
        self._ceil = self._variance_ceiling()
        # covariance-propagation accumulator (mechanisation runs every sample)
        self._acc_dt = 0.0
        self._acc_dth = [0.0, 0.0, 0.0]
        self._acc_dv = [0.0, 0.0, 0.0]
        self.last_omega_b: Vec3 = (0.0, 0.0, 0.0)  # compensated rate, rad/s
        self.last_f_b: Vec3 = (0.0, 0.0, 0.0)  # compensated specific force, m/s^2
        self.n_updates = 0
        # adaptive vibration noise: running mean of squared step-to-step changes of the
        # compensated rate and specific force (per body axis)
        self._vib_w = [0.0, 0.0, 0.0]
        self._vib_f = [0.0, 0.0, 0.0]
        self._vib_dt = 0.0
        self._prev_wf: tuple[float, float, float, float, float, float] | None = None
        # at standstill the heading is held: no gyro integration into yaw, no heading error growth
        self.hold_heading = False
        self.hold_yaw = 0.0

    # ------------------------------------------------------------------ setup
    def _init_constant_blocks(self) -> None:
        F = self._F
        F[IP:IP + 3, IV:IV + 3] = np.eye(3)
        p = self.p
        for i, tau in ((IBG, p.gyro_bias_tau_s), (IBA, p.accel_bias_tau_s), (ISG, p.gyro_scale_tau_s), (ISA, p.accel_scale_tau_s)):
            F[i:i + 3, i:i + 3] = -np.eye(3) / tau

    def _process_noise_density(self) -> np.ndarray:
        p = self.p
        q = np.zeros(NX)
        q[IV:IV + 3] = (p.accel_vrw_mps_sqrts * p.noise_scale) ** 2
        q[IA:IA + 3] = (p.gyro_arw_rad_sqrts * p.noise_scale) ** 2
        q[IBG:IBG + 3] = 2.0 * p.gyro_bias_sigma_radps**2 / p.gyro_bias_tau_s
        q[IBA:IBA + 3] = 2.0 * p.accel_bias_sigma_mps2**2 / p.accel_bias_tau_s
        q[ISG:ISG + 3] = 2.0 * p.gyro_scale_sigma**2 / p.gyro_scale_tau_s
        q[ISA:ISA + 3] = 2.0 * p.accel_scale_sigma**2 / p.accel_scale_tau_s
        q[ISO] = p.odo_scale_rw_per_sqrts**2
        q[IM:IM + 2] = p.mount_rw_rad_sqrts**2 if p.estimate_mounting else 0.0
        q[ID] = VEL_DELAY_RW_S_SQRTS**2 if p.estimate_gnss_vel_delay else 0.0
        return q

    def _variance_floor(self) -> np.ndarray:
        f = np.zeros(NX)
        f[IP:IP + 3] = 1e-6
        f[IV:IV + 3] = 1e-8
        f[IA:IA + 3] = (1e-4 * math.pi / 180) ** 2
        f[IBG:IBG + 3] = (0.1 * math.pi / 180 / 3600) ** 2
        f[IBA:IBA + 3] = (1e-5) ** 2
        f[ISG:ISG + 3] = (1e-6) ** 2
        f[ISA:ISA + 3] = (1e-6) ** 2
        f[ISO] = (1e-5) ** 2
        f[IM:IM + 2] = (1e-4 * math.pi / 180) ** 2
        f[ID] = (1e-4) ** 2 if self.p.estimate_gnss_vel_delay else 0.0
        return f

    def _variance_ceiling(self) -> np.ndarray:
        p = self.p
        c = np.zeros(NX)
        c[IP:IP + 3] = 1e10
        c[IV:IV + 3] = 1e4
        c[IA:IA + 3] = (math.pi / 2) ** 2
        c[IBG:IBG + 3] = p.gyro_bias_limit_radps**2
        c[IBA:IBA + 3] = p.accel_bias_limit_mps2**2
        c[ISG:ISG + 3] = p.scale_limit**2
        c[ISA:ISA + 3] = p.scale_limit**2
        c[ISO] = 0.2**2
        c[IM:IM + 2] = (10 * math.pi / 180) ** 2
        c[ID] = VEL_DELAY_MAX_S**2
        return c

    def initialize(self, x: Nominal, sigmas: np.ndarray) -> None:
        """Start from nominal ``x`` with a diagonal covariance of the given 1-sigma values."""
        self.x = x
        self.P = np.diag(np.asarray(sigmas, dtype=float) ** 2)
        if not self.p.estimate_mounting:
            self.P[IM:IM + 2, :] = 0.0
            self.P[:, IM:IM + 2] = 0.0
        if not self.p.estimate_gnss_vel_delay:
            self.P[ID, :] = 0.0
            self.P[:, ID] = 0.0
        self._acc_dt = 0.0
        self._acc_dth = [0.0, 0.0, 0.0]
        self._acc_dv = [0.0, 0.0, 0.0]

    def default_sigmas(self, pos_m: float, vel_mps: float, level_rad: float, heading_rad: float, gyro_bias_radps: float | None = None) -> np.ndarray:
        p = self.p
        s = np.zeros(NX)
        s[IP:IP + 3] = pos_m
        s[IV:IV + 3] = vel_mps
        s[IA:IA + 2] = level_rad
        s[IA + 2] = heading_rad
        s[IBG:IBG + 3] = p.gyro_bias_init_sigma_radps if gyro_bias_radps is None else gyro_bias_radps
        s[IBA:IBA + 3] = p.accel_bias_init_sigma_mps2
        s[ISG:ISG + 3] = p.gyro_scale_sigma
        s[ISA:ISA + 3] = p.accel_scale_sigma
        s[ISO] = p.odo_scale_sigma
        s[IM:IM + 2] = p.mount_sigma_rad if p.estimate_mounting else 0.0
        s[ID] = p.gnss_vel_delay_std_s if p.estimate_gnss_vel_delay else 0.0
        return s

    # ------------------------------------------------------------ time update
    def predict(self, dth_raw: Vec3, dv_raw: Vec3, dt: float) -> None:
        """Mechanise one IMU interval (raw increments, body frame) and accumulate for the covariance."""
        if dt <= 0.0:
            return
        dth, dv = compensate(self.x, dth_raw, dv_raw, dt)
        mechanise(self.x, dth, dv, dt)
        if self.hold_heading:
            self._clamp_yaw()
        w0, w1, w2 = dth[0] / dt, dth[1] / dt, dth[2] / dt
        f0, f1, f2 = dv[0] / dt, dv[1] / dt, dv[2] / dt
        self.last_omega_b = (w0, w1, w2)
        self.last_f_b = (f0, f1, f2)
        if self.p.adaptive_vibration:
            pw = self._prev_wf
            if pw is not None and dt > 0.002:
                ka = math.exp(-dt / self.p.vibration_tau_s)
                kb = 1.0 - ka
                vw, vf = self._vib_w, self._vib_f
                vw[0] = ka * vw[0] + kb * (w0 - pw[0]) ** 2
                vw[1] = ka * vw[1] + kb * (w1 - pw[1]) ** 2
                vw[2] = ka * vw[2] + kb * (w2 - pw[2]) ** 2
                vf[0] = ka * vf[0] + kb * (f0 - pw[3]) ** 2
                vf[1] = ka * vf[1] + kb * (f1 - pw[4]) ** 2
                vf[2] = ka * vf[2] + kb * (f2 - pw[5]) ** 2
                self._vib_dt = ka * self._vib_dt + kb * dt
            if dt > 0.002:  # split intervals (GNSS epochs) are too short to tell noise
                self._prev_wf = (w0, w1, w2, f0, f1, f2)
        a, b = self._acc_dth, self._acc_dv
        a[0] += dth[0]
        a[1] += dth[1]
        a[2] += dth[2]
        b[0] += dv[0]
        b[1] += dv[1]
        b[2] += dv[2]
        self._acc_dt += dt
        if self._acc_dt >= self.p.cov_interval_s - 1e-9:
            self.flush_covariance()

    def flush_covariance(self) -> None:
        """Propagate P over the accumulated interval (call before every measurement update)."""
        dt = self._acc_dt
        if dt <= 0.0:
            return
        a, b = self._acc_dth, self._acc_dv
        w = (a[0] / dt, a[1] / dt, a[2] / dt)
        f = (b[0] / dt, b[1] / dt, b[2] / dt)
        self._acc_dt = 0.0
        self._acc_dth = [0.0, 0.0, 0.0]
        self._acc_dv = [0.0, 0.0, 0.0]
        Phi = self.transition(w, f, dt)
        if self.hold_heading:
            Phi[IA + 2, :] = 0.0
            Phi[IA + 2, IA + 2] = 1.0
        self.P = self.add_process_noise(Phi @ self.P @ Phi.T, dt)

    def add_process_noise(self, P: np.ndarray, dt: float) -> np.ndarray:
        """Add the discrete process noise of an interval dt to P (in place) and return it."""
        q = self._qc * dt
        if self.p.adaptive_vibration and self._vib_dt > 0.0:
            # white-noise density per body axis from the step-to-step changes: sigma_step^2 * dt_step
            # (a change of two independent samples has twice the variance); never below the configured
            C = self.dcm()
            kd = 0.5 * self._vib_dt
            qa = np.maximum(np.array(self._vib_w) * kd, self._qc[IA])
            qv = np.maximum(np.array(self._vib_f) * kd, self._qc[IV])
            q = q.copy()
            q[IA:IA + 3] = 0.0
            q[IV:IV + 3] = 0.0
            Qa = (C * qa) @ C.T * dt
            if self.hold_heading:
                Qa[2, :] = 0.0
                Qa[:, 2] = 0.0
            P[IA:IA + 3, IA:IA + 3] += Qa
            P[IV:IV + 3, IV:IV + 3] += (C * qv) @ C.T * dt
        if self.hold_heading:
            q = q.copy()
            q[IA + 2] = 0.0
        P[np.diag_indices(NX)] += q
        return P

    def transition(self, w_b: Vec3, f_b: Vec3, dt: float) -> np.ndarray:
        """First-order discrete transition I + F dt of the error state."""
        x = self.x
        F = self._F
        lat, h = x.lat, x.h
        vn, ve, vd = x.v
        rm, rn = earth.radii(lat)
        rmh, rnh = rm + h, rn + h
        tl = math.tan(lat)
        sl, cl = math.sin(lat), math.cos(lat)
        W = earth.OMEGA_IE_RADPS
        wie = (W * cl, 0.0, -W * sl)
        wen = (ve / rnh, -vn / rmh, -ve * tl / rnh)
        win = (wie[0] + wen[0], wie[1] + wen[1], wie[2] + wen[2])
        C = np.array(quat_to_dcm(x.q))
        fn = C @ f_b
        g = earth.gravity_mps2(lat, h)

        F[IP:IP + 3, IP:IP + 3] = ((-vd / rmh, 0.0, vn / rmh), (ve * tl / rnh, -(vd + vn * tl) / rnh, ve / rnh), (0.0, 0.0, 0.0))
        c2 = (2 * wie[0] + wen[0], 2 * wie[1] + wen[1], 2 * wie[2] + wen[2])
        F[IV:IV + 3, IV:IV + 3] = ((0.0, c2[2], -c2[1]), (-c2[2], 0.0, c2[0]), (c2[1], -c2[0], 0.0))
        F[IV + 2, IP + 2] = 2.0 * g / (math.sqrt(rm * rn) + h)
        F[IV:IV + 3, IA:IA + 3] = ((0.0, -fn[2], fn[1]), (fn[2], 0.0, -fn[0]), (-fn[1], fn[0], 0.0))
        F[IV:IV + 3, IBA:IBA + 3] = C
        F[IV:IV + 3, ISA:ISA + 3] = C * np.asarray(f_b)
        F[IA:IA + 3, IP] = (-W * sl / rmh, 0.0, -W * cl / rmh)
        F[IA:IA + 3, IV:IV + 3] = ((0.0, 1.0 / rnh, 0.0), (-1.0 / rmh, 0.0, 0.0), (0.0, -tl / rnh, 0.0))
        F[IA:IA + 3, IA:IA + 3] = ((0.0, win[2], -win[1]), (-win[2], 0.0, win[0]), (win[1], -win[0], 0.0))
        F[IA:IA + 3, IBG:IBG + 3] = -C
        F[IA:IA + 3, ISG:ISG + 3] = -C * np.asarray(w_b)
        return self._I + F * dt

    # ------------------------------------------------------ measurement update
    def update(self, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate_sd: float | None, per_row: bool = False,
               gate_floor: float = 0.0) -> tuple[bool, float]:
        """Joseph-form update with innovation y = predicted - measured; returns (accepted, test ratio).

        The test ratio is max_i y_i^2 / (gate^2 S_ii) (PX4 convention): > 1 rejects
        the measurement, or with ``per_row`` (independent pseudo-measurements) only
        the rows that fail.  ``gate_floor`` is a lower bound of the innovation std
        used for gating only (a pseudo-measurement that must still be able to pull a
        too-confident state).
        """
        self.flush_covariance()
        P = self.P
        PHt = P @ H.T
        S = H @ PHt + R
        ratio = 0.0
        if gate_sd is not None:
            r = y * y / (gate_sd * gate_sd * np.maximum(np.diag(S), gate_floor * gate_floor))
            ratio = float(np.max(r))
            if ratio > 1.0:
                if not per_row or bool(np.all(r > 1.0)):
                    return False, ratio
                keep = r <= 1.0
                y, H, R = y[keep], H[keep], R[np.ix_(keep, keep)]
                PHt = PHt[:, keep]
                S = S[np.ix_(keep, keep)]
        K = np.linalg.solve(S, PHt.T).T
        dx = K @ y
        IKH = self._I - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        self.P = self._condition(P)
        self.feedback(dx)
        self.n_updates += 1
        return True, ratio

    def _condition(self, P: np.ndarray) -> np.ndarray:
        """Symmetrise and keep the variances inside their floors and ceilings."""
        P = 0.5 * (P + P.T)
        d = np.diag(P).copy()
        low = d < self._floor
        if np.any(low):
            P[np.diag_indices(NX)] = np.where(low, self._floor, d)
            d = np.diag(P).copy()
        high = d > self._ceil
        if np.any(high):
            s = np.where(high, np.sqrt(self._ceil / np.maximum(d, 1e-300)), 1.0)
            P = P * s[:, None] * s[None, :]
        if not self.p.estimate_mounting:
            P[IM:IM + 2, :] = 0.0
            P[:, IM:IM + 2] = 0.0
        if not self.p.estimate_gnss_vel_delay:
            P[ID, :] = 0.0
            P[:, ID] = 0.0
        return P

    def feedback(self, dx: np.ndarray) -> None:
        """Apply the estimated error to the nominal state and reset the error to zero."""
        x = self.x
        d = dx.tolist()
        rm, rn = earth.radii(x.lat)
        x.lat -= d[0] / (rm + x.h)
        x.lon -= d[1] / ((rn + x.h) * math.cos(x.lat))
        x.h += d[2]
        x.v = (x.v[0] - d[3], x.v[1] - d[4], x.v[2] - d[5])
        x.q = qnormalize(qmul(rotvec_to_quat(d[6], d[7], d[8]), x.q))
        p = self.p
        lg, la, ls = p.gyro_bias_limit_radps, p.accel_bias_limit_mps2, p.scale_limit
        for i in range(3):
            x.bg[i] = min(max(x.bg[i] + d[IBG + i], -lg), lg)
            x.ba[i] = min(max(x.ba[i] + d[IBA + i], -la), la)
            x.sg[i] = min(max(x.sg[i] + d[ISG + i], -ls), ls)
            x.sa[i] = min(max(x.sa[i] + d[ISA + i], -ls), ls)
        x.s_odo = min(max(x.s_odo + d[ISO], -0.2), 0.2)
        if p.estimate_gnss_vel_delay:
            x.vel_delay = min(max(x.vel_delay + d[ID], 0.0), VEL_DELAY_MAX_S)
        if p.estimate_mounting and not self.hold_heading:  # (not observable at standstill)
            x.mount[0] += d[IM]
            x.mount[1] += d[IM + 1]
        if self.hold_heading:
            self._clamp_yaw()

    def _clamp_yaw(self) -> None:
        c = quat_to_dcm(self.x.q)
        d = self.hold_yaw - math.atan2(c[1][0], c[0][0])
        d = (d + math.pi) % (2.0 * math.pi) - math.pi
        self.x.q = qnormalize(qmul(rotvec_to_quat(0.0, 0.0, d), self.x.q))

    # ------------------------------------------------------------ accessors
    def dcm(self) -> np.ndarray:
        return np.array(quat_to_dcm(self.x.q))
