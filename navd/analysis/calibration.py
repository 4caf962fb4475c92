"""Accelerometer six-position calibration and magnetometer hard/soft-iron fit.

Accelerometer model (body frame, SI):  a_meas = T a_true + b,  T = I + diag(s) + U,
U strictly upper triangular (misalignment xy, xz, yz).  In every static pose |a_true| = g,
so the unknowns follow from a nonlinear least-squares fit of |T^-1 (a_meas - b)| - g over
the poses: bias + scale need 6 poses (the classic up/down per axis), misalignment 9 or more.
Only the gravity magnitude is used: the fit needs no knowledge of the poses' orientation.
(Rotations of the whole frame are not observable this way, hence the triangular U.)

Magnetometer model:  m_meas = W m_true + v,  W symmetric (soft iron), v hard iron; the
measurements lie on an ellipsoid.  A linear algebraic quadric fit gives the start, a
nonlinear fit of |W^-1 (m - v)| - F refines it; F is the local field magnitude when given,
else the geometric mean radius (det W = 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from navd.model.constants import STANDARD_GRAVITY_MPS2

FloatArray = NDArray[np.float64]

G0 = STANDARD_GRAVITY_MPS2


def normal_gravity(lat_deg: float, h_m: float = 0.0) -> float:
    """WGS-84 normal gravity (Somigliana) with the free-air height term, m/s^2."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    g = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
    return g - 3.086e-6 * h_m


# ----------------------------------------------------------------------------- accelerometer


@dataclass(frozen=True)
class AccelCalibration:
    bias_mps2: FloatArray  # (3,)
    scale: FloatArray  # (3,) scale-factor error
    misalignment: FloatArray  # (3,) xy, xz, yz of U
    gravity_mps2: float
    residuals_mps2: FloatArray  # per pose |corrected| - g
    bias_std_mps2: FloatArray = field(default_factory=lambda: np.zeros(3))
    scale_std: FloatArray = field(default_factory=lambda: np.zeros(3))
    poses: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # mean specific force per pose

    @property
    def matrix(self) -> FloatArray:
        return sensor_matrix(self.scale, self.misalignment)

    @property
    def rms_residual_mps2(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_mps2**2))) if self.residuals_mps2.size else 0.0

    def config_values(self) -> dict[str, Any]:
        return {
            "accel_bias_mps2": [float(x) for x in self.bias_mps2],
            "accel_scale": [float(x) for x in self.scale],
            "accel_misalignment": [float(x) for x in self.misalignment],
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.config_values(),
            "accel_bias_std_mps2": [float(x) for x in self.bias_std_mps2],
            "accel_scale_std": [float(x) for x in self.scale_std],
            "gravity_mps2": self.gravity_mps2,
            "poses": len(self.residuals_mps2),
            "pose_means_mps2": [[float(v) for v in p] for p in self.poses],
            "residuals_mps2": [float(x) for x in self.residuals_mps2],
            "rms_residual_mps2": self.rms_residual_mps2,
        }


def sensor_matrix(scale: Sequence[float] | FloatArray, misalignment: Sequence[float] | FloatArray) -> FloatArray:
    s = np.asarray(scale, dtype=float)
    m = np.asarray(misalignment, dtype=float)
    t = np.eye(3) + np.diag(s)
    t[0, 1], t[0, 2], t[1, 2] = m
    return t


def apply_accel(a_meas: FloatArray, bias: Sequence[float], scale: Sequence[float], misalignment: Sequence[float]) -> FloatArray:
    """Corrected specific force a = T^-1 (a_meas - b), for (3,) or (n, 3) input."""
    t = sensor_matrix(scale, misalignment)
    d = np.asarray(a_meas, dtype=float) - np.asarray(bias, dtype=float)
    return np.linalg.solve(t, d.T).T


