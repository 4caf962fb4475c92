"""Allan analysis of a whole IMU log: per-channel deviation + noise fit, JSON and [noise] config."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from navd.analysis.allan import AllanResult, allan
from navd.analysis.inputs import SI_UNIT, ImuLog, kind
from navd.analysis.noise_fit import TERMS, NoiseFit, fit_noise


@dataclass(frozen=True)
class ChannelAllan:
    name: str
    unit: str  # SI unit of the channel (and of adev)
    result: AllanResult  # single-channel arrays (n_taus,)
    fit: NoiseFit | None
    fit_error: str = ""


def analyse(
    log: ImuLog,
    channels: Sequence[str] | None = None,
    taus: str | Sequence[float] = "octave",
    terms: tuple[str, ...] = ("Q", "N", "B", "K"),
    gauss_markov: str = "auto",
) -> dict[str, ChannelAllan]:
    names = log.names(channels)
    res = allan(log.matrix(names), log.rate_hz, taus=taus)
    out: dict[str, ChannelAllan] = {}
    for j, name in enumerate(names):
        one = AllanResult(
            rate_hz=res.rate_hz,
            taus_s=res.taus_s,
            m=res.m,
            adev=res.adev[:, j],
            adev_lo=res.adev_lo[:, j],
            adev_hi=res.adev_hi[:, j],
            edf=res.edf[:, j],
            n_terms=res.n_terms,
            n_samples=res.n_samples,
        )
        fit: NoiseFit | None = None
        err = ""
        try:
            fit = fit_noise(one.taus_s, one.avar, one.edf, kind(name), terms=terms, gauss_markov=gauss_markov)
        except ValueError as e:
            err = str(e)
        out[name] = ChannelAllan(name, SI_UNIT[kind(name)], one, fit, err)
    return out


def _clean(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def to_json(rate_hz: float, analysed: dict[str, ChannelAllan], source: str = "", duration_s: float | None = None) -> dict[str, Any]:
    """The ``navd allan --json`` document (issue 7 shape; extra keys are additions)."""
    chans: dict[str, Any] = {}
    for name, ca in analysed.items():
        r = ca.result
        d: dict[str, Any] = {
            "unit": ca.unit,
            "taus_s": [float(x) for x in r.taus_s],
            "adev": [float(x) for x in r.adev],
            "adev_lo": [_clean(x) for x in r.adev_lo],
            "adev_hi": [_clean(x) for x in r.adev_hi],
            "edf": [float(x) for x in r.edf],
            "terms": {},
        }
        if ca.fit is not None:
            for tname, t in ca.fit.terms.items():
                entry: dict[str, Any] = {
                    "value": t.value,
                    "unit": t.unit,
                    "std": t.std,
                    "observed": t.observed,
                    "value_si": t.value_si,
                    "unit_si": t.unit_si,
                }
                if tname == "GM":
                    entry["tau_s"] = ca.fit.gm_tau_s
                d["terms"][tname] = entry
            d["fit"] = {"chi2_red": ca.fit.chi2_red, "model_error": ca.fit.model_error, "readoff": ca.fit.readoff}
        else:
            d["fit"] = {"error": ca.fit_error}
        chans[name] = d
    doc: dict[str, Any] = {"rate_hz": rate_hz, "channels": chans}
    if source:
        doc["source"] = source
    if duration_s is not None:
        doc["duration_s"] = duration_s
    return doc


def _group_value(analysed: dict[str, ChannelAllan], group: str, term: str) -> float | None:
    vals = []
    for name, ca in analysed.items():
        if kind(name) != group or ca.fit is None or term not in ca.fit.terms:
            continue
        t = ca.fit.terms[term]
        # a term the data could not show is written as its one-sigma upper bound, not as 0
        vals.append(max(t.value, t.std) if not t.observed else t.value)
    if not vals:
        return None
    return float(np.sqrt(np.mean(np.square(vals))))


def _group_tau(analysed: dict[str, ChannelAllan], group: str) -> float | None:
    taus = []
    for name, ca in analysed.items():
        if kind(name) != group or ca.fit is None:
            continue
        if ca.fit.gm_tau_s is not None:
            taus.append(ca.fit.gm_tau_s)
        elif "tau_min_s" in ca.fit.readoff:
            # the flat bottom of the curve: bias correlation time of the order of that tau
            taus.append(ca.fit.readoff["tau_min_s"])
    return max(1.0, float(np.median(taus))) if taus else None


def noise_config(analysed: dict[str, ChannelAllan]) -> dict[str, float]:
    """[noise] keys (their usual units) from the fitted terms, RMS over the axes of each sensor."""
    out: dict[str, float] = {}
    keys = {
        ("accel", "N"): "accel_vrw_mps_sqrth",
        ("gyro", "N"): "gyro_arw_deg_sqrth",
        ("accel", "B"): "accel_bias_instability_mps2",
        ("gyro", "B"): "gyro_bias_instability_degph",
    }
    for (group, term), key in keys.items():
        v = _group_value(analysed, group, term)
        if v is not None:
            out[key] = v
    for group in ("accel", "gyro"):
        tau = _group_tau(analysed, group)
        if tau is not None:
            out[f"{group}_bias_tau_s"] = tau
    return out


ALL_TERMS = TERMS
