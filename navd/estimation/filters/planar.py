"""The thesis' level-road filters: lkf, kpka, ikf, ekf, aekf (seed-brief section 6.1-6.5).

Each is a *longitudinal core* (speed and distance along the track from the
forward accelerometer and GNSS speed) inside two small shells that every
level-road filter shares, so that all of them give a full NavState:

* :class:`HeadingShell` - heading psi and vertical gyro bias, a 2-state KF:
  psi += (w_z - b) dt, updated with GNSS course above a speed threshold and
  with zero-heading-rate updates (the bias) while stopped.
* :class:`PositionShell` - local ENU east/north integrated from speed along
  heading, updated with GNSS position (with the antenna lever arm).

The cores differ exactly where the thesis' methods differ:

* ``lkf``  - linear KF on x = [d, v, b_a] (distance, speed, accel bias),
  fusing GNSS speed and the distance summed from GNSS positions.
* ``kpka`` - lkf + Kalman gain correction K' = K + diag(f) with
  f = A exp(-B (t - t_D)^2) after an acceleration change detected at t_D.
* ``ikf``  - lkf whose GNSS distance increments count only when the
  accelerometer activity exceeded gamma at the previous ``ikf_epochs`` epochs.
* ``ekf``  - closed-loop error-state EKF on [dd, dv, db, ds] with the
  accelerometer scale factor s (a = (f - b) / (1 + s)); errors are fed back
  into the nominal solution after every update and reset to zero.
* ``aekf`` - ekf with innovation-based adaptive R (and a bounded Q scale).
"""

from __future__ import annotations

import math
from collections import deque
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
    gate_test,
    register_filter,
)
from navd.estimation.geo import wrap_pi


def _joseph(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    A = np.eye(P.shape[0]) - K @ H
    P = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (P + P.T)


def kf_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray, kind: str, gate: float,
    angle_rows: tuple[int, ...] = (),
) -> tuple[np.ndarray, np.ndarray, UpdateResult, np.ndarray]:
    """Gated linear KF update (Joseph form); returns x, P, result and the gain (zeros if rejected)."""
    y = z - H @ x
    for i in angle_rows:
        y[i] = wrap_pi(float(y[i]))
    S = H @ P @ H.T + R
    res = gate_test(kind, y, S, gate)
    if not res.accepted:
        return x, P, res, np.zeros((P.shape[0], len(z)))
    K = np.linalg.solve(S.T, (P @ H.T).T).T
    return x + K @ y, _joseph(P, K, H, R), res, K


def _scalar_update(x: list[float], P: list[list[float]], h: int, y: float, r: float, kind: str,
                   gate: float) -> UpdateResult:
    """Gated scalar update of state component ``h`` on small python-float state/covariance
    (x, P modified in place; Joseph-equivalent symmetric form for the optimal gain)."""
    s = P[h][h] + r
    if not (s > 0.0 and math.isfinite(y)):
        return UpdateResult(kind, False, math.inf, math.inf, 1, (y,))
    ratio = y * y / (gate * gate * s)
    res = UpdateResult(kind, ratio <= 1.0, ratio, y * y / s, 1, (y,))
    if ratio > 1.0:
        return res
    n = len(x)
    k = [P[i][h] / s for i in range(n)]
    ph = [P[h][j] for j in range(n)]
    for i in range(n):
        x[i] += k[i] * y
        for j in range(n):
            P[i][j] -= k[i] * ph[j]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (P[i][j] + P[j][i])
            P[i][j] = P[j][i] = m
    return res


