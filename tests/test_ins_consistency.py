"""Monte Carlo consistency of ins / ins-ukf on seeded simulated 3-D car drives (hills, turns, an outage).

pyins' convention (anchors.md 2b): RMS(error / sigma) < 1.5 per component for
position, velocity and attitude, and errors inside 3 sigma for >= 99 % of the
samples inside the GNSS outage.  The filter starts from truth plus an error
drawn from its own initial covariance, the IMU errors are drawn from the
model the filter assumes.  Runs are short and at 25 Hz to keep the test fast.
"""

from __future__ import annotations

import numpy as np
import pytest

from navd.estimation.sim.ins_sim import SimConfig, run_filter, sim_params, simulate

N_RUNS = 20
SKIP_S = 1.0  # the first second (P0 only) is not scored


def _monte_carlo(cfg: SimConfig, ukf: bool, cov_interval_s: float) -> tuple[np.ndarray, np.ndarray]:
    zs, outs = [], []
    for seed in range(N_RUNS):
        data = simulate(cfg, seed)
        r = run_filter(data, sim_params(cfg, cov_interval_s=cov_interval_s), seed, ukf=ukf)
        keep = r.t > SKIP_S
        zs.append(r.err[keep] / r.sigma[keep])
        outs.append(r.in_outage[keep])
    return np.concatenate(zs), np.concatenate(outs)


@pytest.mark.parametrize(
    ("ukf", "cfg", "cov_interval_s"),
    [
        # ins: covariance at the IMU rate; ins-ukf: sigma points every 0.2 s (its cost is ~49 mechanisations)
        (False, SimConfig(duration_s=150.0, imu_rate_hz=25.0, outages=((90.0, 120.0),)), 0.04),
        (True, SimConfig(duration_s=100.0, imu_rate_hz=25.0, outages=((60.0, 85.0),)), 0.2),
    ],
    ids=["ins", "ins-ukf"],
)
def test_monte_carlo_consistency(ukf: bool, cfg: SimConfig, cov_interval_s: float) -> None:
    z, out = _monte_carlo(cfg, ukf, cov_interval_s)
    rms = np.sqrt(np.mean(z**2, axis=0))
    names = ["pN", "pE", "pD", "vN", "vE", "vD", "attN", "attE", "attD"]
    assert np.all(rms < 1.5), dict(zip(names, rms.round(2), strict=True))
    # ... and not absurdly pessimistic either (a filter with inflated sigmas would pass the bound above)
    assert np.all(rms[:6] > 0.4), dict(zip(names, rms.round(2), strict=True))
    inside = np.mean(np.abs(z[out]) < 3.0, axis=0)
    assert out.sum() > 100
    assert np.all(inside >= 0.99), dict(zip(names, inside.round(4), strict=True))
