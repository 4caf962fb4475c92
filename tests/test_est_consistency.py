"""Monte Carlo consistency on seeded simulated car drives (pyins-style): normalised errors and NIS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navd.config import Config
from navd.estimation.engine.engine import Engine
from navd.estimation.noise import ImuNoise
from navd.estimation.sim.drive import simulate_drive
from navd.model.samples import NavState

# chi-square 95 % quantiles for 1 and 2 degrees of freedom
CHI2_95 = {1: 3.841458820694124, 2: 5.991464547107979}
SEEDS = (11, 12, 13)


def _run(name: str) -> tuple[float, float, float, int]:
    cfg = Config()
    noise = ImuNoise.from_config(cfg.noise)
    zv: list[float] = []
    zh: list[float] = []
    nis_ok: list[bool] = []
    for seed in SEEDS:
        drive = simulate_drive(seed, noise)
        eng = Engine(cfg, name)
        eng.update_log = []
        for s in drive.samples():
            eng.push(s)
        for o in eng.finish():
            if not isinstance(o, NavState) or o.mode != "navigating":
                continue
            i = int(round(o.t * 100.0))
            v, psi = drive.truth_speed[i], drive.truth_heading[i]
            sv = o.std.velocity_mps
            zv += [(o.vel_enu_mps[0] - v * math.sin(psi)) / sv, (o.vel_enu_mps[1] - v * math.cos(psi)) / sv]
            if v > 3.0:
                assert o.heading_deg is not None
                dpsi = (math.radians(o.heading_deg) - psi + math.pi) % (2 * math.pi) - math.pi
                zh.append(dpsi / math.radians(o.std.heading_deg))
        for _, r in eng.update_log:
            if r.kind in ("gnss.pos", "gnss.vel", "gnss.speed", "gnss.course"):
                nis_ok.append(r.nis <= CHI2_95[r.dof])
    return (float(np.sqrt(np.mean(np.square(zv)))), float(np.sqrt(np.mean(np.square(zh)))),
            float(np.mean(nis_ok)), len(nis_ok))


@pytest.mark.parametrize("name", ["ekf", "aekf", "ukf"])
def test_monte_carlo_consistency(name: str) -> None:
    rms_v, rms_h, nis_frac, n = _run(name)
    assert n > 500
    assert rms_v < 1.5, f"velocity RMS(err/sigma) {rms_v:.2f}"
    assert rms_h < 1.5, f"heading RMS(err/sigma) {rms_h:.2f}"
    assert nis_frac >= 0.90, f"NIS inside chi2 95% for {nis_frac:.1%}"
    # and not absurdly pessimistic either (a filter with huge sigma would pass the above)
    assert rms_v > 0.3 and rms_h > 0.3