class HeadingShell:
    """x = [psi (rad, clockwise from north), b_gz (rad/s, vertical gyro bias)] (python floats)."""

    def __init__(self, noise: Any) -> None:
        self.noise = noise
        self.x = [0.0, 0.0]
        self.P = [[math.pi**2, 0.0], [0.0, noise.gyro_bias_std**2 + 1e-6]]
        self._q_dt = math.nan
        self._q = (0.0, 0.0)

    def init(self, psi: float, psi_std: float, bias: float) -> None:
        self.x = [wrap_pi(psi), float(bias)]
        self.P = [[psi_std**2, 0.0], [0.0, max(self.noise.gyro_bias_std**2, (0.05 * math.pi / 180) ** 2)]]

    def predict(self, w_z: float, dt: float, hold: bool) -> None:
        if hold:  # stationary: heading held (ZIHR keeps the bias learning)
            return
        psi, b = self.x
        self.x[0] = wrap_pi(psi + (w_z - b) * dt)
        P = self.P
        p00, p01, p11 = P[0][0], P[0][1], P[1][1]
        # F = [[1, -dt], [0, 1]]
        if dt != self._q_dt:  # noise terms cached per dt (the grid dt repeats)
            self._q_dt = dt
            self._q = (self.noise.gyro_var_mean(dt), self.noise.gyro_bias_q(dt))
        qg, qb = self._q
        n00 = p00 - 2.0 * dt * p01 + dt * dt * p11 + qg * dt * dt
        n01 = p01 - dt * p11
        P[0][0], P[0][1], P[1][0] = n00, n01, n01
        P[1][1] = p11 + qb

    def update_course(self, course: float, std: float, gate: float) -> UpdateResult:
        res = _scalar_update(self.x, self.P, 0, wrap_pi(course - self.x[0]), std * std, "gnss.course", gate)
        self.x[0] = wrap_pi(self.x[0])
        return res

    def update_zero_rate(self, w_z: float, std: float) -> UpdateResult:
        # zero heading rate: the gyro reading is pure bias (+ noise)
        return _scalar_update(self.x, self.P, 1, w_z - self.x[1], std * std, "zvu.rate", 5.0)


class PositionShell:
    """x = [east, north] (m, local ENU) integrated from speed along heading (python floats)."""

    def __init__(self) -> None:
        self.x = [0.0, 0.0]
        self.P = [[100.0, 0.0], [0.0, 100.0]]
        self.alt = 0.0
        self.alt_var = 100.0

    def init(self, pos: np.ndarray, std: float) -> None:
        self.x = [float(pos[0]), float(pos[1])]
        self.P = [[std * std, 0.0], [0.0, std * std]]
        self.alt = float(pos[2])
        self.alt_var = (2.0 * std) ** 2

    def predict(self, v: float, v_var: float, psi: float, psi_var: float, dt: float, hold: bool) -> None:
        if hold:
            return
        s, c = math.sin(psi), math.cos(psi)
        self.x[0] += v * dt * s
        self.x[1] += v * dt * c
        # The speed and heading errors are slowly varying, not white: their effect on position
        # adds up coherently.  So the along-track std grows by sigma_v dt and the cross-track std
        # by |v| sigma_psi dt (full correlation, conservative), keeping the along/cross correlation.
        P = self.P
        p00, p01, p11 = P[0][0], P[0][1], P[1][1]
        p_aa = s * s * p00 + 2 * s * c * p01 + c * c * p11  # along (s, c)
        p_cc = c * c * p00 - 2 * s * c * p01 + s * s * p11  # cross (c, -s)
        p_ac = s * c * p00 + (c * c - s * s) * p01 - s * c * p11
        sa0, sc0 = math.sqrt(max(p_aa, 0.0)), math.sqrt(max(p_cc, 0.0))
        rho = p_ac / (sa0 * sc0) if sa0 > 0 and sc0 > 0 else 0.0
        sa = sa0 + math.sqrt(v_var) * dt
        sc = sc0 + abs(v) * math.sqrt(psi_var) * dt
        q = 0.01 * dt
        a_, c_, x_ = sa * sa + q, sc * sc + q, rho * sa * sc
        P[0][0] = s * s * a_ + c * c * c_ + 2 * s * c * x_
        P[1][1] = c * c * a_ + s * s * c_ - 2 * s * c * x_
        P[0][1] = P[1][0] = s * c * a_ - s * c * c_ + (c * c - s * s) * x_
        self.alt_var += 0.01 * dt

    @property
    def std(self) -> float:
        return math.sqrt(0.5 * (self.P[0][0] + self.P[1][1]))

    def update(self, meas: GnssMeasurement, lever: np.ndarray, psi: float) -> UpdateResult:
        s, c = math.sin(psi), math.cos(psi)
        # antenna = position + R(psi) (forward, right)
        le, ln = float(lever[0] * s + lever[1] * c), float(lever[0] * c - lever[1] * s)
        y0 = float(meas.pos_enu_m[0]) - le - self.x[0]
        y1 = float(meas.pos_enu_m[1]) - ln - self.x[1]
        r0, r1 = float(meas.pos_std_enu_m[0]) ** 2, float(meas.pos_std_enu_m[1]) ** 2
        P = self.P
        S = np.array([[P[0][0] + r0, P[0][1]], [P[1][0], P[1][1] + r1]])
        res = gate_test("gnss.pos", np.array([y0, y1]), S, meas.gate_sigma)
        if not res.accepted:
            return res
        # R diagonal: two sequential scalar updates equal the joint update
        _scalar_update(self.x, P, 0, y0, r0, "gnss.pos", 1e9)
        _scalar_update(self.x, P, 1, float(meas.pos_enu_m[1]) - ln - self.x[1], r1, "gnss.pos", 1e9)
        if math.isfinite(meas.pos_enu_m[2]):
            r = float(meas.pos_std_enu_m[2]) ** 2
            k = self.alt_var / (self.alt_var + r)
            self.alt += k * (float(meas.pos_enu_m[2]) + float(lever[2]) - self.alt)
            self.alt_var *= 1.0 - k
        return res

    def reset(self, meas: GnssMeasurement) -> None:
        self.init(meas.pos_enu_m, float(np.max(meas.pos_std_enu_m[:2])))


