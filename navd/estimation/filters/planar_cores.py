"""The longitudinal cores of the level-road filters (speed and distance along the track).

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
from typing import TYPE_CHECKING

import numpy as np

from navd.estimation.base import UpdateResult, gate_test
from navd.estimation.noise import ImuNoise

if TYPE_CHECKING:
    from navd.estimation.filters.planar import PlanarParams

__all__ = ["AccelChangeDetector", "AekfCore", "EkfCore", "IkfDistanceRule", "KpkaCore", "LkfCore", "kpka_gain"]


def _joseph(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    A = np.eye(P.shape[0]) - K @ H
    P = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (P + P.T)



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

    def __init__(self, noise: ImuNoise, params: PlanarParams) -> None:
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

    def __init__(self, noise: ImuNoise, params: PlanarParams, rate_hz: float) -> None:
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

    def __init__(self, noise: ImuNoise, params: PlanarParams) -> None:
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

    def __init__(self, noise: ImuNoise, params: PlanarParams) -> None:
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
