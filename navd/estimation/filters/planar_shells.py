"""The two shells every level-road filter shares (python floats: the per-step cost matters).

* :class:`HeadingShell` - heading psi and vertical gyro bias, a 2-state KF:
  psi += (w_z - b) dt, updated with GNSS course above a speed threshold and
  with zero-heading-rate updates (the bias) while stopped.
* :class:`PositionShell` - local ENU east/north integrated from speed along
  heading, updated with GNSS position (with the antenna lever arm).
"""

from __future__ import annotations

import math

import numpy as np

from navd.estimation.base import GnssMeasurement, UpdateResult, gate_test
from navd.estimation.geo import wrap_pi
from navd.estimation.noise import ImuNoise

__all__ = ["HeadingShell", "PositionShell"]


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

    def __init__(self, noise: ImuNoise) -> None:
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