# --------------------------------------------------------------------------------------------
# Longitudinal cores
# --------------------------------------------------------------------------------------------


def _propagate3(P: list[list[float]], dt: float, a2: float, b2: float) -> list[list[float]]:
    """F P F' for F = [[1, dt, a2], [0, 1, b2], [0, 0, 1]] and symmetric P, in python floats
    (unrolled: ~5x cheaper than numpy at this size); the result is exactly symmetric."""
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P
    m00 = p00 + dt * p01 + a2 * p02  # M = F P, the entries F P F' needs
    m01 = p01 + dt * p11 + a2 * p12
    m02 = p02 + dt * p12 + a2 * p22
    m11 = p11 + b2 * p12
    m12 = p12 + b2 * p22
    n00 = m00 + dt * m01 + a2 * m02
    n01 = m01 + b2 * m02
    n11 = m11 + b2 * m12
    return [[n00, n01, m02], [n01, n11, m12], [m02, m12, p22]]


def _propagate4(P: list[list[float]], dt: float, a2: float, a3: float, b2: float, b3: float) -> list[list[float]]:
    """F P F' for F = [[1, dt, a2, a3], [0, 1, b2, b3], [0, 0, 1, 0], [0, 0, 0, 1]], symmetric P."""
    (p00, p01, p02, p03), (_, p11, p12, p13), (_, _, p22, p23), (_, _, _, p33) = P
    m00 = p00 + dt * p01 + a2 * p02 + a3 * p03
    m01 = p01 + dt * p11 + a2 * p12 + a3 * p13
    m02 = p02 + dt * p12 + a2 * p22 + a3 * p23
    m03 = p03 + dt * p13 + a2 * p23 + a3 * p33
    m11 = p11 + b2 * p12 + b3 * p13
    m12 = p12 + b2 * p22 + b3 * p23
    m13 = p13 + b2 * p23 + b3 * p33
    n00 = m00 + dt * m01 + a2 * m02 + a3 * m03
    n01 = m01 + b2 * m02 + b3 * m03
    n11 = m11 + b2 * m12 + b3 * m13
    return [[n00, n01, m02, m03], [n01, n11, m12, m13], [m02, m12, p22, p23], [m03, m13, p23, p33]]


class _DistanceSpeedCore:
    """State [d (m), v (m/s), b (m/s^2), ...] and covariance kept as python floats (``_s``, ``_P``: the
    per-step prediction is cheaper so), with the accessors every 1-D core shares."""

    _s: list[float]
    _P: list[list[float]]

    @property
    def P(self) -> np.ndarray:
        return np.array(self._P)

    @P.setter
    def P(self, v: np.ndarray) -> None:
        self._P = np.asarray(v, float).tolist()

    def _set_state(self, v: np.ndarray) -> None:
        self._s = [float(e) for e in np.asarray(v, float).ravel()]

    def reset_speed(self, v: float, v_std: float) -> None:
        """Speed set (after a reset to GNSS); distance and bias kept, their correlations dropped."""
        self._s[1] = float(v)
        P = self._P
        for i in range(len(P)):
            P[1][i] = P[i][1] = 0.0
        P[1][1] = v_std**2

    @property
    def speed(self) -> float:
        return self._s[1]

    @property
    def speed_var(self) -> float:
        return self._P[1][1]

    @property
    def distance(self) -> float:
        return self._s[0]

    @property
    def bias(self) -> float:
        return self._s[2]


