"""``ins-ukf``: the INS error-state model with the covariance propagated by sigma points.

The nominal state is mechanised sample by sample exactly as in ``ins``.  Over
each covariance interval, 2n+1 sigma points of the error state are applied to
the nominal state at the interval start, each is mechanised through the same
(averaged) increments with the nonlinear strapdown equations (vectorised over
the points), and the propagated errors relative to the propagated nominal give
the predicted covariance.  Measurement updates are the EKF's (the aiding models
are linear in the error state to first order), Joseph form.
"""

from __future__ import annotations

import math

import numpy as np

from navd.estimation.filters.ins import earth
from navd.estimation.filters.ins.ekf import IA, IBA, IBG, IP, ISA, ISG, IV, NX, InsEkf
from navd.estimation.filters.ins.filter import InsFilter
from navd.estimation.filters.ins.mechanization import Nominal
from navd.estimation.filters.ins.rotations import quat_to_dcm

# numpy's own helpers (np.cross, np.linalg.norm, np.stack, np.eye) spend more time on their argument
# handling than on 51 x 3 numbers; the helpers below do the same elementwise operations (so the same
# bits) without it.  Reductions and matrix products stay numpy's.
_EYE3 = np.eye(3)[None]
_EYE3.flags.writeable = False
_SKEW_POS = np.array((1, 2, 3, 5, 6, 7))  # flat 3 x 3 positions of the skew entries
_SKEW_SRC = np.array((2, 1, 2, 0, 1, 0))  # ... the vector component each holds
_SKEW_SIGN = np.array((-1.0, 1.0, 1.0, -1.0, -1.0, 1.0))  # (x -1.0 is an exact negation)
_ROT1 = np.array((1, 2, 0))
_ROT2 = np.array((2, 0, 1))
assert (IBA, ISG, ISA) == (IBG + 3, IBG + 6, IBG + 9)  # _propagate_points takes the sensor errors as one block


