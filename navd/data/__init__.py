"""Data bundled with navd: the demo/test drive (BSD-3, see LICENSE.GNSS_IMU beside it)."""

from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent


def bundled_drive_path() -> Path:
    """The imported rtklibexplorer drive_0708 as navd MCAP (100 Hz IMU, 1 Hz GNSS, 4 Hz RTK reference)."""
    return DATA_DIR / "drive_0708.mcap"


def bundled_drive_source_dir() -> Path:
    """The original drive files (imu_1934.csv, .tag, gnss_1934_sf.pos) with their license."""
    return DATA_DIR / "rtklibexplorer-drive-0708"