class LkfCore(_DistanceSpeedCore):
    """Linear KF, x = [d (m), v (m/s), b (m/s^2)], input forward specific force f: a = f - b.

    ``x`` and ``P`` are numpy views of ``_s`` and ``_P`` for tests and studies (get: a copy; set: converts)."""

    kind = "lkf"

    def __init__(self, noise: Any, params: Any) -> None:
        self.noise = noise
        self.params = params
        self._s = [0.0, 0.0, 0.0]
        self._P = np.diag([1.0, 1.0, noise.accel_bias_var()]).tolist()
        self.t = 0.0
        self.a = 0.0
        self._q_dt = math.nan
        self._q = (0.0, 0.0)

    @property
    def x(self) -> np.ndarray:
        return np.array(self._s)

    @x.setter
    def x(self, v: np.ndarray) -> None:
        self._set_state(v)

    def init(self, v: float, v_std: float, b: float) -> None:
        self._s = [0.0, float(v), float(b)]
        self._P = np.diag([0.01, v_std**2, self.noise.accel_bias_var()]).tolist()

    def _noise_terms(self, dt: float) -> tuple[float, float]:
        """(accel variance of the step mean, bias variance per step) for dt (cached: dt repeats)."""
        if dt != self._q_dt:
            self._q_dt = dt
            self._q = (self.noise.accel_var_mean(dt), self.noise.accel_bias_q(dt))
        return self._q

    def predict(self, t: float, dt: float, f: float) -> None:
        self.t = t
        d, v, b = self._s
        a = f - b
        self.a = a
        self._s = [d + v * dt + 0.5 * a * dt * dt, v + a * dt, b]
        h = 0.5 * dt * dt
        P = _propagate3(self._P, dt, -h, -dt)
        q, qb = self._noise_terms(dt)
        # Q = q G G' with G = [dt^2 / 2, dt, 0]; plus the bias random walk
        P[0][0] += q * h * h
        q01 = q * h * dt
        P[0][1] += q01
        P[1][0] += q01
        P[1][1] += q * dt * dt
        P[2][2] += qb
        self._P = P

    def gain_correction(self, t: float) -> float:
        return 0.0

    def _update(self, z: float, row: int, r: float, kind: str, gate: float) -> UpdateResult:
        x, P = np.array(self._s), np.array(self._P)  # updates are rare (<= 5 Hz): numpy here
        H = np.zeros((1, 3))
        H[0, row] = 1.0
        y = np.array([z - x[row]])
        S = H @ P @ H.T + r
        res = gate_test(kind, y, S, gate)
        if not res.accepted:
            return res
        K = (P @ H.T) / S[0, 0]
        f = self.gain_correction(self.t)
        if f:
            K[row, 0] += f  # KPKA: K' = K + diag(f) on the measured state
        self._s = (x + (K @ y)).tolist()
        self._P = _joseph(P, K, H, np.array([[r]])).tolist()
        return res

    def update_speed(self, z: float, r: float, kind: str, gate: float) -> UpdateResult:
        return self._update(z, 1, r, kind, gate)

    def update_distance(self, z: float, r: float, gate: float) -> UpdateResult:
        return self._update(z, 0, r, "gnss.distance", gate)

    def extra(self) -> dict[str, float]:
        return {}


def kpka_gain(t: float, t_d: float | None, a: float, b: float) -> float:
    """KPKA gain correction f(t) = A exp(-B (t - t_D)^2) (0 before any detection)."""
    if t_d is None:
        return 0.0
    return a * math.exp(-b * (t - t_d) ** 2)


class AccelChangeDetector:
    """Marks t_D when the 1 s mean forward acceleration differs from the previous 1 s mean by > threshold."""

    def __init__(self, rate_hz: float, threshold_mps2: float, refractory_s: float = 2.0) -> None:
        self.n = max(2, int(round(rate_hz)))
        self.buf: deque[float] = deque(maxlen=2 * self.n)
        self.threshold = threshold_mps2
        self.refractory_s = refractory_s
        self.t_d: float | None = None

    def push(self, t: float, a: float) -> bool:
        self.buf.append(a)
        if len(self.buf) < 2 * self.n:
            return False
        vals = list(self.buf)
        change = abs(sum(vals[self.n :]) - sum(vals[: self.n])) / self.n
        if change > self.threshold and (self.t_d is None or t - self.t_d > self.refractory_s):
            self.t_d = t  # the detection moment is t_D of eq. 5.2
            return True
        return False