def six_position(
    poses_mps2: FloatArray, gravity_mps2: float = G0, misalignment: bool = False
) -> AccelCalibration:
    """Fit bias, scale (and misalignment) to the mean specific force of >= 6 static poses."""
    p = np.asarray(poses_mps2, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError("poses must be an (n, 3) array of mean specific force")
    need = 9 if misalignment else 6
    if p.shape[0] < need:
        raise ValueError(
            f"{p.shape[0]} poses: bias+scale{'+misalignment' if misalignment else ''} need at least {need}"
        )
    # the poses must point in enough directions: each axis seen both up and down
    cover = [(p[:, i].max() > 0.5 * gravity_mps2) and (p[:, i].min() < -0.5 * gravity_mps2) for i in range(3)]
    if not all(cover):
        missing = ", ".join("xyz"[i] for i in range(3) if not cover[i])
        raise ValueError(f"poses do not show gravity both up and down on axis {missing}")
    nparam = 9 if misalignment else 6

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return x[0:3], x[3:6], (x[6:9] if misalignment else np.zeros(3))

    def resid(x: FloatArray) -> FloatArray:
        b, s, m = unpack(x)
        a = np.linalg.solve(sensor_matrix(s, m), (p - b).T).T
        return np.linalg.norm(a, axis=1) - gravity_mps2

    x0 = np.zeros(nparam)
    sol = least_squares(resid, x0, method="lm" if p.shape[0] >= nparam else "trf", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    b, s, m = unpack(sol.x)
    r = resid(sol.x)
    dof = p.shape[0] - nparam
    bstd = np.zeros(3)
    sstd = np.zeros(3)
    if dof > 0:
        jac = sol.jac
        try:
            cov = np.linalg.pinv(jac.T @ jac) * float(np.sum(r**2) / dof)
            sd = np.sqrt(np.maximum(np.diag(cov), 0))
            bstd, sstd = sd[0:3], sd[3:6]
        except np.linalg.LinAlgError:
            pass
    return AccelCalibration(b, s, m, gravity_mps2, r, bstd, sstd, p)


def detect_static_poses(
    accel_mps2: FloatArray,
    rate_hz: float,
    gyro_radps: FloatArray | None = None,
    window_s: float = 1.0,
    min_duration_s: float = 3.0,
    std_factor: float = 3.0,
    same_pose_deg: float = 10.0,
    trim_s: float = 0.5,
) -> list[tuple[int, int]]:
    """Static intervals (start, end sample) in one log that holds several poses.

    A window is static when its accel std (and gyro std) is below ``std_factor`` times the
    quietest decile of all windows; consecutive static windows with the same gravity
    direction (within ``same_pose_deg``) form a pose.  Poses shorter than ``min_duration_s``
    are dropped; ``trim_s`` is cut off each end (the hand leaving the sensor).
    """
    a = np.asarray(accel_mps2, dtype=float)
    w = max(2, int(round(window_s * rate_hz)))
    nw = a.shape[0] // w
    if nw < 2:
        return []
    blocks = a[: nw * w].reshape(nw, w, 3)
    sd = blocks.std(axis=1).max(axis=1)
    quiet = sd <= std_factor * max(float(np.percentile(sd, 10)), 1e-9)
    if gyro_radps is not None:
        g = np.asarray(gyro_radps, dtype=float)[: nw * w].reshape(nw, w, 3)
        gsd = g.std(axis=1).max(axis=1)
        quiet &= gsd <= std_factor * max(float(np.percentile(gsd, 10)), 1e-9)
    mean_dir = blocks.mean(axis=1)
    mean_dir /= np.maximum(np.linalg.norm(mean_dir, axis=1, keepdims=True), 1e-12)
    cos_same = math.cos(math.radians(same_pose_deg))
    segs: list[tuple[int, int]] = []
    i = 0
    while i < nw:
        if not quiet[i]:
            i += 1
            continue
        j = i + 1
        while j < nw and quiet[j] and float(mean_dir[j] @ mean_dir[i]) > cos_same:
            j += 1
        s0, s1 = i * w + int(trim_s * rate_hz), j * w - int(trim_s * rate_hz)
        if (s1 - s0) / rate_hz >= min_duration_s:
            segs.append((s0, s1))
        i = j
    return segs


def pose_means(accel_mps2: FloatArray, segments: Sequence[tuple[int, int]]) -> FloatArray:
    return np.array([np.asarray(accel_mps2)[s0:s1].mean(axis=0) for s0, s1 in segments]).reshape(-1, 3)


def merge_same_poses(means: FloatArray, same_pose_deg: float = 10.0, weights: Sequence[int] | None = None) -> FloatArray:
    """Average poses that point the same way (a pose visited twice must not count twice)."""
    out: list[FloatArray] = []
    wts: list[float] = []
    wv = list(weights) if weights is not None else [1] * len(means)
    cos_same = math.cos(math.radians(same_pose_deg))
    for m, wt in zip(means, wv, strict=True):
        u = m / np.linalg.norm(m)
        for k, o in enumerate(out):
            if float(u @ (o / np.linalg.norm(o))) > cos_same:
                out[k] = (o * wts[k] + m * wt) / (wts[k] + wt)
                wts[k] += wt
                break
        else:
            out.append(np.asarray(m, dtype=float))
            wts.append(float(wt))
    return np.array(out).reshape(-1, 3)


# ----------------------------------------------------------------------------- magnetometer


@dataclass(frozen=True)
class MagCalibration:
    hard_iron_ut: FloatArray  # (3,)
    soft_iron: FloatArray  # (3, 3) symmetric W
    field_ut: float
    residual_rms_ut: float
    coverage: float  # fraction of the 26 direction bins (cube faces/edges/corners) visited
    n: int

    def config_values(self) -> dict[str, Any]:
        return {
            "mag_hard_iron_ut": [float(x) for x in self.hard_iron_ut],
            "mag_soft_iron": [float(x) for x in self.soft_iron.ravel()],
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.config_values(),
            "field_ut": self.field_ut,
            "residual_rms_ut": self.residual_rms_ut,
            "residual_rel": self.residual_rms_ut / self.field_ut if self.field_ut else None,
            "coverage": self.coverage,
            "samples": self.n,
        }


def apply_mag(m_meas: FloatArray, hard_iron: Sequence[float], soft_iron: Sequence[float] | FloatArray) -> FloatArray:
    """Corrected field W^-1 (m - v) for (3,) or (n, 3) input; soft_iron 9 values or 3x3."""
    w = np.asarray(soft_iron, dtype=float).reshape(3, 3)
    d = np.asarray(m_meas, dtype=float) - np.asarray(hard_iron, dtype=float)
    return np.linalg.solve(w, d.T).T


def _sym(x: FloatArray) -> FloatArray:
    return np.array([[x[0], x[1], x[2]], [x[1], x[3], x[4]], [x[2], x[4], x[5]]])


def _sqrtm_spd(m: FloatArray) -> FloatArray:
    vals, vecs = np.linalg.eigh(m)
    return (vecs * np.sqrt(np.maximum(vals, 1e-300))) @ vecs.T


def ellipsoid_fit(m_ut: FloatArray, field_ut: float | None = None) -> MagCalibration:
    """Hard- and soft-iron fit to magnetometer samples taken in many orientations."""
    x = np.asarray(m_ut, dtype=float)
    x = x[np.all(np.isfinite(x), axis=1)]
    if x.shape[0] < 12:
        raise ValueError(f"{x.shape[0]} magnetometer samples: need at least 12 in varied orientations")
    c0 = x.mean(axis=0)
    s0 = float(np.std(x - c0)) or 1.0
    y = (x - c0) / s0  # conditioning
    # algebraic fit: y^T A y + 2 n^T y + d = 0 (10 coefficients, smallest singular vector)
    d = np.column_stack(
        [y[:, 0] ** 2, y[:, 1] ** 2, y[:, 2] ** 2, 2 * y[:, 0] * y[:, 1], 2 * y[:, 0] * y[:, 2],
         2 * y[:, 1] * y[:, 2], 2 * y[:, 0], 2 * y[:, 1], 2 * y[:, 2], np.ones(len(y))]
    )
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    p = vt[-1]
    a = np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])
    nvec = p[6:9]
    if np.linalg.eigvalsh(a).min() <= 0:
        a, nvec, p = -a, -nvec, -p
    if np.linalg.eigvalsh(a).min() <= 0:
        raise ValueError("magnetometer data do not lie on an ellipsoid (too few orientations?)")
    center = -np.linalg.solve(a, nvec)
    k = float(center @ a @ center - p[9])
    if k <= 0:
        raise ValueError("magnetometer ellipsoid fit is degenerate")
    winv = _sqrtm_spd(a / k)  # maps the centred ellipsoid to the unit sphere
    v0 = c0 + s0 * center
    w0 = np.linalg.inv(winv) * s0  # W for a unit sphere, in uT
    radius = float(np.linalg.det(w0)) ** (1 / 3)
    w0 = w0 / radius  # det W = 1; the field magnitude carries the size

    f_fixed = field_ut

    def unpack(q: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        f = f_fixed if f_fixed is not None else float(q[9])
        return q[0:3], _sym(q[3:9]), f

    def resid(q: FloatArray) -> FloatArray:
        v, w, f = unpack(q)
        h = np.linalg.solve(w, (x - v).T).T
        r = np.linalg.norm(h, axis=1) - f
        if f_fixed is None:  # fix the scale ambiguity: det W = 1
            r = np.append(r, (np.linalg.det(w) - 1.0) * f * 10)
        return r

    if f_fixed is not None:
        w0 = w0 * radius / f_fixed
    q0 = np.concatenate([v0, [w0[0, 0], w0[0, 1], w0[0, 2], w0[1, 1], w0[1, 2], w0[2, 2]]])
    if f_fixed is None:
        q0 = np.append(q0, radius)
    sol = least_squares(resid, q0, method="lm", xtol=1e-14, ftol=1e-14)
    v, w, f = unpack(sol.x)
    h = np.linalg.solve(w, (x - v).T).T
    r = np.linalg.norm(h, axis=1) - f
    return MagCalibration(v, w, float(f), float(np.sqrt(np.mean(r**2))), _coverage(np.asarray(h, dtype=float)), int(x.shape[0]))


def _coverage(h: FloatArray) -> float:
    dirs = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    u = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
    nearest = np.argmax(u @ dirs.T, axis=1)
    return float(np.unique(nearest).size / len(dirs))
