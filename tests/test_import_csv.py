"""`navd import csv DIR` with the neutral CSV layout."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from navd.cli import main
from navd.importers.csv_dataset import import_csv
from navd.model.errors import UsageError
from navd.model.samples import GnssFix, ImuSample, ReferencePose, WheelSpeed
from navd.recording.reader import open_recording

IMU = """t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps,mag_x_ut,mag_y_ut,mag_z_ut,comment
10.00,0.1,0.2,9.8,0.01,0.02,0.03,20,0,-40,a
10.02,0.3,0.2,9.7,0.01,0.02,0.03,20,0,-40,b
10.01,0.2,0.2,9.9,0.01,0.02,0.03,,,,c
10.03,abc,0.2,9.8,0.01,0.02,0.03,,,,bad number
"""
GNSS = """t_s,lat_deg,lon_deg,alt_m,vel_n_mps,vel_e_mps,vel_u_mps,h_std_m,quality,num_sats
10.0,40.1,-105.1,1600.5,3.0,4.0,0.1,1.5,1,9
11.0,,,,,,,,0,3
12.0,95.0,-105.1,1600.5,,,,,1,9
"""
WHEEL = """t_s,speed_mps,fl_mps,fr_mps,rl_mps,rr_mps
10.0,,1.0,1.1,1.2,1.4
10.5,2.0,,,,
"""
REFERENCE = """t_s,lat_deg,lon_deg,alt_m,vel_n_mps,vel_e_mps,vel_u_mps,heading_deg
10.0,40.1,-105.1,1600.4,3.0,4.0,0.0,53.1
"""


def _folder(tmp_path: Path, **files: str) -> Path:
    d = tmp_path / "ds"
    d.mkdir()
    for name, text in files.items():
        (d / f"{name}.csv").write_text(text)
    return d


def test_full_folder(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    d = _folder(tmp_path, imu=IMU, gnss=GNSS, wheel=WHEEL, reference=REFERENCE)
    with caplog.at_level("WARNING"):
        res = import_csv(d, tmp_path / "o.mcap")
    assert res.counts == {"/imu": 3, "/gnss/fix": 2, "/gnss/location": 1, "/odometry/wheel": 2, "/reference": 1}
    assert res.skipped == {"imu.csv": 1, "gnss.csv": 1}
    assert "line 5: accel_x_mps2 'abc' is not a number" in caplog.text
    assert "line 4: lat_deg: 95.0 is above the maximum 90" in caplog.text

    r = open_recording(res.path)
    imus: list[ImuSample] = [m.value for m in r.messages("/imu")]
    assert [s.t for s in imus] == [10.0, 10.01, 10.02]  # sorted into time order
    assert [s.seq for s in imus] == [0, 1, 2]
    assert imus[0].accel_mps2 == [0.1, 0.2, 9.8] and imus[0].mag_ut == [20.0, 0.0, -40.0]
    assert imus[1].mag_ut is None  # empty cells: missing
    fixes: list[GnssFix] = [m.value for m in r.messages("/gnss/fix")]
    assert fixes[0].vel_ne_mps == [3.0, 4.0] and fixes[0].speed_mps == pytest.approx(5.0)
    assert fixes[0].num_sats == 9 and fixes[0].h_std_m == 1.5
    assert fixes[1].quality == 0 and fixes[1].lat_deg is None  # no-fix epoch, never 0/0
    wheels: list[WheelSpeed] = [m.value for m in r.messages("/odometry/wheel")]
    assert wheels[0].wheels == ["fl", "fr", "rl", "rr"]
    assert wheels[0].speed_mps == pytest.approx(1.3)  # mean of the counted rear wheels (config default)
    assert wheels[1].speed_mps == 2.0 and wheels[1].wheel_mps == []
    (ref,) = [m.value for m in r.messages("/reference")]
    assert isinstance(ref, ReferencePose) and ref.vel_enu_mps == [4.0, 3.0, 0.0] and ref.heading_deg == 53.1
    opts = json.loads(r.metadata["navd"]["import_options"])
    assert opts["skipped_rows"] == {"imu.csv": 1, "gnss.csv": 1}


def test_minimal_folder_and_config(tmp_path: Path) -> None:
    d = _folder(tmp_path, imu=IMU.replace(",mag_x_ut,mag_y_ut,mag_z_ut", ""), gnss="t_s,lat_deg,lon_deg,alt_m\n10,1,2,3\n")
    cfg = tmp_path / "navd.toml"
    cfg.write_text("[imu]\nmounting_rpy_deg = [0.0, 0.0, 90.0]\n")
    out = tmp_path / "m.mcap"
    assert main(["import", "csv", str(d), "--out", str(out), "--config", str(cfg)]) == 0
    r = open_recording(out)
    assert r.config().imu.mounting_rpy_deg == [0.0, 0.0, 90.0]
    assert "/odometry/wheel" not in r.topics and "/reference" not in r.topics
    (fix,) = [m.value for m in r.messages("/gnss/fix")]
    assert fix.quality == 1 and fix.alt_m == 3.0


def test_missing_column_and_file(tmp_path: Path) -> None:
    d = _folder(tmp_path, imu=IMU, gnss="t_s,lat_deg,alt_m\n1,2,3\n")
    with pytest.raises(UsageError, match="gnss.csv: missing column lon_deg"):
        import_csv(d, tmp_path / "x.mcap")
    (d / "gnss.csv").unlink()
    with pytest.raises(UsageError, match="cannot read .*gnss.csv"):
        import_csv(d, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_all_rows_bad(tmp_path: Path) -> None:
    d = _folder(tmp_path, imu="t_s,accel_x_mps2,accel_y_mps2,accel_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n-1,0,0,0,0,0,0\n",
                gnss="t_s,lat_deg,lon_deg,alt_m\n1,2,3,4\n")
    with pytest.raises(UsageError, match="imu.csv: no usable rows .*t_s is negative"):
        import_csv(d, tmp_path / "x.mcap")


def test_hdop_column_and_the_no_accuracy_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """An hdop column is an accuracy (no warning); a fix with neither h_std_m nor hdop is counted in one warning."""
    gnss = "t_s,lat_deg,lon_deg,alt_m,hdop,quality\n10.0,40.1,-105.1,1600.5,1.3,1\n11.0,40.1,-105.1,1600.5,,2\n"
    d = _folder(tmp_path, imu=IMU, gnss=gnss)
    with caplog.at_level("WARNING"):
        res = import_csv(d, tmp_path / "o.mcap")
    fixes: list[GnssFix] = [m.value for m in open_recording(res.path).messages("/gnss/fix")]
    assert fixes[0].hdop == 1.3 and fixes[1].hdop is None
    lines = [r.getMessage() for r in caplog.records if "no accuracy in gnss.csv" in r.getMessage()]
    assert len(lines) == 1 and "DGPS 1 m / 0.2 m/s" in lines[0] and "for 1 of 2 fixes" in lines[0]
    assert json.loads(open_recording(res.path).metadata["navd"]["import_options"])["no_accuracy"] == lines[0]
