"""Monte Carlo consistency of ins through the Engine on seeded simulated car drives (turns, a stop, an outage).

The simulated sensors go through the same Engine and scoring as ``navd
evaluate`` (:mod:`navd.study.sim_inputs`): the engine levels at the
initial stop, takes the heading from the GNSS course and runs its GNSS policy;
the configuration matches the simulator's IMU error model.  Scored against the
truth: the horizontal position and velocity errors normalised by the published
stds (NavState.std is the per-axis std, so the horizontal error has
sqrt(2) std) inside a 30 s outage.  Measured through the Engine (4 seeds,
25 Hz): RMS 1.47 (position) and 1.39 (velocity), all position and 97 % of the
velocity samples inside 3 sigma.  pyins' convention (RMS < 1.5 per component)
was met by the filter alone started from its own P0; the Engine's alignment
adds its own error, hence the bounds below.  Level roads: see docs/ins.md
for what hills do through the engine.
"""

from __future__ import annotations

import math

import numpy as np

from navd.analysis.metrics import interpolate
from navd.estimation.sim.ins_sim import SimConfig, simulate
from navd.study import evaluate
from navd.study.outages import Outage
from navd.study.sim_inputs import sim_config, sim_inputs

N_RUNS = 4
CFG = SimConfig(duration_s=120.0, imu_rate_hz=25.0, stop_s=15.0, hills=False)
OUTAGE = Outage(80.0, 110.0, "custom")


def test_monte_carlo_consistency_through_the_engine() -> None:
    zp, zv = [], []
    for seed in range(N_RUNS):
        inp = sim_inputs(simulate(CFG, seed), sim_config(CFG))
        r = evaluate.run_filter("ins", inp, [OUTAGE])
        assert r.error is None and len(r.cases) == 1
        tr = r.cases[0].track
        ref, ok = interpolate(inp.reference, tr.t_s)
        assert ok.sum() > 600  # 25 Hz states over the 30 s outage
        zp.append(np.hypot(*(tr.en_m[ok] - ref.en_m).T) / (math.sqrt(2.0) * tr.pos_std_m[ok]))
        zv.append(np.hypot(*(tr.vel_en_mps[ok] - ref.vel_en_mps).T) / (math.sqrt(2.0) * tr.vel_std_mps[ok]))
    p, v = np.concatenate(zp), np.concatenate(zv)
    rms = (float(np.sqrt(np.mean(p**2))), float(np.sqrt(np.mean(v**2))))
    assert max(rms) < 1.8, rms
    # ... and not absurdly pessimistic either (a filter with inflated sigmas would pass the bound above)
    assert min(rms) > 0.6, rms
    inside = (float(np.mean(p < 3.0)), float(np.mean(v < 3.0)))
    assert min(inside) >= 0.95, inside