class KpkaCore(LkfCore):
    kind = "kpka"

    def __init__(self, noise: Any, params: Any, rate_hz: float) -> None:
        super().__init__(noise, params)
        self.detector = AccelChangeDetector(rate_hz, params.kpka_detect_mps2)

    def predict(self, t: float, dt: float, f: float) -> None:
        super().predict(t, dt, f)
        self.detector.push(t, self.a)

    def gain_correction(self, t: float) -> float:
        return kpka_gain(t, self.detector.t_d, self.params.kpka_a, self.params.kpka_b_per_s2)

    def extra(self) -> dict[str, float]:
        return {"kpka_t_d": self.detector.t_d if self.detector.t_d is not None else -1.0}


class IkfDistanceRule:
    """IKF (eqs 5.3-5.4): a GNSS distance increment counts only if the accelerometer activity
    exceeded gamma at each of the previous ``epochs`` GNSS epochs (activity = RMS of the
    bias-corrected forward acceleration over the epoch).  Kills GPS jitter at standstill."""

    def __init__(self, gamma: float, epochs: int) -> None:
        self.gamma = gamma
        self.history: deque[float] = deque(maxlen=epochs)
        self.acc_sum = 0.0
        self.acc_n = 0
        self.distance = 0.0
        self.last_pos: np.ndarray | None = None

    def accumulate(self, a: float) -> None:
        self.acc_sum += a * a
        self.acc_n += 1

    def epoch(self, pos_en: np.ndarray) -> float:
        """Close one GNSS epoch at position pos_en; returns the IKF distance."""
        activity = math.sqrt(self.acc_sum / self.acc_n) if self.acc_n else 0.0
        self.acc_sum, self.acc_n = 0.0, 0
        self.history.append(activity)
        if self.last_pos is not None:
            inc = float(np.hypot(*(pos_en - self.last_pos)))
            full = len(self.history) == self.history.maxlen
            if full and all(h > self.gamma for h in self.history):
                self.distance += inc
        self.last_pos = np.array(pos_en, float)
        return self.distance


