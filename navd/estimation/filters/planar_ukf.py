"""The 9-state UKF of the thesis (eqs 5.5-5.17), and a generic, numerically safe UKF core.

State (vehicle frame FRD; the thesis' lateral z is our y, its vertical y our z):

    x = [b_ax, b_ay, a_x, a_y, v_x, v_y, b_wz, w_z, psi]

Prediction at the filter rate (T = step dt, f = step-mean specific force, g = rate):

    b_ax' = beta1 b_ax;  b_ay' = beta2 b_ay;  b_wz' = beta3 b_wz
    a_x'  = f_x - b_ax;  a_y' = f_y - b_ay;   w_z' = g_z - b_wz
    v_x'  = v_x + T (a_x' + w_z' v_y);   v_y' = v_y + T (a_y' - w_z' v_x)
    psi'  = psi + T w_z'

(the ``w x v`` terms of the rotating vehicle frame are on by default,
``[ukf] rotating_frame``; the thesis' equations omit them: centripetal
acceleration then leaks into v_y in every turn).  The bias enters with a minus
sign (the thesis writes a plus: a sign convention of the bias state).
Measurement: GNSS velocity [v_N, v_E] = R(psi) [v_x, v_y] (``rotation``) or
sqrt(v_x^2 + v_y^2) (cos psi, sin psi) (``thesis``).  GNSS position goes to the
shared :class:`~navd.estimation.filters.planar.PositionShell`.

Numerical safety (:class:`UnscentedCore`): P is symmetrised after every step;
the Cholesky factor is taken with growing jitter (1e-12 .. 1e-6 of the mean
diagonal); if that still fails, P is re-initialised to its initial diagonal and a
``filter.reset`` event is raised - never an exception or NaN in the output.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from navd.estimation.base import (
    FilterParams,
    FilterSetup,
    GnssMeasurement,
    ImuStep,
    InitialState,
    NavFilter,
    NavSolution,
    SpeedMeasurement,
    UpdateResult,
    gate_test,
    register_filter,
)
from navd.estimation.filters.planar_shells import PositionShell
from navd.estimation.geo import wrap_pi


class UnscentedCore:
    """Merwe scaled sigma-point UKF, vectorised over sigma points (rows).

    ``angles``: state indices that are angles (wrap-aware mean and residual).
    """

    def __init__(self, n: int, alpha: float = 0.5, beta: float = 2.0, kappa: float = 0.0,
                 angles: tuple[int, ...] = ()) -> None:
        self.n = n
        lam = alpha * alpha * (n + kappa) - n
        self.c = n + lam
        self.Wm = np.full(2 * n + 1, 0.5 / self.c)
        self.Wc = self.Wm.copy()
        self.Wm[0] = lam / self.c
        self.Wc[0] = lam / self.c + (1.0 - alpha * alpha + beta)
        self.angles = list(angles)
        self.x = np.zeros(n)
        self.P = np.eye(n)
        self.P0 = np.eye(n)
        self.resets = 0
        self.on_reset: Callable[[str], None] | None = None

    def reinit(self, rows: tuple[int, ...] | None = None) -> None:
        """Hook after x/P were set from outside (the particle core resamples there)."""

    def _chol(self, P: np.ndarray) -> np.ndarray:
        try:  # fast path: P is kept symmetric by predict/update
            L = np.linalg.cholesky(self.c * P)
            if math.isfinite(float(L.sum())):
                return L
        except np.linalg.LinAlgError:
            pass
        P = 0.5 * (P + P.T)
        if np.all(np.isfinite(P)) and np.all(np.isfinite(self.x)):
            scale = max(float(np.mean(np.diag(P))), 1e-300)
            for jitter in (1e-12, 1e-9, 1e-6):
                try:
                    return np.linalg.cholesky(self.c * (P + np.eye(self.n) * (jitter * scale)))
                except np.linalg.LinAlgError:
                    continue
        self.x = np.where(np.isfinite(self.x), self.x, 0.0)
        self.resets += 1
        self.P = self.P0.copy()
        if self.on_reset is not None:
            self.on_reset("covariance not positive definite: re-initialised")
        return np.linalg.cholesky(self.c * self.P)

    def sigma_points(self) -> np.ndarray:
        # C order matters: BLAS takes other paths (other rounding) for transposed layouts
        L = self._chol(self.P)
        n, x = self.n, self.x
        S = np.empty((2 * n + 1, n))
        S[0] = x
        Lt = L.T
        np.add(x, Lt, out=S[1 : n + 1])
        np.subtract(x, Lt, out=S[n + 1 :])
        return S

    def _mean(self, S: np.ndarray, angles: list[int]) -> np.ndarray:
        m = self.Wm @ S
        for i in angles:
            m[i] = math.atan2(float(self.Wm @ np.sin(S[:, i])), float(self.Wm @ np.cos(S[:, i])))
        return m

    def _resid(self, S: np.ndarray, m: np.ndarray, angles: list[int]) -> np.ndarray:
        d = S - m
        for i in angles:
            d[:, i] = (d[:, i] + math.pi) % (2.0 * math.pi) - math.pi
        return d

    def predict(self, fx: Callable[[np.ndarray], np.ndarray], Q: np.ndarray) -> None:
        # _mean and _resid inlined (this runs at the filter rate; same operations)
        S = fx(self.sigma_points())
        Wm = self.Wm
        x = Wm @ S
        d = S - x
        for i in self.angles:
            col = S[:, i]
            xi = math.atan2(float(Wm @ np.sin(col)), float(Wm @ np.cos(col)))
            x[i] = xi
            d[:, i] = (col - xi + math.pi) % (2.0 * math.pi) - math.pi
        self.x = x
        P = (d.T * self.Wc) @ d
        P += Q
        P += P.T
        P *= 0.5
        self.P = P
        self._check()

    def update(self, hx: Callable[[np.ndarray], np.ndarray], z: np.ndarray, R: np.ndarray, kind: str,
               gate: float, z_angles: tuple[int, ...] = ()) -> UpdateResult:
        S = self.sigma_points()
        Z = hx(S)
        zl = list(z_angles)
        zp = self._mean(Z, zl)
        dz = self._resid(Z, zp, zl)
        dx = self._resid(S, self.x, self.angles)
        Sz = (dz.T * self.Wc) @ dz + R
        y = z - zp
        for i in zl:
            y[i] = wrap_pi(float(y[i]))
        res = gate_test(kind, y, Sz, gate)
        if not res.accepted:
            return res
        Pxz = (dx.T * self.Wc) @ dz
        K = np.linalg.solve(Sz.T, Pxz.T).T
        self.x = self.x + K @ y
        for i in self.angles:
            self.x[i] = wrap_pi(float(self.x[i]))
        P = self.P - K @ Sz @ K.T
        self.P = 0.5 * (P + P.T)
        self._check()
        return res

    def _check(self) -> None:
        dg = self.P.diagonal().tolist()  # python sum/min of 9 floats: cheaper than 3 numpy reductions
        if not math.isfinite(sum(dg) + sum(self.x.tolist())) or min(dg) < 0.0:
            self.resets += 1
            self.x = np.where(np.isfinite(self.x), self.x, 0.0)
            self.P = self.P0.copy()
            if self.on_reset is not None:
                self.on_reset("non-finite or negative covariance: re-initialised")


# state indices
BAX, BAY, AX, AY, VX, VY, BG, WZ, PSI = range(9)


@dataclass(frozen=True)
class UkfParams(FilterParams):
    """Parameters of the 9-state UKF (``[ukf]`` of the config and ``[fusion] gravity_compensation``)."""

    beta_accel_x: float  # damping factor of the forward accel bias per step
    beta_accel_y: float  # ... of the lateral accel bias
    beta_gyro: float  # ... of the gyro bias
    alpha: float  # sigma-point spread (Merwe)
    beta: float  # sigma-point beta (2 = Gaussian)
    kappa: float  # sigma-point kappa
    measurement_model: str  # "thesis" or "rotation" (see the module docstring)
    rotating_frame: bool  # add the w x v term of the rotating vehicle frame
    lateral_velocity_std_mps: float  # non-holonomic v_y = 0 pseudo-measurement std (0 = off), m/s
    gravity_compensation: bool  # remove gravity from f_x, f_y with the attitude KF's roll/pitch


class UkfFilter(NavFilter):
    """The thesis' 9-state UKF with the shared position shell.

    ``model`` are the UKF's parameters (the particle filter passes the ones inside its own)."""

    core: Any
    name = "ukf"

    def __init__(self, setup: FilterSetup, model: UkfParams) -> None:
        super().__init__(setup)
        p = model
        self.beta = np.array([p.beta_accel_x, p.beta_accel_y, p.beta_gyro])
        self.model = p.measurement_model
        self.rotating = p.rotating_frame
        self.nhc_std = p.lateral_velocity_std_mps
        self.core = UnscentedCore(9, p.alpha, p.beta, p.kappa, angles=(PSI,))
        self.core.on_reset = lambda d: self._event("filter.reset", "ukf: " + d)
        self.pos = PositionShell()
        self.t = 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.odo = 0.0
        self.f = np.zeros(3)
        self.w = np.zeros(3)
        self.dt = 1.0 / setup.rate_hz
        self.static_f = np.zeros(3)
        self.gyro_bias_xy = np.zeros(2)
        self.gravity_comp = p.gravity_compensation
        self._lin_cache: dict[tuple[float, bool], np.ndarray] = {}
        self._q_cache: dict[tuple[float, bool], np.ndarray] = {}

    # -- model
    def _lin(self, T: float, stationary: bool) -> np.ndarray:
        """Linear part of the transition as a matrix acting on row vectors (cached per dt)."""
        key = (T, stationary)
        M = self._lin_cache.get(key)
        if M is None:
            A = np.zeros((9, 9))  # column form: x' = A x + c
            A[BAX, BAX], A[BAY, BAY], A[BG, BG] = self.beta
            if not stationary:
                A[AX, BAX] = A[AY, BAY] = A[WZ, BG] = -1.0
                A[VX, BAX] = A[VY, BAY] = A[PSI, BG] = -T
            A[VX, VX] = A[VY, VY] = A[PSI, PSI] = 1.0
            M = A.T.copy()
            if len(self._lin_cache) > 64:
                self._lin_cache.clear()
            self._lin_cache[key] = M
        return M

    def _fx(self, S: np.ndarray) -> np.ndarray:
        T = self.dt
        out = S @ self._lin(T, self.stationary)
        if not self.stationary:
            f0, f1, _ = self.f.tolist()
            g2 = float(self.w[2])
            out += np.array((0.0, 0.0, f0, f1, T * f0, T * f1, 0.0, g2, T * g2))
            if self.rotating:  # w x v of the rotating vehicle frame (uses the predicted rate)
                tw = T * out[:, WZ]
                out[:, VX] += tw * S[:, VY]
                out[:, VY] -= tw * S[:, VX]
        return out

    def _Q(self, dt: float) -> np.ndarray:
        key = (dt, self.stationary)
        Q = self._q_cache.get(key)
        if Q is None:
            Q = self._make_q(dt)
            if len(self._q_cache) > 64:
                self._q_cache.clear()
            self._q_cache[key] = Q
        return Q

    def _make_q(self, dt: float) -> np.ndarray:
        n = self.setup.noise
        qa = n.accel_var_mean(dt)
        qg = n.gyro_var_mean(dt)
        Q = np.zeros((9, 9))
        qb = n.accel_bias_q(dt)
        Q[BAX, BAX] = Q[BAY, BAY] = qb
        Q[BG, BG] = n.gyro_bias_q(dt)
        for a, v in ((AX, VX), (AY, VY)):
            Q[a, a] = qa
            Q[a, v] = Q[v, a] = dt * qa
            Q[v, v] = dt * dt * qa
        Q[WZ, WZ] = qg
        Q[WZ, PSI] = Q[PSI, WZ] = dt * qg
        Q[PSI, PSI] = dt * dt * qg
        if self.stationary:  # held: accel/rate states are zero, heading is frozen
            Q[[AX, AY, WZ, PSI], :] = 0.0
            Q[:, [AX, AY, WZ, PSI]] = 0.0
            Q[AX, AX] = Q[AY, AY] = qa
            Q[WZ, WZ] = qg
        return Q

    def _h_vel(self, S: np.ndarray) -> np.ndarray:
        c, s = np.cos(S[:, PSI]), np.sin(S[:, PSI])
        if self.model == "thesis":
            sp = np.hypot(S[:, VX], S[:, VY])
            return np.stack([sp * c, sp * s], axis=1)
        # R(psi): forward/right -> north/east
        return np.stack([S[:, VX] * c - S[:, VY] * s, S[:, VX] * s + S[:, VY] * c], axis=1)

    # -- life cycle
    def initialize(self, init: InitialState) -> None:
        n = self.setup.noise
        self.t = init.t
        self.roll, self.pitch = init.roll_rad, init.pitch_rad
        self.static_f = np.array(init.static_f_mps2, float)
        self.gyro_bias_xy = np.array(init.gyro_bias_radps[:2], float)
        v = float(np.hypot(init.vel_enu_mps[0], init.vel_enu_mps[1]))
        if self.gravity_comp:  # static force minus gravity = the sensor bias; NavState reports it
            g = self.setup.gravity_mps2
            sp, cp = math.sin(init.pitch_rad), math.cos(init.pitch_rad)
            b0 = (self.static_f[0] - g * sp, self.static_f[1] + g * math.sin(init.roll_rad) * cp)
            self.static_f[:2] = 0.0
        else:
            b0 = (self.static_f[0], self.static_f[1])
        x = np.zeros(9)
        x[BAX], x[BAY] = b0
        x[VX] = v
        x[BG] = init.gyro_bias_radps[2]
        x[PSI] = wrap_pi(init.heading_rad)
        dt = self.dt
        ab = n.accel_bias_var()
        P0 = np.diag([
            ab, ab, n.accel_var_mean(dt) + ab, n.accel_var_mean(dt) + ab, init.vel_std_mps**2,
            init.vel_std_mps**2, max(n.gyro_bias_std**2, math.radians(0.05) ** 2),
            n.gyro_var_mean(dt) + math.radians(0.05) ** 2, init.heading_std_rad**2,
        ])
        self.core.x = x
        self.core.P = P0.copy()
        self.core.P0 = P0
        self.core.reinit()
        self.pos.init(init.pos_enu_m, init.pos_std_m)

    def predict(self, step: ImuStep) -> None:
        self.dt = step.dt
        self.t = step.t
        self.f = step.f_mps2
        if self.gravity_comp:
            g = self.setup.gravity_mps2
            sp, cp = math.sin(self.pitch), math.cos(self.pitch)
            self.f = np.array([step.f_mps2[0] - g * sp, step.f_mps2[1] + g * math.sin(self.roll) * cp,
                               step.f_mps2[2]])
        self.w = step.w_radps
        x0 = self.core.x
        vx0, vy0 = float(x0[VX]), float(x0[VY])
        self.core.predict(self._fx, self._Q(step.dt))
        x, P = self.core.x, self.core.P
        _, _, _, _, vx1, vy1, _, _, psi = x.tolist()
        vx, vy = 0.5 * (vx0 + vx1), 0.5 * (vy0 + vy1)
        # position moves along the velocity direction psi + atan(v_y / v_x), not just along psi
        v = math.hypot(vx, vy)
        course = psi + (math.atan2(vy, vx) if v > 0.2 else 0.0)
        self.pos.predict(v, float(P[VX, VX]), course, float(P[PSI, PSI]), step.dt, self.stationary)
        if not self.stationary:
            self.odo += abs(v) * step.dt

    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        out = [self.pos.update(meas, self.setup.lever_arm_m, float(self.core.x[PSI]))]
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            z = np.array([meas.vel_enu_mps[1], meas.vel_enu_mps[0]])  # north, east
            R = np.eye(2) * meas.vel_std_mps**2
            out.append(self.core.update(self._h_vel, z, R, "gnss.vel", meas.gate_sigma))
            if self.nhc_std > 0:
                out.append(self.core.update(lambda S: S[:, VY : VY + 1], np.zeros(1),
                                            np.array([[self.nhc_std**2]]), "nhc.lateral", 5.0))
        return out

    def update_speed(self, meas: SpeedMeasurement) -> UpdateResult:
        return self.core.update(lambda S: S[:, VX : VX + 1], np.array([meas.speed_mps]),
                                np.array([[meas.std_mps**2]]), "wheel.speed", meas.gate_sigma)

    def update_zero_velocity(self, t: float, std_mps: float) -> UpdateResult:
        return self.core.update(lambda S: S[:, VX : VY + 1], np.zeros(2), np.eye(2) * std_mps**2,
                                "zvu.velocity", 1e3)

    def update_zero_rate(self, t: float, std_radps: float) -> UpdateResult:
        # zero heading rate: the gyro reading is the bias: w_z(meas) - b = 0
        g = float(self.w[2])
        return self.core.update(lambda S: (g - S[:, BG])[:, None], np.zeros(1), np.array([[std_radps**2]]),
                                "zvu.rate", 5.0)

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        self.core.x[PSI] = wrap_pi(heading_rad)
        self.core.P[PSI, :] = 0.0
        self.core.P[:, PSI] = 0.0
        self.core.P[PSI, PSI] = std_rad**2
        self.core.reinit((PSI,))

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        self.pos.reset(meas)
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            x = self.core.x
            psi = float(x[PSI])
            ve, vn = float(meas.vel_enu_mps[0]), float(meas.vel_enu_mps[1])
            x[VX] = vn * math.cos(psi) + ve * math.sin(psi)
            x[VY] = -vn * math.sin(psi) + ve * math.cos(psi)
            for i in (VX, VY):
                self.core.P[i, :] = 0.0
                self.core.P[:, i] = 0.0
                self.core.P[i, i] = meas.vel_std_mps**2
            self.core.reinit((VX, VY))
        self._event("filter.reset", "position and velocity reset to GNSS")

    def set_attitude(self, roll_rad: float, pitch_rad: float) -> None:
        self.roll, self.pitch = roll_rad, pitch_rad

    def solution(self) -> NavSolution:
        # python floats (numpy scalar arithmetic gives the same IEEE results, slower)
        bax, bay, _, _, vx, vy, bg, _, psi = self.core.x.tolist()
        dg = self.core.P.diagonal().tolist()
        s, c = math.sin(psi), math.cos(psi)
        ve = vx * s + vy * c
        vn = vx * c - vy * s
        v2 = vx * vx + vy * vy
        p_psi = dg[PSI]
        vvar = 0.5 * (dg[VX] + dg[VY]) + 0.5 * v2 * p_psi
        sf0, sf1, _ = self.static_f.tolist()
        gb0, gb1 = self.gyro_bias_xy.tolist()
        pos = self.pos
        return NavSolution(
            t=self.t,
            pos_enu_m=np.array((pos.x[0], pos.x[1], pos.alt)),
            vel_enu_mps=np.array((ve, vn, 0.0)),
            roll_rad=self.roll,
            pitch_rad=self.pitch,
            heading_rad=psi,
            pos_std_m=pos.std,
            vel_std_mps=math.sqrt(max(vvar, 0.0)),
            heading_std_rad=math.sqrt(max(p_psi, 0.0)),
            accel_bias_mps2=np.array((bax - sf0, bay - sf1, 0.0)),
            gyro_bias_radps=np.array((gb0, gb1, bg)),
            distance_m=self.odo,
            extra={"v_x_mps": vx, "v_y_mps": vy, "covariance_resets": float(self.core.resets)},
        )


def _factory(setup: FilterSetup) -> NavFilter:
    return UkfFilter(setup, setup.params_as(UkfParams))


register_filter("ukf", _factory, UkfParams)

__all__ = ["UkfFilter", "UkfParams", "UnscentedCore"]
