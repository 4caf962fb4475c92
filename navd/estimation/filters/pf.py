"""Particle filter on the UKF's 9-state model (seed-brief section 6.7).

The same model functions as :class:`navd.estimation.filters.planar_ukf.UkfFilter`; the
sigma-point core is replaced by :class:`ParticleCore`: particles propagated
through the model with sampled process noise (vectorised over particles),
Gaussian likelihood weights, systematic resampling when the effective sample
size drops below ``[pf] ess_threshold`` x N, and a small roughening jitter
after resampling (against sample impoverishment).  Deterministic: the random
generator is seeded from ``[engine] seed``.  A research tool, as in the thesis.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from navd.estimation.base import (
    FilterParams,
    FilterSetup,
    NavFilter,
    UpdateResult,
    gate_test,
    register_filter,
)
from navd.estimation.filters.planar_ukf import PSI, UkfFilter, UkfParams
from navd.estimation.geo import wrap_pi


def systematic_resample(weights: np.ndarray, u0: float) -> np.ndarray:
    """Indices of a systematic resampling with one uniform offset u0 in [0, 1)."""
    n = len(weights)
    c = np.cumsum(weights)
    c[-1] = 1.0
    return np.searchsorted(c, (u0 + np.arange(n)) / n)


class ParticleCore:
    """Weighted particle set with the same predict/update interface as the UKF core."""

    def __init__(self, n_state: int, n_particles: int, seed: int, ess_threshold: float, roughening: float,
                 angles: tuple[int, ...] = ()) -> None:
        self.n = n_state
        self.N = n_particles
        self.rng = np.random.default_rng(seed)
        self.ess_threshold = ess_threshold
        self.roughening = roughening
        self.angles = list(angles)
        self.X = np.zeros((n_particles, n_state))
        self.w = np.full(n_particles, 1.0 / n_particles)
        self.x = np.zeros(n_state)
        self.P = np.eye(n_state)
        self.P0 = np.eye(n_state)
        self.resets = 0
        self.resamples = 0
        self.ess = float(n_particles)
        self.on_reset: Callable[[str], None] | None = None
        self._q_ref: np.ndarray | None = None
        self._q_sqrt = np.zeros((n_state, n_state))
        self._q_roots: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @staticmethod
    def _sqrt(P: np.ndarray) -> np.ndarray:
        vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
        return vecs * np.sqrt(np.clip(vals, 0.0, None))

    def reinit(self, rows: tuple[int, ...] | None = None) -> None:
        """Draw particles from N(x, P) (all rows, or only ``rows`` keeping the others)."""
        if rows is None:
            L = self._sqrt(self.P)
            self.X = self.x + self.rng.standard_normal((self.N, self.n)) @ L.T
            self.w = np.full(self.N, 1.0 / self.N)
        else:
            for i in rows:
                self.X[:, i] = self.x[i] + math.sqrt(max(self.P[i, i], 0.0)) * self.rng.standard_normal(self.N)
        self._moments()

    def _moments(self) -> None:
        w = self.w
        x = w @ self.X
        d = self.X - x
        for i in self.angles:
            x[i] = math.atan2(float(w @ np.sin(self.X[:, i])), float(w @ np.cos(self.X[:, i])))
            d[:, i] = (self.X[:, i] - x[i] + math.pi) % (2.0 * math.pi) - math.pi
        self.x = x
        self.P = (d.T * w) @ d

    def predict(self, fx: Callable[[np.ndarray], np.ndarray], Q: np.ndarray) -> None:
        # the model's Q matrices are cached per dt and never modified in place: so is their root, per
        # matrix (the steps' dt alternate between a few values: the last one alone missed every other time)
        if Q is not self._q_ref:
            hit = self._q_roots.get(id(Q))
            if hit is None or hit[0] is not Q:
                if len(self._q_roots) > 64:
                    self._q_roots.clear()
                hit = self._q_roots[id(Q)] = (Q, self._sqrt(Q))  # (Q kept: its id stays its own)
            self._q_ref, self._q_sqrt = Q, hit[1]
        L = self._q_sqrt
        self.X = fx(self.X) + self.rng.standard_normal((self.N, self.n)) @ L.T
        for i in self.angles:
            self.X[:, i] = (self.X[:, i] + math.pi) % (2.0 * math.pi) - math.pi
        self._moments()

    def update(self, hx: Callable[[np.ndarray], np.ndarray], z: np.ndarray, R: np.ndarray, kind: str,
               gate: float, z_angles: tuple[int, ...] = ()) -> UpdateResult:
        Z = hx(self.X)
        zp = self.w @ Z
        dz = Z - zp
        S = (dz.T * self.w) @ dz + R
        y = z - zp
        for i in z_angles:
            y[i] = wrap_pi(float(y[i]))
        res = gate_test(kind, y, S, gate)
        if not res.accepted:
            return res
        r = z - Z
        for i in z_angles:
            r[:, i] = (r[:, i] + math.pi) % (2.0 * math.pi) - math.pi
        Ri = np.linalg.inv(R)
        ll = -0.5 * np.einsum("ij,jk,ik->i", r, Ri, r)
        w = self.w * np.exp(ll - ll.max())
        tot = float(w.sum())
        if not math.isfinite(tot) or tot <= 0.0:
            self.resets += 1
            w = np.full(self.N, 1.0 / self.N)
            if self.on_reset is not None:
                self.on_reset("particle weights degenerate: reset to uniform")
        else:
            w = w / tot
        self.w = w
        self.ess = 1.0 / float(np.sum(w * w))
        if self.ess < self.ess_threshold * self.N:
            self._resample()
        self._moments()
        return res

    def _resample(self) -> None:
        """Systematic resampling + regularisation (Musso et al.): jitter drawn from the weighted
        posterior covariance scaled by the optimal Gaussian-kernel bandwidth h x ``roughening``,
        so the cloud keeps the posterior spread instead of collapsing onto a few points; the
        resampled cloud is first shrunk towards its mean (Liu-West) so the spread is not inflated."""
        self._moments()
        L = self._sqrt(self.P)
        m = self.x.copy()
        idx = systematic_resample(self.w, float(self.rng.random()))
        self.X = self.X[idx]
        self.w = np.full(self.N, 1.0 / self.N)
        self.resamples += 1
        if self.roughening > 0:
            h = min((4.0 / (self.N * (self.n + 2))) ** (1.0 / (self.n + 4)) * self.roughening, 0.99)
            # Liu-West shrinkage towards the mean keeps the covariance: (1 - h^2) P + h^2 P = P
            d = self.X - m
            for i in self.angles:
                d[:, i] = (d[:, i] + math.pi) % (2.0 * math.pi) - math.pi
            a = math.sqrt(1.0 - h * h)
            self.X = m + a * d + (self.rng.standard_normal(self.X.shape) @ L.T) * h
            for i in self.angles:
                self.X[:, i] = (self.X[:, i] + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PfParams(FilterParams):
    """Parameters of the particle filter: ``[pf]`` of the config and the UKF model it runs."""

    particles: int  # number of particles
    ess_threshold: float  # resample when ESS < this x particles
    roughening: float  # jitter after resampling, x the optimal kernel bandwidth (0 = none)
    model: UkfParams  # the 9-state model (the UKF's parameters)


class PfFilter(UkfFilter):
    name = "pf"

    def __init__(self, setup: FilterSetup) -> None:
        p = setup.params_as(PfParams)
        super().__init__(setup, p.model)
        self.core = ParticleCore(9, p.particles, setup.seed, p.ess_threshold, p.roughening, angles=(PSI,))
        self.core.on_reset = lambda d: self._event("filter.reset", "pf: " + d)

    def solution(self):  # type: ignore[no-untyped-def]
        sol = super().solution()
        sol.extra["ess"] = self.core.ess
        sol.extra["resamples"] = float(self.core.resamples)
        return sol


def _factory(setup: FilterSetup) -> NavFilter:
    return PfFilter(setup)


register_filter("pf", _factory, PfParams)
