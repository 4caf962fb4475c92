"""Six-position accelerometer calibration and magnetometer hard/soft-iron fit on simulated sensors."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from navd.analysis.calibration import (
    G0,
    apply_accel,
    apply_mag,
    detect_static_poses,
    ellipsoid_fit,
    normal_gravity,
    sensor_matrix,
    six_position,
)
from navd.cli import main
from navd.config import loads

# the thesis' MotionNode six-position results (Table 2.1), m/s^2 and dimensionless
BIAS = np.array([-0.1418, 0.2275, -0.1060])
SCALE = np.array([-0.0043, -0.00079, -0.0019])
MG = G0 / 1000

UPDOWN = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _rot(rx: float, ry: float) -> np.ndarray:
    cx, sx, cy, sy = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry)
    return np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])


def _poses(dirs: np.ndarray, rng: np.random.Generator, mis: np.ndarray | None = None, tilt_deg: float = 3.0,
           n: int = 2000, noise: float = 0.02) -> np.ndarray:
    """Mean specific force of each static pose (hand-placed: a few degrees off the axes)."""
    t = sensor_matrix(SCALE, mis if mis is not None else np.zeros(3))
    out = []
    for d in dirs:
        true = _rot(*np.radians(rng.normal(0, tilt_deg, 2))) @ d * G0
        out.append((t @ true + BIAS + rng.normal(0, noise, (n, 3))).mean(axis=0))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_six_position_recovers_bias_and_scale(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cal = six_position(_poses(UPDOWN, rng))
    assert np.max(np.abs(cal.bias_mps2 - BIAS)) < 1 * MG  # within 1 mg
    assert np.max(np.abs(cal.scale - SCALE)) < 0.001  # within 0.1 %
    assert cal.rms_residual_mps2 < 1e-6  # 6 poses, 6 unknowns: exact
    # the correction brings every pose to |g|
    corr = apply_accel(cal.poses, cal.bias_mps2, cal.scale, cal.misalignment)
    np.testing.assert_allclose(np.linalg.norm(corr, axis=1), G0, rtol=1e-6)


def test_misalignment_needs_and_uses_more_poses() -> None:
    rng = np.random.default_rng(7)
    mis = np.array([0.004, -0.003, 0.002])
    dirs = np.vstack([UPDOWN, rng.normal(size=(12, 3))])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    poses = _poses(dirs, rng, mis=mis, n=5000, noise=0.01)
    with pytest.raises(ValueError, match="at least 9"):
        six_position(poses[:6], misalignment=True)
    cal = six_position(poses, misalignment=True)
    assert np.max(np.abs(cal.bias_mps2 - BIAS)) < 0.3 * MG
    assert np.max(np.abs(cal.scale - SCALE)) < 2e-4
    assert np.max(np.abs(cal.misalignment - mis)) < 5e-4
    assert np.all(cal.bias_std_mps2 > 0)
    # ignoring a real misalignment leaves residuals the full model does not have
    assert six_position(poses).rms_residual_mps2 > 5 * cal.rms_residual_mps2


def test_poses_must_cover_both_directions() -> None:
    rng = np.random.default_rng(3)
    p = _poses(UPDOWN, rng)
    p[1] = p[0]  # x never points down
    with pytest.raises(ValueError, match="axis x"):
        six_position(p)


def test_normal_gravity() -> None:
    assert normal_gravity(0.0) == pytest.approx(9.7803, abs=1e-4)
    assert normal_gravity(90.0) == pytest.approx(9.8322, abs=1e-4)
    assert normal_gravity(45.0, 1000.0) < normal_gravity(45.0)


def _auto_log(path: Path, rate: float = 50.0, seed: int = 0) -> None:
    """One log: six poses of 6 s each with 3 s of handling (rotation + jitter) between them."""
    rng = np.random.default_rng(seed)
    t_mat = sensor_matrix(SCALE, np.zeros(3))
    rows = []
    for d in UPDOWN:
        true = _rot(*np.radians(rng.normal(0, 2, 2))) @ d * G0
        for _ in range(int(6 * rate)):
            rows.append((t_mat @ true + BIAS + rng.normal(0, 0.02, 3), rng.normal(0, 0.002, 3)))
        for _ in range(int(3 * rate)):
            rows.append((t_mat @ true + BIAS + rng.normal(0, 1.5, 3), rng.normal(0, 0.8, 3)))
    with open(path, "w") as f:
        f.write("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for i, (a, g) in enumerate(rows):
            f.write(f"{i / rate:.3f}," + ",".join(f"{v:.6f}" for v in (*a, *g)) + "\n")


def test_auto_detects_poses_and_writes_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "six.csv"
    _auto_log(log)
    toml = tmp_path / "navd.toml"
    assert main(["calibrate", "six-position", "--auto", str(log), "--json", "--to-config", str(toml)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["poses"] == 6 and len(doc["static_intervals"]) == 6
    assert np.max(np.abs(np.array(doc["accel_bias_mps2"]) - BIAS)) < 1 * MG
    assert np.max(np.abs(np.array(doc["accel_scale"]) - SCALE)) < 0.001
    cfg = loads(toml.read_text())
    assert cfg.calibration.accel_bias_mps2 == pytest.approx(doc["accel_bias_mps2"], abs=1e-6)
    assert tomllib.loads(toml.read_text())["calibration"]["accel_scale"] == pytest.approx(doc["accel_scale"], abs=1e-6)


def test_detect_static_poses_direct() -> None:
    rate = 100.0
    rng = np.random.default_rng(1)
    quiet = rng.normal(0, 0.01, (int(5 * rate), 3)) + [0, 0, -G0]
    moving = rng.normal(0, 2.0, (int(2 * rate), 3))
    quiet2 = rng.normal(0, 0.01, (int(5 * rate), 3)) + [G0, 0, 0]
    segs = detect_static_poses(np.vstack([quiet, moving, quiet2]), rate)
    assert len(segs) == 2
    assert segs[0][0] < 100 and 400 < segs[0][1] <= 500 and 700 <= segs[1][0] < 800


def test_per_pose_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(5)
    files = []
    for k, mean in enumerate(_poses(UPDOWN, rng, n=1)):
        p = tmp_path / f"pose{k}.csv"
        with open(p, "w") as f:
            f.write("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
            for i in range(200):
                a = mean + rng.normal(0, 0.02, 3)
                f.write(f"{i / 100:.2f},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},0,0,0\n")
        files.append(str(p))
    assert main(["calibrate", "six-position", *files]) == 0
    out = capsys.readouterr().out
    assert "[calibration]" in out and "accel_bias_mps2" in out
    assert main(["calibrate", "six-position", *files[:5]]) == 2
    assert "at least 6" in capsys.readouterr().err


# --------------------------------------------------------------------------- magnetometer

W_TRUE = np.array([[1.08, 0.04, -0.03], [0.04, 0.95, 0.05], [-0.03, 0.05, 1.02]])
V_TRUE = np.array([12.0, -30.0, 5.5])


def _mag_samples(rng: np.random.Generator, n: int = 3000, field: float = 50.0, noise: float = 0.1) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return (W_TRUE @ (u * field).T).T + V_TRUE + rng.normal(0, noise, (n, 3))


def test_magnetometer_fit_recovers_hard_and_soft_iron() -> None:
    rng = np.random.default_rng(11)
    m = _mag_samples(rng)
    cal = ellipsoid_fit(m, field_ut=50.0)
    assert np.max(np.abs(cal.hard_iron_ut - V_TRUE) / np.linalg.norm(V_TRUE)) < 0.01
    assert np.max(np.abs(cal.soft_iron - W_TRUE)) < 0.01  # 1 % of the unit diagonal
    assert cal.residual_rms_ut < 0.2 and cal.coverage == 1.0
    h = apply_mag(m, cal.hard_iron_ut, cal.soft_iron)
    assert np.std(np.linalg.norm(h, axis=1)) < 0.2
    # without the field magnitude: the shape is fixed up to scale (det W = 1)
    free = ellipsoid_fit(m)
    scale = np.linalg.det(W_TRUE) ** (1 / 3)
    assert np.max(np.abs(free.soft_iron * scale - W_TRUE)) < 0.01
    assert free.field_ut == pytest.approx(50.0 * scale, rel=0.01)


def test_magnetometer_cli_and_poor_coverage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(2)
    m = _mag_samples(rng, n=800)
    p = tmp_path / "mag.csv"
    with open(p, "w") as f:
        f.write("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps,mag_x_ut,mag_y_ut,mag_z_ut\n")
        for i, v in enumerate(m):
            f.write(f"{i / 50:.2f},0,0,-9.8,0,0,0,{v[0]:.4f},{v[1]:.4f},{v[2]:.4f}\n")
    assert main(["calibrate", "magnetometer", str(p), "--field-ut", "50", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert np.allclose(doc["mag_hard_iron_ut"], V_TRUE, atol=0.3)
    assert len(doc["mag_soft_iron"]) == 9 and doc["coverage"] == 1.0
    with pytest.raises(ValueError):
        ellipsoid_fit(m[:5])