def _skew_batch(v: np.ndarray) -> np.ndarray:
    S = np.zeros((v.shape[0], 9))
    S[:, _SKEW_POS] = v[:, _SKEW_SRC] * _SKEW_SIGN
    return S.reshape(-1, 3, 3)


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of (m, 3) rows: the products a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0, as numpy forms them."""
    return a[:, _ROT1] * b[:, _ROT2] - a[:, _ROT2] * b[:, _ROT1]


def _rodrigues_batch(phi: np.ndarray) -> np.ndarray:
    """exp([phi x]) for each row of phi, shape (n, 3, 3)."""
    p2 = phi * phi
    a = np.sqrt(p2[:, 0] + p2[:, 1] + p2[:, 2])  # np.linalg.norm(phi, axis=1): its sum of 3, in its order
    small = a < 1e-10
    a_safe = np.where(small, 1.0, a)
    K = _skew_batch(phi / a_safe[:, None])
    s = np.where(small, 0.0, np.sin(a))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(a))[:, None, None]
    return _EYE3 + s * K + c * (K @ K)


class InsUkfCore(InsEkf):
    name = "ins-ukf"

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        n = NX
        alpha, beta, kappa = 1e-3, 2.0, 0.0
        lam = alpha * alpha * (n + kappa) - n
        self._gamma = math.sqrt(n + lam)
        wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = lam / (n + lam) + (1.0 - alpha * alpha + beta)
        self._wm, self._wc = wm, wc
        self._x0: Nominal | None = None
        self._jitter = 1e-18 * np.eye(n)  # keeps the Cholesky factor of a semi-definite P defined
        self._gm_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def predict(self, dth_raw, dv_raw, dt):  # type: ignore[no-untyped-def]
        if self._x0 is None:
            self._x0 = self.x.copy()
        super().predict(dth_raw, dv_raw, dt)

    def flush_covariance(self) -> None:
        dt = self._acc_dt
        if dt <= 0.0:
            return
        x0 = self._x0 if self._x0 is not None else self.x.copy()
        a, b = self._acc_dth, self._acc_dv
        dth = np.array(a)
        dv = np.array(b)
        self._acc_dt = 0.0
        self._acc_dth = [0.0, 0.0, 0.0]
        self._acc_dv = [0.0, 0.0, 0.0]
        self._x0 = None
        n = NX
        try:
            L = np.linalg.cholesky(self.P + self._jitter)
        except np.linalg.LinAlgError:
            w, V = np.linalg.eigh(0.5 * (self.P + self.P.T))
            L = V * np.sqrt(np.maximum(w, 0.0))
            self._events_pending = True
        X = np.zeros((2 * n + 1, n))
        gL = self._gamma * L.T
        X[1:n + 1] = gL
        X[n + 1:] = -gL  # (-g) x == -(g x): rounding is symmetric in the sign
        Y = self._propagate_points(x0, X, dth, dv, dt)
        mean = self._wm @ Y
        D = Y - mean
        P = (D.T * self._wc) @ D
        # GM decay of the sensor states and process noise
        g1, g2 = self._gm_factors(dt)
        P *= g1
        P *= g2
        if self.hold_heading:
            # heading held at standstill: its error does not evolve (as in the EKF)
            P[IA + 2, :] = self.P[IA + 2, :]
            P[:, IA + 2] = self.P[:, IA + 2]
        P = self.add_process_noise(P, dt)
        self.P = 0.5 * (P + P.T)

    def _gm_factors(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The Gauss-Markov decay of the sensor-error rows and columns as two elementwise factors.

        Decaying group by group (rows of a group, then its columns, groups in index order) multiplies
        an entry of rows a and columns b first by the factor of the lower group, then by the higher
        one; ``P * g1 * g2`` does the same multiplications in the same order (a factor 1.0 where a group
        does not touch the entry: exact).  Cached per interval length (the engine's steps repeat a few)."""
        f = self._gm_cache.get(dt)
        if f is not None:
            return f
        e = np.ones(NX)
        grp = np.full(NX, NX)  # group rank (index of its first state); NX: not a decaying state
        p = self.p
        for i, tau in ((IBG, p.gyro_bias_tau_s), (IBA, p.accel_bias_tau_s), (ISG, p.gyro_scale_tau_s),
                       (ISA, p.accel_scale_tau_s)):
            e[i:i + 3] = math.exp(-dt / tau)
            grp[i:i + 3] = i
        er, ec = np.broadcast_to(e[:, None], (NX, NX)), np.broadcast_to(e[None, :], (NX, NX))
        gr, gc = grp[:, None], grp[None, :]
        first = np.where(gr <= gc, er, ec)  # the lower group's factor (the row's when both are the same)
        second = np.where(gr <= gc, ec, er)  # then the other's (1.0 where the entry has one group only)
        if len(self._gm_cache) > 64:
            self._gm_cache.clear()
        self._gm_cache[dt] = f = (first, second)
        return f

    def _propagate_points(self, x0: Nominal, X: np.ndarray, dth: np.ndarray, dv: np.ndarray, dt: float) -> np.ndarray:
        """Nonlinear propagation of error sigma points over one interval (vectorised)."""
        m = X.shape[0]
        rm, rn = earth.radii(x0.lat)
        C0 = np.array(quat_to_dcm(x0.q))
        # perturbed true states: r = r_hat - dr, v = v_hat - dv, C = exp(phi x) C_hat, bias = b_hat + db
        lat = x0.lat - X[:, IP] / (rm + x0.h)
        lon = x0.lon - X[:, IP + 1] / ((rn + x0.h) * math.cos(x0.lat))
        h = x0.h + X[:, IP + 2]
        v = np.asarray(x0.v)[None, :] - X[:, IV:IV + 3]
        # the four sensor-error groups side by side (IBG, IBA, ISG, ISA are consecutive): one operation
        # where there were four, element by element the same
        e0 = np.array(x0.bg + x0.ba + x0.sg + x0.sa)  # nominal bg, ba, sg, sa
        e = e0[None, :] + X[:, IBG:ISA + 3]
        # the same raw increments, compensated with each point's sensor errors
        # (the accumulated increments are already compensated with the nominal values)
        raw = np.concatenate((dth, dv)) * (1.0 + e0[6:]) + e0[:6] * dt
        thv = (raw[None, :] - e[:, :6] * dt) / (1.0 + e[:, 6:])
        th, dvb = thv[:, :3], thv[:, 3:]

        sl, cl = np.sin(lat), np.cos(lat)  # (each subexpression once: the same arrays as before)
        s2 = sl ** 2
        w2 = 1.0 - earth.WGS84_E2 * s2
        RN = earth.WGS84_A_M / np.sqrt(w2)
        RM = RN * (1.0 - earth.WGS84_E2) / w2
        RNh, RMh = RN + h, RM + h
        W = earth.OMEGA_IE_RADPS
        wie = np.empty((m, 3))
        wie[:, 0], wie[:, 1], wie[:, 2] = W * cl, 0.0, -W * sl
        wen = np.empty((m, 3))
        wen[:, 0], wen[:, 1], wen[:, 2] = v[:, 1] / RNh, -v[:, 0] / RMh, -v[:, 1] * np.tan(lat) / RNh
        win = wie + wen
        # the three rotations of every point in one batch (row by row the same operations, so the
        # same bits as three calls; numpy's per-call cost is most of it at 55 x 3)
        R = _rodrigues_batch(np.concatenate((X[:, IA:IA + 3], -win * dt, th)))
        C = R[:m] @ C0
        dvb = dvb + 0.5 * _cross_rows(th, dvb)
        g0 = earth.gravity_mps2(x0.lat, x0.h)
        g = g0 + (earth.gravity_mps2(x0.lat, x0.h + 1.0) - g0) * (h - x0.h)
        fn = np.einsum("kij,kj->ki", C, dvb)
        fn = fn - 0.5 * _cross_rows(win * dt, fn)
        v1 = v + fn - _cross_rows(2 * wie + wen, v) * dt
        v1[:, 2] += g * dt
        vm = 0.5 * (v + v1)
        h1 = h - vm[:, 2] * dt
        lat1 = lat + vm[:, 0] / RMh * dt
        lon1 = lon + vm[:, 1] / (RNh * cl) * dt
        C1 = R[m:2 * m] @ C @ R[2 * m:]
        # errors relative to the propagated nominal (point 0 is the unperturbed state)
        Y = np.zeros_like(X)
        rm1, rn1 = earth.radii(float(lat1[0]))
        Y[:, IP] = (lat1[0] - lat1) * (rm1 + h1[0])
        Y[:, IP + 1] = (lon1[0] - lon1) * (rn1 + h1[0]) * math.cos(lat1[0])
        Y[:, IP + 2] = h1 - h1[0]
        Y[:, IV:IV + 3] = v1[0][None, :] - v1
        # C_true = exp(phi x) C_hat  ->  phi from C_true C_hat^T
        M = C1 @ C1[0].T
        A = 0.5 * (M - np.transpose(M, (0, 2, 1)))
        Y[:, IA] = A[:, 2, 1]
        Y[:, IA + 1] = A[:, 0, 2]
        Y[:, IA + 2] = A[:, 1, 0]
        Y[:, IBG:] = X[:, IBG:]
        return Y


class InsUkfFilter(InsFilter):
    """``ins-ukf``: :class:`InsFilter` with the sigma-point covariance propagation."""

    name = "ins-ukf"
    core_cls = InsUkfCore