class EkfCore(_DistanceSpeedCore):
    """Closed-loop EKF.  Nominal [d, v, b, s]; error state [dd, dv, db, ds] reset after each update.

    ``nom`` / ``P`` are numpy views of ``_s`` and ``_P``."""

    kind = "ekf"

    def __init__(self, noise: Any, params: Any) -> None:
        self.noise = noise
        self.params = params
        self._s = [0.0, 0.0, 0.0, 0.0]  # d, v, b, s
        self._P = np.diag([1.0, 1.0, noise.accel_bias_var(), params.scale_factor_std**2 + 1e-12]).tolist()
        self.a = 0.0
        self.t = 0.0
        self.q_scale = 1.0
        self._q_dt = math.nan
        self._q = (0.0, 0.0, 0.0)

    @property
    def nom(self) -> np.ndarray:
        return np.array(self._s)

    @nom.setter
    def nom(self, v: np.ndarray) -> None:
        self._set_state(v)

    def init(self, v: float, v_std: float, b: float) -> None:
        self._s = [0.0, float(v), float(b), 0.0]
        self._P = np.diag([0.01, v_std**2, self.noise.accel_bias_var(),
                           self.params.scale_factor_std**2 + 1e-12]).tolist()


    def _noise_terms(self, dt: float) -> tuple[float, float, float]:
        """(accel variance of the step mean, bias and scale-factor variance per step), cached per dt."""
        if dt != self._q_dt:
            self._q_dt = dt
            sf = self.params.scale_factor_std
            self._q = (self.noise.accel_var_mean(dt), self.noise.accel_bias_q(dt),
                       sf * sf * (1.0 - math.exp(-2.0 * dt / self.params.scale_factor_tau_s)))
        return self._q

    def predict(self, t: float, dt: float, f: float) -> None:
        self.t = t
        d, v, b, s = self._s
        a = (f - b) / (1.0 + s)
        self.a = a
        self._s = [d + v * dt + 0.5 * a * dt * dt, v + a * dt, b, s]
        k = dt / (1.0 + s)
        P = _propagate4(self._P, dt, -0.5 * dt * k, -0.5 * dt * k * a, -k, -k * a)
        qa, qb, qs = self._noise_terms(dt)
        q = qa * self.q_scale
        # Q = q G G' with G = [dt^2 / 2, dt, 0, 0]; plus the bias and scale-factor random walks
        h = 0.5 * dt * dt
        P[0][0] += q * h * h
        q01 = q * h * dt
        P[0][1] += q01
        P[1][0] += q01
        P[1][1] += q * dt * dt
        P[2][2] += qb
        P[3][3] += qs
        self._P = P

    def _r(self, kind: str, r: float) -> float:
        return r

    def _adapt(self, kind: str, y: float, hph: float, r: float) -> None:
        pass

    def update_speed(self, z: float, r_nom: float, kind: str, gate: float) -> UpdateResult:
        nom, P = np.array(self._s), np.array(self._P)  # updates are rare (<= 5 Hz): numpy here
        H = np.array([[0.0, 1.0, 0.0, 0.0]])
        y = np.array([z - nom[1]])
        hph = float(P[1, 1])
        r = self._r(kind, r_nom)
        res = gate_test(kind, y, np.array([[hph + r]]), gate)
        self._adapt(kind, float(y[0]), hph, r_nom)
        if not res.accepted:
            return res
        K = (P @ H.T) / (hph + r)
        dx = (K @ y).ravel()
        self._s = (nom + dx).tolist()  # closed loop: feed back, error state is zero again
        self._P = _joseph(P, K, H, np.array([[r]])).tolist()
        return res

    def update_distance(self, z: float, r: float, gate: float) -> UpdateResult:
        return UpdateResult("gnss.distance", False, 0.0)

    def extra(self) -> dict[str, float]:
        return {"accel_scale_factor": self._s[3], "accel_scale_factor_std": math.sqrt(self._P[3][3])}


class AekfCore(EkfCore):
    """Innovation-based adaptive EKF: R_hat = mean(y^2) - H P H' over a window, bounded to
    [R_nominal, r_scale_max R_nominal]; the accel process noise is scaled by the windowed
    normalised innovation, bounded to [1, q_scale_max]."""

    kind = "aekf"

    def __init__(self, noise: Any, params: Any) -> None:
        super().__init__(noise, params)
        self.windows: dict[str, deque[tuple[float, float, float]]] = {}
        self.r_scale: dict[str, float] = {}

    def _r(self, kind: str, r: float) -> float:
        return r * self.r_scale.get(kind, 1.0)

    def _adapt(self, kind: str, y: float, hph: float, r_nom: float) -> None:
        w = self.windows.setdefault(kind, deque(maxlen=self.params.aekf_window))
        w.append((y * y, hph, r_nom))
        if len(w) < w.maxlen:  # type: ignore[operator]
            return
        c = sum(e[0] for e in w) / len(w)
        hph_m = sum(e[1] for e in w) / len(w)
        r_m = sum(e[2] for e in w) / len(w)
        r_hat = c - hph_m
        self.r_scale[kind] = min(max(r_hat / r_m, 1.0), self.params.aekf_r_scale_max)
        if kind == "gnss.speed":
            nis = c / (hph_m + r_m * self.r_scale[kind])
            self.q_scale = min(max(nis, 1.0), self.params.aekf_q_scale_max)

    def extra(self) -> dict[str, float]:
        e = super().extra()
        e["r_scale_gnss_speed"] = self.r_scale.get("gnss.speed", 1.0)
        e["q_scale"] = self.q_scale
        return e


# --------------------------------------------------------------------------------------------
# The filter: core + shells
# --------------------------------------------------------------------------------------------


