"""The NHC pseudo-measurement in python floats: :func:`aiding.nhc`'s model on the 10 Hz hot path.

Same model and conventions as :func:`navd.estimation.filters.ins.aiding.vehicle_velocity`
(wheel reference point velocity in the estimated vehicle frame, lateral and vertical rows),
built without numpy's per-call cost on 3-vectors.  ``tests/test_ins_speed.py`` pins it to
``aiding.nhc`` on random states: a change of the model there must be made here too.
"""

from __future__ import annotations

import math

import numpy as np

from navd.estimation.filters.ins.ekf import IA, IBG, IL, ILX, IM, ISG, IV, NX, InsEkf

Rows3 = tuple[tuple[float, float, float], ...]


def mount_rows(pitch: float, yaw: float) -> Rows3:
    """``aiding.mount_dcm`` as python floats: C_vb = exp(-[mu x]), mu = (0, pitch, yaw)."""
    a = math.sqrt(pitch * pitch + yaw * yaw)
    if a < 1e-12:
        return ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    ky, kz = pitch / a, yaw / a
    s, c = math.sin(a), 1.0 - math.cos(a)
    # I - s K + c K^2 with K = [k x], k = (0, ky, kz), written out
    return (
        (1.0 + c * (-kz * kz - ky * ky), s * kz, -s * ky),
        (-s * kz, 1.0 - c * kz * kz, c * kz * ky),
        (s * ky, c * ky * kz, 1.0 - c * ky * ky),
    )


def nhc(f: InsEkf, cvb: Rows3, sigma: float, sigma_vert: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, H, R) of zero lateral and vertical vehicle velocity; ``cvb`` = mount_rows(mounting)."""
    x = f.x
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = f.dcm_rows()  # C_nb
    vn, ve, vd = x.v
    lx, ly, lz = f.p.odo_lever_arm_m
    lz += x.lever_z
    lxe = x.lever_x  # the estimated forward part: lateral only (yaw rate x offset), see aiding.vehicle_velocity
    w0, w1, w2 = f.last_omega_b
    # v_b = C_bn v_n + w x l
    vb0 = c00 * vn + c10 * ve + c20 * vd + (w1 * lz - w2 * ly)
    vb1 = c01 * vn + c11 * ve + c21 * vd + (w2 * (lx + lxe) - w0 * lz)
    vb2 = c02 * vn + c12 * ve + c22 * vd + (w0 * ly - w1 * lx)
    # Jacobian blocks in the body frame: dv_b/d(v, phi, bg, sg)
    bv = ((c00, c10, c20), (c01, c11, c21), (c02, c12, c22))  # C_bn
    # -C_bn [v_n x]
    ba = tuple((-(r[1] * vd - r[2] * ve), -(r[2] * vn - r[0] * vd), -(r[0] * ve - r[1] * vn)) for r in bv)
    bg = ((0.0, lz, -ly), (-lz, 0.0, lx + lxe), (ly, -lx, 0.0))  # -[l x] (lxe in the lateral row only)
    m0, m1, m2 = cvb
    v_v = [m[0] * vb0 + m[1] * vb1 + m[2] * vb2 for m in (m0, m1, m2)]
    H = np.zeros((2, NX))
    Hf = H.reshape(-1)
    for k, m in enumerate((m1, m2)):
        o = k * NX
        for j in range(3):
            Hf[o + IV + j] = m[0] * bv[0][j] + m[1] * bv[1][j] + m[2] * bv[2][j]
            Hf[o + IA + j] = m[0] * ba[0][j] + m[1] * ba[1][j] + m[2] * ba[2][j]
            g = m[0] * bg[0][j] + m[1] * bg[1][j] + m[2] * bg[2][j]
            Hf[o + IBG + j] = g
            Hf[o + ISG + j] = g * (w0, w1, w2)[j]
        Hf[o + IL] = -m[0] * w1 + m[1] * w0  # -(w x e_z) through C_vb
        Hf[o + ILX] = -m[1] * w2  # lateral body row only
    if f.p.estimate_mounting:
        # -[v_v x], columns pitch and yaw, rows lateral and vertical
        Hf[IM], Hf[IM + 1] = 0.0, v_v[0]
        Hf[NX + IM], Hf[NX + IM + 1] = -v_v[0], 0.0
    sv = sigma if sigma_vert is None else sigma_vert
    return np.array((v_v[1], v_v[2])), H, np.array(((sigma * sigma, 0.0), (0.0, sv * sv)))
