"""Bad config key, unreadable file, CSV missing column: exit 2 and a one-line reason naming it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from navd.cli import main
from navd.data import bundled_drive_source_dir


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    reasons = [ln for ln in err if ln.startswith("navd: error:")]
    assert len(reasons) == 1, err
    return reasons[0]


def test_bad_config_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "navd.toml"
    cfg.write_text("[imu]\nmountng_rpy_deg = [0, 0, 0]\n")
    assert main(["config", "--check", str(cfg)]) == 2
    line = _err(capsys)
    assert "[imu] mountng_rpy_deg: unknown key" in line and "mounting_rpy_deg" in line


def test_bad_config_value_names_allowed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "navd.toml"
    cfg.write_text('[recording]\ncompression = "gzip"\n')
    d = tmp_path / "ds"
    d.mkdir()
    assert main(["import", "csv", str(d), "--out", str(tmp_path / "o.mcap"), "--config", str(cfg)]) == 2
    line = _err(capsys)
    assert "[recording] compression" in line and "zstd, lz4, none" in line


def test_unreadable_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.mcap"
    assert main(["info", str(missing)]) == 2
    assert str(missing) in _err(capsys)
    notmcap = tmp_path / "text.mcap"
    notmcap.write_text("hello, not an mcap\n")
    assert main(["info", str(notmcap)]) == 2
    assert "not an MCAP file" in _err(capsys)
    assert main(["info", str(tmp_path)]) == 2
    assert "directory" in _err(capsys).lower()
    src = bundled_drive_source_dir()
    assert main(["import", "rtklib", str(tmp_path / "imu.csv"), str(src / "gnss_1934_sf.pos"),
                 "--out", str(tmp_path / "o.mcap")]) == 2
    assert "imu.csv" in _err(capsys)
    assert main(["config", "--check", str(tmp_path / "none.toml")]) == 2
    assert "none.toml" in _err(capsys)


def test_csv_missing_column(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    d.mkdir()
    (d / "imu.csv").write_text("t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps\n0,0,0,0,0,0\n")
    (d / "gnss.csv").write_text("t_s,lat_deg,lon_deg,alt_m\n0,1,2,3\n")
    # The real console script, as a user runs it.
    p = subprocess.run([sys.executable, "-m", "navd", "import", "csv", str(d), "--out", str(tmp_path / "o.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert lines == ["navd: error: imu.csv: missing column gyro_z_radps (required: t_s, accel_x_mps2, accel_y_mps2, "
                     "accel_z_mps2, gyro_x_radps, gyro_y_radps, gyro_z_radps)"]