class PlanarFilter(NavFilter):
    """Level-road filter = longitudinal core + heading shell + position shell."""

    name = "planar"

    def __init__(self, setup: FilterSetup, core: Any) -> None:
        super().__init__(setup)
        self.core = core
        self.heading = HeadingShell(setup.noise)
        self.pos = PositionShell()
        cfg = setup.config
        self.align = cfg.alignment if cfg is not None else None
        self.lkf_params = cfg.lkf if cfg is not None else None
        self.t = 0.0
        self.roll = 0.0
        self.pitch = 0.0
        self.w_z = 0.0
        self.f_x = 0.0
        self.odo = 0.0
        self.gnss_dist: float | None = None
        self.dist_offset = 0.0
        self.last_gnss_en: np.ndarray | None = None
        self.ikf: IkfDistanceRule | None = None
        self.static_f = np.zeros(3)
        self.gyro_bias_xy = np.zeros(2)
        self.gravity_comp = bool(cfg.fusion.gravity_compensation) if cfg is not None else False

    # -- life cycle
    def initialize(self, init: InitialState) -> None:
        self.t = init.t
        self.roll, self.pitch = init.roll_rad, init.pitch_rad
        v = float(np.hypot(init.vel_enu_mps[0], init.vel_enu_mps[1]))
        # level-road model: the static forward specific force (tilt + bias) is the initial bias
        self.static_f = np.array(init.static_f_mps2, float)
        if self.gravity_comp:  # the static forward force minus gravity along x is the sensor bias
            self.static_f[0] -= self.setup.gravity_mps2 * math.sin(init.pitch_rad)
        self.core.init(v, init.vel_std_mps, float(self.static_f[0]))
        self.static_f[0] = 0.0 if self.gravity_comp else self.static_f[0]
        self.heading.init(init.heading_rad, init.heading_std_rad, float(init.gyro_bias_radps[2]))
        self.gyro_bias_xy = np.array(init.gyro_bias_radps[:2], float)
        self.pos.init(init.pos_enu_m, init.pos_std_m)
        self.last_gnss_en = np.array(init.pos_enu_m[:2], float)
        self.gnss_dist = 0.0

    def predict(self, step: ImuStep) -> None:
        dt = step.dt
        self.t = step.t
        self.w_z = float(step.w_radps[2])
        self.f_x = float(step.f_mps2[0])
        if self.gravity_comp:
            self.f_x -= self.setup.gravity_mps2 * math.sin(self.pitch)
        v0 = self.core.speed
        if self.stationary:
            self.core.predict(step.t, dt, self.core.bias)  # hold: no acceleration integrated
        else:
            self.core.predict(step.t, dt, self.f_x)
        if self.ikf is not None:
            self.ikf.accumulate(self.f_x - self.core.bias)
        self.heading.predict(self.w_z, dt, self.stationary)
        v = 0.5 * (v0 + self.core.speed)
        self.pos.predict(v, self.core.speed_var, self.heading.x[0], self.heading.P[0][0], dt,
                         self.stationary)
        if not self.stationary:
            self.odo += abs(v) * dt

    def update_gnss(self, meas: GnssMeasurement) -> list[UpdateResult]:
        out: list[UpdateResult] = []
        psi = float(self.heading.x[0])
        out.append(self.pos.update(meas, self.setup.lever_arm_m, psi))
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            spd = float(np.hypot(meas.vel_enu_mps[0], meas.vel_enu_mps[1]))
            r = meas.vel_std_mps**2
            out.append(self.core.update_speed(spd, r, "gnss.speed", meas.gate_sigma))
            vmin = self.align.heading_min_speed_mps if self.align is not None else 4.0
            if spd > vmin:
                course = math.atan2(meas.vel_enu_mps[0], meas.vel_enu_mps[1])
                floor = math.radians(self.align.heading_course_std_deg) if self.align is not None else 0.03
                std = max(meas.vel_std_mps / spd, 0.25 * floor)
                out.append(self.heading.update_course(course, std, meas.gate_sigma))
        fuse_d = self.lkf_params.fuse_distance if self.lkf_params is not None else True
        if fuse_d and isinstance(self.core, LkfCore) and self.last_gnss_en is not None:
            en = meas.pos_enu_m[:2]
            if self.ikf is not None:
                dist = self.ikf.epoch(en)
            else:
                assert self.gnss_dist is not None
                self.gnss_dist += float(np.hypot(*(en - self.last_gnss_en)))
                dist = self.gnss_dist
            self.last_gnss_en = np.array(en, float)
            r = 2.0 * float(meas.pos_std_enu_m[0]) ** 2
            res = self.core.update_distance(dist + self.dist_offset, r, meas.gate_sigma)
            if not res.accepted:
                # summed GNSS distance drifted (jitter adds up): re-anchor it at the filter's distance
                self.dist_offset = self.core.distance - dist
            out.append(res)
        return out

    def update_speed(self, meas: SpeedMeasurement) -> UpdateResult:
        return self.core.update_speed(meas.speed_mps, meas.std_mps**2, "wheel.speed", meas.gate_sigma)

    def update_zero_velocity(self, t: float, std_mps: float) -> UpdateResult:
        return self.core.update_speed(0.0, std_mps**2, "zvu.velocity", 1e3)

    def update_zero_rate(self, t: float, std_radps: float) -> UpdateResult:
        return self.heading.update_zero_rate(self.w_z, std_radps)

    def reset_heading(self, t: float, heading_rad: float, std_rad: float) -> None:
        self.heading.x[0] = wrap_pi(heading_rad)
        P = self.heading.P
        P[0][1] = P[1][0] = 0.0
        P[0][0] = std_rad**2

    def reset_to_gnss(self, meas: GnssMeasurement) -> None:
        self.pos.reset(meas)
        if meas.vel_enu_mps is not None and math.isfinite(meas.vel_enu_mps[0]):
            spd = float(np.hypot(meas.vel_enu_mps[0], meas.vel_enu_mps[1]))
            self.core.reset_speed(spd, meas.vel_std_mps)
        self.last_gnss_en = np.array(meas.pos_enu_m[:2], float)
        self._event("filter.reset", "position and speed reset to GNSS")

    def set_attitude(self, roll_rad: float, pitch_rad: float) -> None:
        """Roll/pitch from the engine's attitude KF (level-road filters do not estimate them)."""
        self.roll, self.pitch = roll_rad, pitch_rad

    def solution(self) -> NavSolution:
        psi = self.heading.x[0]
        v = self.core.speed
        s, c = math.sin(psi), math.cos(psi)
        v_var = self.core.speed_var
        psi_var = self.heading.P[0][0]
        return NavSolution(
            t=self.t,
            pos_enu_m=np.array([self.pos.x[0], self.pos.x[1], self.pos.alt]),
            vel_enu_mps=np.array([v * s, v * c, 0.0]),
            roll_rad=self.roll,
            pitch_rad=self.pitch,
            heading_rad=psi,
            pos_std_m=self.pos.std,
            vel_std_mps=math.sqrt(v_var + 0.5 * v * v * psi_var),
            heading_std_rad=math.sqrt(psi_var),
            accel_bias_mps2=np.array([self.core.bias - self.static_f[0], 0.0, 0.0]),
            gyro_bias_radps=np.array([self.gyro_bias_xy[0], self.gyro_bias_xy[1], self.heading.x[1]]),
            distance_m=self.odo,
            extra={"speed_mps": v, "speed_std_mps": math.sqrt(v_var), "core_distance_m": self.core.distance,
                   **self.core.extra()},
        )


