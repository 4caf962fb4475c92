"""Supervisor/config rules with a physical model: the wheel-speed epoch std, the start gyro bias std,
the adaptive-vibration gate (numbers from the formulas in their docstrings)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from navd import config as navd_config
from navd.config.filters import adaptive_vibration_usable
from navd.estimation.engine.supervisor import standstill_bias_std, wheel_epoch_std_mps
from navd.importers.kingston import drive_config


def test_wheel_epoch_std() -> None:
    assert wheel_epoch_std_mps(None, 1.0, 5.0) == 0.0
    # 1 Hz OBD speed, braking at 1.5 m/s^2: 1.5 x 1/sqrt(12)
    assert wheel_epoch_std_mps((0.0, 10.0), 1.0, 8.5) == pytest.approx(1.5 / math.sqrt(12.0))
    # 100 Hz CAN wheel speed at the same deceleration: a hundred times less
    assert wheel_epoch_std_mps((0.0, 10.0), 0.01, 9.985) == pytest.approx(0.015 / math.sqrt(12.0))
    assert wheel_epoch_std_mps((0.0, 10.0), 3.0, 5.0) == 0.0  # a gap says nothing of the rate
    assert wheel_epoch_std_mps((1.0, 10.0), 1.0, 5.0) == 0.0  # same stamp


def test_standstill_bias_std_holds_the_earth_rate() -> None:
    degph = math.radians(1.0) / 3600.0
    assert standstill_bias_std(0.0) / degph == pytest.approx(15.04, abs=0.01)
    # HG1700: ARW 0.125 deg/sqrt(h) over a 1 s window = 7.5 deg/h of white noise
    arw = math.radians(0.125) / 60.0
    assert standstill_bias_std(arw / math.sqrt(1.0)) / degph == pytest.approx(math.hypot(7.5, 15.04), abs=0.01)


def test_adaptive_vibration_needs_steps_faster_than_the_vibration_band() -> None:
    base = navd_config.Config()
    assert adaptive_vibration_usable(base)  # 100 Hz IMU, 50 Hz engine
    assert not adaptive_vibration_usable(drive_config(base))  # Kingston: 10 Hz
    slow_engine = dataclasses.replace(base, engine=dataclasses.replace(base.engine, rate_hz=10.0))
    assert not adaptive_vibration_usable(slow_engine)
