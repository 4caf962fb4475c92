"""Noise identification: weighted least-squares fit of the standard Allan-variance terms.

Model (IEEE Std 952 Annex C, SI units of the rate signal y, e.g. rad/s or m/s^2):

    sigma^2(tau) = 3 Q^2 / tau^2        quantisation            Q  [y s]
                 + N^2 / tau            white rate (ARW/VRW)    N  [y sqrt(s)]
                 + (2 ln2 / pi) B^2     bias instability        B  [y]
                 + K^2 tau / 3          rate random walk        K  [y / sqrt(s)]
                 + R^2 tau^2 / 2        rate ramp               R  [y / s]
                 + GM(tau; q, Tc)       first-order Gauss-Markov, steady-state std q, correlation Tc

The variances are linear in the squared coefficients, so the fit is a non-negative least
squares problem, iterated with weights from the model itself (the relative error of an Allan
variance with EDF nu is sqrt(2 / nu); weighting by the measured value biases the fit low).
The Gauss-Markov term is searched on a grid of Tc and kept only when it clearly improves the fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

from navd.model.constants import RAD_TO_DEG

FloatArray = NDArray[np.float64]

TERMS = ("Q", "N", "B", "K", "R")
_B_FACTOR = 2.0 * math.log(2.0) / math.pi

# (usual unit, factor from SI) per sensor kind and term
UNITS: dict[str, dict[str, tuple[str, float]]] = {
    "gyro": {
        "Q": ("deg", RAD_TO_DEG),
        "N": ("deg/sqrt(h)", RAD_TO_DEG * 60.0),
        "B": ("deg/h", RAD_TO_DEG * 3600.0),
        "K": ("deg/h/sqrt(h)", RAD_TO_DEG * 3600.0 * 60.0),
        "R": ("deg/h^2", RAD_TO_DEG * 3600.0**2),
        "GM": ("deg/h", RAD_TO_DEG * 3600.0),
    },
    "accel": {
        "Q": ("m/s", 1.0),
        "N": ("m/s/sqrt(h)", 60.0),
        "B": ("m/s^2", 1.0),
        "K": ("m/s^2/sqrt(h)", 60.0),
        "R": ("m/s^2/h", 3600.0),
        "GM": ("m/s^2", 1.0),
    },
    "mag": {
        "Q": ("uT*s", 1.0),
        "N": ("uT*sqrt(s)", 1.0),
        "B": ("uT", 1.0),
        "K": ("uT/sqrt(s)", 1.0),
        "R": ("uT/s", 1.0),
        "GM": ("uT", 1.0),
    },
}
SI_UNITS = {
    "gyro": {"Q": "rad", "N": "rad/sqrt(s)", "B": "rad/s", "K": "rad/s/sqrt(s)", "R": "rad/s^2", "GM": "rad/s"},
    "accel": {"Q": "m/s", "N": "m/s/sqrt(s)", "B": "m/s^2", "K": "m/s^2/sqrt(s)", "R": "m/s^3", "GM": "m/s^2"},
    "mag": {"Q": "uT*s", "N": "uT*sqrt(s)", "B": "uT", "K": "uT/sqrt(s)", "R": "uT/s", "GM": "uT"},
}


def kind_of(channel: str) -> str:
    """Sensor kind from a channel name (gyro_x -> gyro)."""
    head = channel.split("_", 1)[0]
    return head if head in UNITS else "accel"


@dataclass(frozen=True)
class Term:
    """One fitted noise coefficient, SI (see module doc) and in the usual unit."""

    name: str
    value_si: float
    std_si: float
    unit_si: str
    value: float
    std: float
    unit: str
    observed: bool  # the term makes >= 1/3 of the model variance somewhere in the measured tau range


@dataclass(frozen=True)
class NoiseFit:
    kind: str
    terms: dict[str, Term]
    gm_tau_s: float | None  # correlation time of the Gauss-Markov term, None if not kept
    chi2_red: float
    model_error: float  # relative error floor used in the weights
    taus_s: FloatArray
    model_avar: FloatArray
    contributions: dict[str, FloatArray] = field(default_factory=dict)
    readoff: dict[str, float] = field(default_factory=dict)


def gm_avar(taus_s: FloatArray, tc_s: float) -> FloatArray:
    """Allan variance of a first-order Gauss-Markov process with unit steady-state variance."""
    x = taus_s / tc_s
    qc2 = 2.0 / tc_s  # driving PSD for unit variance
    return qc2 * tc_s**2 / taus_s * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))


def _columns(taus: FloatArray, names: tuple[str, ...], tc: float | None) -> FloatArray:
    cols = []
    for n in names:
        if n == "Q":
            cols.append(3.0 / taus**2)
        elif n == "N":
            cols.append(1.0 / taus)
        elif n == "B":
            cols.append(np.full_like(taus, _B_FACTOR))
        elif n == "K":
            cols.append(taus / 3.0)
        elif n == "R":
            cols.append(taus**2 / 2.0)
    if tc is not None:
        cols.append(gm_avar(taus, tc))
    return np.stack(cols, axis=1)


def _irls(
    a: FloatArray, y: FloatArray, edf: FloatArray, model_error: float, iters: int = 6
) -> tuple[FloatArray, float, FloatArray]:
    """Non-negative fit with model-based weights; returns coefficients, chi2, weighted design."""
    # statistical error of each point plus a floor for what the term model cannot describe
    # (sensor-internal filtering, vibration lines): without it the short-tau points, with
    # EDFs of 1e5, decide the whole fit
    rel = np.sqrt(2.0 / edf + model_error**2)
    sig = y * rel
    scale = np.linalg.norm(a / sig[:, None], axis=0)
    scale[scale == 0] = 1.0
    c = np.zeros(a.shape[1])
    aw = a
    for _ in range(iters):
        aw = a / sig[:, None]
        cs, _ = nnls(aw / scale, y / sig, maxiter=50 * a.shape[1])
        c = cs / scale
        model = a @ c
        sig = np.maximum(model, 1e-3 * y) * rel
    aw = a / sig[:, None]
    chi2 = float(np.sum(((a @ c - y) / sig) ** 2))
    return c, chi2, aw


def _error_floor(a: FloatArray, y: FloatArray, edf: FloatArray) -> float:
    """Relative model-error floor that brings the reduced chi^2 of the fit to 1."""

    def chi2_red(eps: float) -> float:
        c, chi2, _ = _irls(a, y, edf, eps, iters=4)
        return chi2 / max(1, y.size - int(np.count_nonzero(c)))

    if chi2_red(0.0) <= 1.0:
        return 0.0
    lo, hi = 1e-3, 1.0
    if chi2_red(hi) > 1.0:
        return hi
    for _ in range(14):  # bisection in log space: ~5 % resolution
        mid = math.sqrt(lo * hi)
        if chi2_red(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return hi


def fit_noise(
    taus_s: FloatArray,
    avar: FloatArray,
    edf: FloatArray,
    kind: str = "gyro",
    terms: tuple[str, ...] = TERMS,
    gauss_markov: str = "auto",
    min_edf: float = 1.0,
    model_error: float | None = None,
) -> NoiseFit:
    """Fit the noise terms to one channel's Allan variance.

    gauss_markov: "auto" (keep the GM term only if it halves chi^2 and lowers it by > 10),
    "yes" (always include it) or "no".  model_error: relative error floor of every Allan
    variance point (0.1 = 10 %), so that no tau range dominates the fit by its EDF alone;
    None: the smallest floor that makes the reduced chi^2 of the term model 1 (0 when the
    model already fits within the statistical errors, as on simulated data).
    """
    taus = np.asarray(taus_s, dtype=float)
    y = np.asarray(avar, dtype=float)
    nu = np.asarray(edf, dtype=float)
    ok = np.isfinite(y) & (y > 0) & (nu >= min_edf)
    taus, y, nu = taus[ok], y[ok], nu[ok]
    if taus.size < 2:
        raise ValueError("too few Allan points to fit noise terms")
    names = tuple(t for t in TERMS if t in terms)
    a0 = _columns(taus, names, None)
    if model_error is None:
        model_error = _error_floor(a0, y, nu)
    c, chi2, aw = _irls(a0, y, nu, model_error)
    tc_best: float | None = None
    if gauss_markov in ("auto", "yes") and taus.size >= 6:
        grid = np.geomspace(max(taus[0] * 4, 1e-3), taus[-1] / 2, 30) if taus[-1] > 16 * taus[0] else np.array([])
        best: tuple[float, float | None, FloatArray | None, FloatArray | None] = (math.inf, None, None, None)
        for tc in grid:
            a1 = _columns(taus, names, float(tc))
            c1, chi21, aw1 = _irls(a1, y, nu, model_error)
            if c1[-1] > 0 and chi21 < best[0]:
                best = (chi21, float(tc), c1, aw1)
        chi2_gm, tc_gm, c_gm, aw_gm = best
        if tc_gm is not None and c_gm is not None and aw_gm is not None:
            a1 = _columns(taus, names, tc_gm)
            share = a1[:, -1] * c_gm[-1] / np.maximum(a1 @ c_gm, 1e-300)
            # "auto" keeps GM only where it clearly helps AND is what the curve shows at two taus
            clear = chi2_gm < 0.5 * chi2 and chi2 - chi2_gm > 10.0 and int(np.count_nonzero(share >= 0.5)) >= 2
            if gauss_markov == "yes" or clear:
                chi2, tc_best, c, aw = chi2_gm, tc_gm, c_gm, aw_gm
    all_names = names + (("GM",) if tc_best is not None else ())
    a = _columns(taus, names, tc_best)
    dof = max(1, taus.size - int(np.count_nonzero(c)))
    chi2_red = chi2 / dof
    # covariance of the squared coefficients; the columns at zero get their std from a fit
    # that frees them (their std is then a one-sigma upper bound)
    var_c = np.zeros(len(all_names))
    active = c > 0
    inflate = max(1.0, chi2_red)
    for j in range(len(all_names)):
        sel = active.copy()
        sel[j] = True
        m = aw[:, sel]
        try:
            cov = np.linalg.pinv(m.T @ m) * inflate
        except np.linalg.LinAlgError:
            continue
        k = int(np.flatnonzero(sel).tolist().index(j))
        var_c[j] = max(cov[k, k], 0.0)
    model = a @ c
    contrib = {n: a[:, j] * c[j] for j, n in enumerate(all_names)}
    units = UNITS.get(kind, UNITS["accel"])
    si_units = SI_UNITS.get(kind, SI_UNITS["accel"])
    out: dict[str, Term] = {}
    for j, n in enumerate(all_names):
        coef = math.sqrt(c[j]) if c[j] > 0 else 0.0
        sd_c = math.sqrt(var_c[j])
        std = sd_c / (2.0 * coef) if coef > 0 else math.sqrt(sd_c)
        u, f = units[n]
        share = contrib[n] / np.maximum(model, 1e-300)
        out[n] = Term(
            name=n,
            value_si=coef,
            std_si=std,
            unit_si=si_units[n],
            value=coef * f,
            std=std * f,
            unit=u,
            observed=bool(coef > 0 and np.any(share >= 1.0 / 3.0)),
        )
    return NoiseFit(
        kind=kind,
        terms=out,
        gm_tau_s=tc_best,
        chi2_red=float(chi2_red),
        model_error=float(model_error),
        taus_s=taus,
        model_avar=model,
        contributions=contrib,
        readoff=readoff(taus, np.sqrt(y)),
    )


def readoff(taus_s: FloatArray, adev: FloatArray) -> dict[str, float]:
    """The classic slope read-offs: adev at tau = 1 s (N when slope -1/2 there), min / 0.664 (B)."""
    out: dict[str, float] = {}
    lt, la = np.log(taus_s), np.log(adev)
    if taus_s[0] <= 1.0 <= taus_s[-1]:
        out["adev_1s"] = float(np.exp(np.interp(0.0, lt, la)))
    i = int(np.argmin(adev))
    out["adev_min"] = float(adev[i])
    out["tau_min_s"] = float(taus_s[i])
    out["B_from_min"] = float(adev[i] / 0.664)
    return out


def model_adev(fit: NoiseFit, taus_s: FloatArray) -> FloatArray:
    """The fitted model deviation at arbitrary taus (for plots)."""
    names = tuple(n for n in fit.terms if n != "GM")
    a = _columns(np.asarray(taus_s, dtype=float), names, fit.gm_tau_s)
    c = np.array([fit.terms[n].value_si ** 2 for n in (*names, *(("GM",) if fit.gm_tau_s else ()))])
    return np.sqrt(a @ c)


def term_adev(fit: NoiseFit, name: str, taus_s: FloatArray) -> FloatArray:
    """One term's deviation line at arbitrary taus (for plots)."""
    taus = np.asarray(taus_s, dtype=float)
    c = fit.terms[name].value_si ** 2
    col = _columns(taus, (name,), None)[:, 0] if name != "GM" else gm_avar(taus, fit.gm_tau_s or 1.0)
    return np.sqrt(col * c)