def _params(setup: FilterSetup) -> Any:
    if setup.config is not None:
        return setup.config.lkf
    from types import SimpleNamespace

    return SimpleNamespace(
        fuse_distance=True, scale_factor_std=0.01, scale_factor_tau_s=3600.0, kpka_a=0.3, kpka_b_per_s2=0.5,
        kpka_detect_mps2=0.5, ikf_gamma_mps2=0.17, ikf_epochs=3, aekf_window=15, aekf_r_scale_max=100.0,
        aekf_q_scale_max=4.0,
    )


def _make(name: str, setup: FilterSetup) -> PlanarFilter:
    p = _params(setup)
    core: Any
    if name == "lkf":
        core = LkfCore(setup.noise, p)
    elif name == "kpka":
        core = KpkaCore(setup.noise, p, setup.rate_hz)
    elif name == "ikf":
        core = LkfCore(setup.noise, p)
    elif name == "ekf":
        core = EkfCore(setup.noise, p)
    else:
        core = AekfCore(setup.noise, p)
    flt = PlanarFilter(setup, core)
    flt.name = name
    if name == "ikf":
        flt.ikf = IkfDistanceRule(p.ikf_gamma_mps2, p.ikf_epochs)
    return flt


for _n in ("lkf", "kpka", "ikf", "ekf", "aekf"):
    register_filter(_n, lambda setup, _n=_n: _make(_n, setup))  # type: ignore[misc]
