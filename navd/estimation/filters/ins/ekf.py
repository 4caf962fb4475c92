"""Error-state extended Kalman filter for the strapdown INS (closed loop).

Error state (28): position NED (m), velocity NED (m/s), attitude error phi
(rad, nav frame), gyro bias (rad/s), accel bias (m/s^2), gyro and accel
scale-factor errors (-), odometer scale-factor error (-), residual IMU-to-
vehicle mounting pitch and yaw (rad), lag of the GNSS velocity (s), height of
the IMU above the NHC / wheel reference point (m, the down part of the lever arm),
forward offset of the reference point from the IMU (m, the forward part of the lever arm),
IMU-to-GNSS time offset beyond the one the engine applies (s: the GNSS fixes are the truth at the
IMU time of their epoch minus it).

Conventions (one per state group, used consistently by F, H and feedback):
  position / velocity:  dx = estimate - true           (feedback: subtract)
  attitude:             C_est = (I - [phi x]) C_true    (feedback: q <- q(phi) * q)
  sensor errors, odometer scale, mounting, GNSS velocity lag, lever arm, time offset: dx = true - estimate
  (feedback: add)
The gyro bias and the scale factors are first-order Gauss-Markov in the covariance, the
accelerometer bias a capped random walk (InsEkf.__init__ says why); the
nominal values stay constant between updates (the error state is reset to
zero after each feedback), as in KF-GINS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.mechanization import Nominal, Vec3, compensate, mechanise
from navd.estimation.filters.ins.params import InsParams
from navd.estimation.filters.ins.rotations import qmul, qnormalize, quat_to_dcm, rotvec_to_quat

NX = 28
IP, IV, IA, IBG, IBA, ISG, ISA = 0, 3, 6, 9, 12, 15, 18
ISO = 21  # odometer scale
IM = 22  # mounting pitch, yaw (2)
ID = 24  # lag of the GNSS velocity (s)
IL = 25  # down part of the lever arm IMU -> NHC / wheel reference point, added to odo_lever_arm_m (m)
ILX = 26  # forward part of that lever arm, added to odo_lever_arm_m[0] (m)
IT = 27  # IMU-to-GNSS time offset beyond the engine's applied one (s)
LEVER_Z_MAX_M = 3.0  # the estimate is kept in +- this
LEVER_X_MAX_M = 5.0  # the forward estimate is kept in +- this
LEVER_Z_RW_M_SQRTS = 1e-4  # random walk of it (a constant of the installation)
VEL_DELAY_MAX_S = 0.5  # the lag estimate is kept in [0, this]
VEL_DELAY_RW_S_SQRTS = 1e-3  # random walk of the lag (receiver settings rarely change)
TIME_OFFSET_MAX_S = 1.0  # the time offset estimate is kept in +- this
TIME_OFFSET_RW_S_SQRTS = 1e-4  # random walk of it (clock drift between IMU and receiver time stamps)


_dot = np.dot


def skew(v: Vec3 | np.ndarray) -> np.ndarray:
    return np.array(((0.0, -v[2], v[1]), (v[2], 0.0, -v[0]), (-v[1], v[0], 0.0)))


def _inv_small(S: np.ndarray) -> np.ndarray:
    """S^-1 of a symmetric innovation covariance; closed form for the 1-3 rows of navd's updates."""
    m = S.shape[0]
    if m == 1:
        return 1.0 / S
    if m == 2:
        (a, b), (c, d) = S.tolist()
        det = a * d - b * c
        if det != 0.0 and math.isfinite(det):
            return np.array(((d / det, -b / det), (-c / det, a / det)))
    elif m == 3:
        (a, b, c), (d, e, f), (g, h, i) = S.tolist()
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
        det = a * A + b * B + c * C
        if det != 0.0 and math.isfinite(det):
            return np.array(((A, c * h - b * i, b * f - c * e),
                             (B, a * i - c * g, c * d - a * f),
                             (C, b * g - a * h, a * e - b * d))) / det
    return np.linalg.inv(S)  # (singular: LinAlgError, as np.linalg.solve)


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
        self._dcm_q: object = None  # the quaternion the cached DCM belongs to (identity check)
        self._dcm_c = np.eye(3)
        self._dcm_c.flags.writeable = False
        self._rows_q: object = None
        self._rows = quat_to_dcm((1.0, 0.0, 0.0, 0.0))
        self._qc = self._process_noise_density()
        # the densities add_process_noise scales by dt, as python floats (one multiply each, as numpy's)
        qc = self._qc
        self._q_diag = qc[self._q_diag_idx].tolist()
        self._q_blk = (qc[IA:IA + 3].tolist(), qc[IV:IV + 3].tolist())
        self._q_floor = (float(qc[IA]), float(qc[IV]))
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
        # the accelerometer bias error is a random walk (no decay; its density 2 sigma^2 / tau is the
        # Gauss-Markov in-run part's): the nominal bias is held between updates, so the error of the
        # turn-on part (accel_bias_init_sigma_mps2) does not revert to zero, and a decaying error
        # forgot it within tau (300 s) while pitch and this bias stay hard to tell apart, leaving a
        # wrong estimate from the first fixes after the start overconfident for the outages after it
        for i, tau in ((IBG, p.gyro_bias_tau_s), (ISG, p.gyro_scale_tau_s), (ISA, p.accel_scale_tau_s)):
            F[i:i + 3, i:i + 3] = -np.eye(3) / tau
        # flat positions of the entries transition() rewrites each interval, in its value order
        idx: list[int] = []
        for r0, c0, nr, nc in ((IP, IP, 2, 3), (IV, IV, 3, 3), (IV, IA, 3, 3), (IV, IBA, 3, 3), (IV, ISA, 3, 3),
                               (IA, IV, 3, 3), (IA, IA, 3, 3), (IA, IBG, 3, 3), (IA, ISG, 3, 3)):
            idx += [(r0 + i) * NX + c0 + j for i in range(nr) for j in range(nc)]
        idx += [(IV + 2) * NX + IP + 2, IA * NX + IP, (IA + 2) * NX + IP]
        self._f_idx = np.array(idx, dtype=np.intp)
        # flat positions of the process noise: the diagonal outside the attitude and velocity
        # blocks, then the full 3 x 3 attitude and velocity blocks (rotated per-axis noise)
        diag = [i * NX + i for i in range(NX) if not (IV <= i < IA + 3)]
        blk = [(r0 + i) * NX + r0 + j for r0 in (IA, IV) for i in range(3) for j in range(3)]
        self._q_diag_idx = np.array([i for i in range(NX) if not (IV <= i < IA + 3)], dtype=np.intp)
        self._q_idx = np.array(diag + blk, dtype=np.intp)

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
        q[IL] = LEVER_Z_RW_M_SQRTS**2 if p.nhc_lever_z_std_m > 0.0 else 0.0
        q[ILX] = LEVER_Z_RW_M_SQRTS**2 if p.nhc_lever_x_std_m > 0.0 else 0.0
        q[IT] = TIME_OFFSET_RW_S_SQRTS**2 if p.time_offset_std_s > 0.0 else 0.0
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
        f[IL] = (1e-3) ** 2 if self.p.nhc_lever_z_std_m > 0.0 else 0.0
        f[ILX] = (1e-3) ** 2 if self.p.nhc_lever_x_std_m > 0.0 else 0.0
        f[IT] = (1e-4) ** 2 if self.p.time_offset_std_s > 0.0 else 0.0
        return f

    def _variance_ceiling(self) -> np.ndarray:
        p = self.p
        c = np.zeros(NX)
        c[IP:IP + 3] = 1e10
        c[IV:IV + 3] = 1e4
        c[IA:IA + 3] = (math.pi / 2) ** 2
        c[IBG:IBG + 3] = p.gyro_bias_limit_radps**2
        # the accelerometer bias error walks (no decay): bounded by the spread of the bias itself,
        # turn-on and in-run parts (a day parked grew it to 0.24 m/s^2 otherwise)
        c[IBA:IBA + 3] = min(p.accel_bias_limit_mps2**2, p.accel_bias_init_sigma_mps2**2 + p.accel_bias_sigma_mps2**2)
        c[ISG:ISG + 3] = p.scale_limit**2
        c[ISA:ISA + 3] = p.scale_limit**2
        c[ISO] = 0.2**2
        c[IM:IM + 2] = (10 * math.pi / 180) ** 2
        c[ID] = VEL_DELAY_MAX_S**2
        c[IL] = LEVER_Z_MAX_M**2
        c[ILX] = LEVER_X_MAX_M**2
        c[IT] = TIME_OFFSET_MAX_S**2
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
        if self.p.nhc_lever_z_std_m <= 0.0:
            self.P[IL, :] = 0.0
            self.P[:, IL] = 0.0
        if self.p.nhc_lever_x_std_m <= 0.0:
            self.P[ILX, :] = 0.0
            self.P[:, ILX] = 0.0
        if self.p.time_offset_std_s <= 0.0:
            self.P[IT, :] = 0.0
            self.P[:, IT] = 0.0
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
        s[IL] = p.nhc_lever_z_std_m
        s[ILX] = p.nhc_lever_x_std_m
        s[IT] = p.time_offset_std_s
        return s

    # ------------------------------------------------------------ time update
    def predict(self, dth_raw: Sequence[float], dv_raw: Sequence[float], dt: float) -> None:
        """Mechanise one IMU interval (raw increments, body frame) and accumulate for the covariance."""
        if dt <= 0.0:
            return
        dth, dv = compensate(self.x, dth_raw, dv_raw, dt)
        # the DCM of the attitude at the interval start: usually cached already (transition, solution)
        mechanise(self.x, dth, dv, dt, c_nb=self._rows if self.x.q is self._rows_q else None)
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
        # np.dot: the same BLAS product as Phi @ P @ Phi.T (the same bits) without matmul's ufunc overhead
        self.P = self.add_process_noise(_dot(_dot(Phi, self.P), Phi.T), dt)

    def add_process_noise(self, P: np.ndarray, dt: float) -> np.ndarray:
        """Add the discrete process noise of an interval dt to P (in place) and return it.

        One scatter-add of python floats (the diagonal and the two rotated 3 x 3
        blocks): numpy's per-call cost, not the arithmetic, dominates at this size.
        """
        hold = self.hold_heading
        vals = [q * dt for q in self._q_diag]
        if self.p.adaptive_vibration and self._vib_dt > 0.0:
            # white-noise density per body axis from the step-to-step changes: sigma_step^2 * dt_step
            # (a change of two independent samples has twice the variance); never below the configured
            kd = 0.5 * self._vib_dt
            qa0, qv0 = self._q_floor
            vw, vf = self._vib_w, self._vib_f
            qa = (max(vw[0] * kd, qa0), max(vw[1] * kd, qa0), max(vw[2] * kd, qa0))
            qv = (max(vf[0] * kd, qv0), max(vf[1] * kd, qv0), max(vf[2] * kd, qv0))
            (a0, a1, a2), (b0, b1, b2), (e0, e1, e2) = self.dcm_rows()
            for q0, q1, q2 in (qa, qv):  # C diag(q) C^T dt (symmetric: six entries)
                x0, x1, x2 = a0 * q0, a1 * q1, a2 * q2
                y0, y1, y2 = b0 * q0, b1 * q1, b2 * q2
                z0, z1, z2 = e0 * q0, e1 * q1, e2 * q2
                s00 = (x0 * a0 + x1 * a1 + x2 * a2) * dt
                s01 = (x0 * b0 + x1 * b1 + x2 * b2) * dt
                s02 = (x0 * e0 + x1 * e1 + x2 * e2) * dt
                s11 = (y0 * b0 + y1 * b1 + y2 * b2) * dt
                s12 = (y0 * e0 + y1 * e1 + y2 * e2) * dt
                s22 = (z0 * e0 + z1 * e1 + z2 * e2) * dt
                vals += (s00, s01, s02, s01, s11, s12, s02, s12, s22)
        else:  # the configured densities, diagonal
            for q3 in self._q_blk:
                vals += (q3[0] * dt, 0.0, 0.0, 0.0, q3[1] * dt, 0.0, 0.0, 0.0, q3[2] * dt)
        if hold:  # no heading error growth at standstill: zero the attitude block's down row and column
            n = len(vals) - 18
            for k in (2, 5, 6, 7, 8):
                vals[n + k] = 0.0
        Pf = P.reshape(-1)
        Pf[self._q_idx] += vals
        return P

    def transition(self, w_b: Vec3, f_b: Vec3, dt: float) -> np.ndarray:
        """First-order discrete transition I + F dt of the error state."""
        F = self._F
        F.reshape(-1)[self._f_idx] = self._f_values(w_b, f_b)
        return self._I + F * dt

    def _f_values(self, w_b: Vec3, f_b: Vec3) -> list[float]:
        """The entries of F that change, as python floats in the order of ``_f_idx``; the constant
        ones were set once."""
        x = self.x
        lat, h = x.lat, x.h
        vn, ve, vd = x.v
        rm, rn = earth.radii(lat)
        rmh, rnh = rm + h, rn + h
        tl = math.tan(lat)
        sl, cl = math.sin(lat), math.cos(lat)
        W = earth.OMEGA_IE_RADPS
        wie0, wie2 = W * cl, -W * sl
        wen0, wen1, wen2 = ve / rnh, -vn / rmh, -ve * tl / rnh
        w0, w1, w2 = wie0 + wen0, wen1, wie2 + wen2
        c = self.dcm_rows()
        f0, f1, f2 = f_b
        fn0 = c[0][0] * f0 + c[0][1] * f1 + c[0][2] * f2
        fn1 = c[1][0] * f0 + c[1][1] * f1 + c[1][2] * f2
        fn2 = c[2][0] * f0 + c[2][1] * f1 + c[2][2] * f2
        g = earth.gravity_mps2(lat, h)
        k0, k1, k2 = 2 * wie0 + wen0, wen1, 2 * wie2 + wen2
        g0, g1, g2 = w_b
        c0, c1, c2 = c
        vals = [
            -vd / rmh, 0.0, vn / rmh, ve * tl / rnh, -(vd + vn * tl) / rnh, ve / rnh,
            0.0, k2, -k1, -k2, 0.0, k0, k1, -k0, 0.0,
            0.0, -fn2, fn1, fn2, 0.0, -fn0, -fn1, fn0, 0.0,
            c0[0], c0[1], c0[2], c1[0], c1[1], c1[2], c2[0], c2[1], c2[2],
            c0[0] * f0, c0[1] * f1, c0[2] * f2, c1[0] * f0, c1[1] * f1, c1[2] * f2, c2[0] * f0, c2[1] * f1, c2[2] * f2,
            0.0, 1.0 / rnh, 0.0, -1.0 / rmh, 0.0, 0.0, 0.0, -tl / rnh, 0.0,
            0.0, w2, -w1, -w2, 0.0, w0, w1, -w0, 0.0,
            -c0[0], -c0[1], -c0[2], -c1[0], -c1[1], -c1[2], -c2[0], -c2[1], -c2[2],
            -c0[0] * g0, -c0[1] * g1, -c0[2] * g2, -c1[0] * g0, -c1[1] * g1, -c1[2] * g2,
            -c2[0] * g0, -c2[1] * g1, -c2[2] * g2,
            2.0 * g / (math.sqrt(rm * rn) + h), -W * sl / rmh, -W * cl / rmh,
        ]
        return vals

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
        PHt = _dot(P, H.T)  # (np.dot: matmul's BLAS call, the same bits, less overhead)
        S = _dot(H, PHt) + R
        ratio = 0.0
        if gate_sd is not None:
            # y_i^2 / (gate^2 max(S_ii, floor^2)) in python floats (numpy's per-call cost dominates at 1-3 rows)
            g2, f2 = gate_sd * gate_sd, gate_floor * gate_floor
            yl = y.tolist()
            sd = S.diagonal().tolist()
            r = [yi * yi / (g2 * (si if not si < f2 else f2)) for yi, si in zip(yl, sd, strict=True)]
            ratio = max(r) if all(ri == ri for ri in r) else math.nan  # (a NaN wins, as np.max)
            if ratio > 1.0:
                if not per_row or min(r) > 1.0:
                    return False, ratio
                keep = np.array([ri <= 1.0 for ri in r])
                y, H, R = y[keep], H[keep], R[np.ix_(keep, keep)]
                PHt = PHt[:, keep]
                S = S[np.ix_(keep, keep)]
        K = _dot(PHt, _inv_small(S))
        dx = _dot(K, y)
        # Joseph form (I - KH) P (I - KH)^T + K R K^T expanded into rank-m terms (m = rows of H):
        # P - K (HP) - (PH^T) K^T + K (HPH^T + R) K^T, exact for any gain, without 25 x 25 products
        KA = _dot(K, PHt.T)
        P = P - KA
        P -= KA.T  # (in place: the same sums left to right, two temporaries fewer)
        P += _dot(_dot(K, S), K.T)
        self.P = self._condition(P)
        self.feedback(dx)
        self.n_updates += 1
        return True, ratio

    def _condition(self, P: np.ndarray) -> np.ndarray:
        """Symmetrise and keep the variances inside their floors and ceilings."""
        P = P + P.T
        P *= 0.5
        dv = P.diagonal()
        if not (dv < self._floor).any() and not (dv > self._ceil).any():  # the usual case: all inside
            return self._zero_disabled(P)
        d = dv.copy()
        low = d < self._floor
        if low.any():
            P[np.diag_indices(NX)] = np.where(low, self._floor, d)
            d = P.diagonal().copy()
        high = d > self._ceil
        if high.any():
            s = np.where(high, np.sqrt(self._ceil / np.maximum(d, 1e-300)), 1.0)
            P = P * s[:, None] * s[None, :]
        return self._zero_disabled(P)

    def _zero_disabled(self, P: np.ndarray) -> np.ndarray:
        """The rows and columns of the states switched off by the configuration stay zero."""
        if not self.p.estimate_mounting:
            P[IM:IM + 2, :] = 0.0
            P[:, IM:IM + 2] = 0.0
        if not self.p.estimate_gnss_vel_delay:
            P[ID, :] = 0.0
            P[:, ID] = 0.0
        if self.p.nhc_lever_z_std_m <= 0.0:
            P[IL, :] = 0.0
            P[:, IL] = 0.0
        if self.p.nhc_lever_x_std_m <= 0.0:
            P[ILX, :] = 0.0
            P[:, ILX] = 0.0
        if self.p.time_offset_std_s <= 0.0:
            P[IT, :] = 0.0
            P[:, IT] = 0.0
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
        # min(max(v, -l), l) written out (the same comparisons as the builtins, NaN passes as there)
        for arr, i0, lim in ((x.bg, IBG, lg), (x.ba, IBA, la), (x.sg, ISG, ls), (x.sa, ISA, ls)):
            lo = -lim
            for i in range(3):
                v = arr[i] + d[i0 + i]
                v = lo if lo > v else v
                arr[i] = lim if lim < v else v
        x.s_odo = min(max(x.s_odo + d[ISO], -0.2), 0.2)
        if p.estimate_gnss_vel_delay:
            x.vel_delay = min(max(x.vel_delay + d[ID], 0.0), VEL_DELAY_MAX_S)
        if p.nhc_lever_z_std_m > 0.0:
            x.lever_z = min(max(x.lever_z + d[IL], -LEVER_Z_MAX_M), LEVER_Z_MAX_M)
        if p.nhc_lever_x_std_m > 0.0:
            x.lever_x = min(max(x.lever_x + d[ILX], -LEVER_X_MAX_M), LEVER_X_MAX_M)
        if p.time_offset_std_s > 0.0:
            x.time_offset = min(max(x.time_offset + d[IT], -TIME_OFFSET_MAX_S), TIME_OFFSET_MAX_S)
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
        """C_nb (read-only; cached until the attitude changes)."""
        q = self.x.q
        if q is not self._dcm_q:
            c = np.array(quat_to_dcm(q))
            c.flags.writeable = False
            self._dcm_c = c
            self._dcm_q = q
        return self._dcm_c

    def dcm_rows(self) -> tuple[tuple[float, float, float], ...]:
        """C_nb as nested python floats (the hot path's form; cached until the attitude changes)."""
        q = self.x.q
        if q is not self._rows_q:
            self._rows = quat_to_dcm(q)
            self._rows_q = q
        return self._rows
