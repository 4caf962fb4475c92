"""Allan deviation: agreement with allantools, EDF/confidence, noise-term recovery, `navd allan`."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import allantools
import numpy as np
import pytest
from allantools import ci as at_ci

from navd.analysis.allan import allan, edf_overlapping, tau_factors
from navd.analysis.noise_fit import fit_noise
from navd.analysis.simulate import imu_noise
from navd.cli import main

DEG = math.pi / 180


@pytest.fixture(scope="module")
def data() -> np.ndarray:
    rng = np.random.default_rng(42)
    n = 200_000
    white = rng.normal(size=(n, 3)) * np.array([0.01, 0.02, 0.005])
    walk = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 1e-5
    return white + walk + np.array([0.3, -9.8, 1e-3])  # large means stress the cumulative sums


@pytest.mark.parametrize("spacing", ["octave", "dense"])
def test_matches_allantools_oadev(data: np.ndarray, spacing: str) -> None:
    rate = 100.0
    r = allan(data, rate, taus=spacing)
    assert r.adev.shape == (r.taus_s.size, 3)
    for c in range(3):
        taus, ad, _, ns = allantools.oadev(data[:, c], rate=rate, data_type="freq", taus=r.taus_s)
        np.testing.assert_allclose(taus, r.taus_s)
        np.testing.assert_allclose(r.adev[:, c], ad, rtol=1e-6)
        np.testing.assert_array_equal(r.n_terms, ns)


def test_single_channel_and_explicit_taus(data: np.ndarray) -> None:
    r = allan(data[:, 0], 50.0, taus=[0.02, 0.1, 1.0, 10.0, 10.0])
    assert list(r.m) == [1, 5, 50, 500]
    _, ad, _, _ = allantools.oadev(data[:, 0], rate=50.0, data_type="freq", taus=r.taus_s)
    np.testing.assert_allclose(r.adev[:, 0], ad, rtol=1e-6)


def test_edf_and_interval_match_sp1065() -> None:
    n_phase, m = 100_001, np.array([1, 2, 10, 100, 1000])
    for alpha in (2, 0, -1, -2):
        ours = edf_overlapping(n_phase, m, np.full((m.size, 1), alpha))[:, 0]
        ref = [at_ci.edf_simple(n_phase, int(mj), alpha) for mj in m]
        np.testing.assert_allclose(ours, np.maximum(ref, 1.0), rtol=1e-12)
    rng = np.random.default_rng(0)
    x = rng.normal(size=20_000)
    r = allan(x, 10.0)
    for i in (0, 5, 10):
        lo, hi = at_ci.confidence_interval(r.adev[i, 0], r.edf[i, 0])
        assert r.adev_lo[i, 0] == pytest.approx(lo, rel=1e-9)
        assert r.adev_hi[i, 0] == pytest.approx(hi, rel=1e-9)
        assert r.adev_lo[i, 0] < r.adev[i, 0] < r.adev_hi[i, 0]
    # white noise: the 1-sigma band holds the theoretical sigma / sqrt(tau) at most taus
    theory = 1.0 / np.sqrt(r.taus_s * 10.0)
    inside = (r.adev_lo[:, 0] <= theory) & (theory <= r.adev_hi[:, 0])
    assert inside.mean() > 0.5


def test_tau_factors_bounds() -> None:
    m = tau_factors(1000, "octave")
    assert m[0] == 1 and m[-1] <= 250
    assert tau_factors(1000, "all").size == 250
    with pytest.raises(ValueError):
        tau_factors(3)
    with pytest.raises(ValueError):
        tau_factors(1000, "weekly")


# a MEMS gyro whose three terms all show in 3 h (K as the thesis' MotionNode x gyro, 275 deg/h/sqrt(h));
# over 20 seeds the fit's worst errors were N 2 %, B 5 %, K 8 %
N_TRUE = 0.15 * DEG / 60  # 0.15 deg/sqrt(h) in rad/sqrt(s)
B_TRUE = 10 * DEG / 3600  # 10 deg/h in rad/s
K_TRUE = 300 * DEG / 3600 / 60  # 300 deg/h/sqrt(h) in rad/s/sqrt(s)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fit_recovers_simulated_terms(seed: int) -> None:
    """3 h at 10 Hz (the terms are rate independent): N, K within 10 %, B within 25 %."""
    rate = 10.0
    x = imu_noise(int(3 * 3600 * rate), rate, n_wn=N_TRUE, b=B_TRUE, k=K_TRUE, seed=seed)
    r = allan(x, rate)
    fit = fit_noise(r.taus_s, r.avar[:, 0], r.edf[:, 0], "gyro")
    t = fit.terms
    assert t["N"].value_si == pytest.approx(N_TRUE, rel=0.10)
    assert t["K"].value_si == pytest.approx(K_TRUE, rel=0.10)
    assert t["B"].value_si == pytest.approx(B_TRUE, rel=0.25)
    assert t["N"].unit == "deg/sqrt(h)" and t["N"].value == pytest.approx(t["N"].value_si * 60 / DEG)
    assert t["B"].unit == "deg/h" and t["K"].unit == "deg/h/sqrt(h)"
    assert t["N"].observed and t["B"].observed and t["K"].observed
    assert fit.gm_tau_s is None  # no Gauss-Markov term was simulated: none is claimed
    assert 0 < t["N"].std < 0.1 * t["N"].value


def test_fit_flags_terms_the_data_cannot_show() -> None:
    """30 min of white noise: N is seen, K is not (its value is at most its upper bound)."""
    rate = 20.0
    x = imu_noise(int(1800 * rate), rate, n_wn=0.06 / 60, seed=4)
    r = allan(x, rate)
    fit = fit_noise(r.taus_s, r.avar[:, 0], r.edf[:, 0], "accel")
    assert fit.terms["N"].value == pytest.approx(0.06, rel=0.05)
    assert fit.terms["N"].unit == "m/s/sqrt(h)"
    assert not fit.terms["K"].observed


def test_fit_finds_gauss_markov() -> None:
    rate = 10.0
    x = imu_noise(int(2 * 3600 * rate), rate, n_wn=0.02 / 60, gm_std=0.004, gm_tau_s=20.0, seed=5)
    r = allan(x, rate, taus="dense")
    fit = fit_noise(r.taus_s, r.avar[:, 0], r.edf[:, 0], "accel")
    assert fit.gm_tau_s is not None and 8.0 < fit.gm_tau_s < 50.0
    assert fit.terms["GM"].value_si == pytest.approx(0.004, rel=0.35)


def _neutral_csv(path: Path, rate: float, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    acc = rng.normal(0, 0.02, (n, 3)) + np.array([0.0, 0.0, -9.81])
    gyr = rng.normal(0, 0.002, (n, 3))
    with open(path, "w") as f:
        f.write("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for i in range(n):
            f.write(f"{t[i]:.4f},{acc[i, 0]:.6f},{acc[i, 1]:.6f},{acc[i, 2]:.6f},{gyr[i, 0]:.7f},{gyr[i, 1]:.7f},{gyr[i, 2]:.7f}\n")


def test_cli_json_shape_and_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "imu.csv"
    _neutral_csv(csv, 50.0, 20_000)
    toml = tmp_path / "navd.toml"
    toml.write_text("# mine\n[noise]\ngyro_bias_tau_s = 99.0 # keep comment\nvehicle_accel_bias_tau_s = 33.0\n\n[zvu]\nenabled = false\n")
    assert main(["allan", str(csv), "--json", "--to-config", str(toml)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rate_hz"] == pytest.approx(50.0)
    assert list(doc["channels"]) == ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]
    gx = doc["channels"]["gyro_x"]
    assert gx["unit"] == "rad/s" and doc["channels"]["accel_x"]["unit"] == "m/s^2"
    n = len(gx["taus_s"])
    assert n > 5 and len(gx["adev"]) == len(gx["adev_lo"]) == len(gx["adev_hi"]) == n
    assert all(lo < a < hi for lo, a, hi in zip(gx["adev_lo"], gx["adev"], gx["adev_hi"], strict=True))
    for term in ("N", "B", "K"):
        assert set(gx["terms"][term]) >= {"value", "unit", "std"}
    # white gyro noise of 0.002 rad/s at 50 Hz: N = 0.002 / sqrt(50) rad/sqrt(s)
    assert gx["terms"]["N"]["value"] == pytest.approx(0.002 / math.sqrt(50) * 60 / DEG, rel=0.1)
    text = toml.read_text()
    assert text.startswith("# mine\n[noise]\n")  # other lines and sections are kept
    cfg = tomllib.loads(text)
    assert cfg["zvu"]["enabled"] is False and cfg["noise"]["vehicle_accel_bias_tau_s"] == 33.0
    assert cfg["noise"]["gyro_arw_deg_sqrth"] == pytest.approx(gx["terms"]["N"]["value"], rel=0.1)
    assert cfg["noise"]["gyro_bias_tau_s"] != 99.0


def test_cli_text_plot_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "imu.csv"
    _neutral_csv(csv, 50.0, 5000)
    png = tmp_path / "allan.png"
    assert main(["allan", str(csv), "--channels", "gyro", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "gyro_x" in out and "accel_x" not in out and "deg/sqrt(h)" in out
    assert png.stat().st_size > 10_000
    assert main(["allan", str(csv), "--channels", "mag"]) == 2
    assert "mag_x" in capsys.readouterr().err
    assert main(["allan", str(tmp_path / "missing.csv")]) == 2
    assert main(["allan", str(csv), "--json", "--to-config", "-"]) == 2
    assert main(["allan", str(csv), "--terms", "N,X"]) == 2
