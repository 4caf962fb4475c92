"""The emulators' own behaviour: the MotionNode's console and encoding, its sample source, byte faults."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from emulators.byte_faults import Faults
from emulators.imu_sources import StaticSource
from emulators.motionnode import Emulator
from firmware_interface import sdk, units

ROOT = Path(__file__).resolve().parent.parent


def test_emulator_console_and_encoding() -> None:
    emu = Emulator("static", 100.0)
    assert emu.console("node.set_time_step(0.005) node.start()").ok
    assert emu.rate_hz == pytest.approx(200.0)
    assert not emu.console("node.set_time_step(abc)").ok
    frame, si = emu.encode_sample(0)
    msg = sdk.decode_payload("sensor", frame[4:])
    assert isinstance(msg, sdk.SensorMessage)
    a, g, m = units.sensor_to_si(msg.elements[0].values)
    assert (*a, *g, *m) == si
    assert si[2] == pytest.approx(9.80665, abs=0.1)


def test_static_source_noise_matches_thesis_tables() -> None:
    src = StaticSource(seed=3)
    xs = [src.sample(k, 100.0) for k in range(4000)]
    sd_ax = (sum(x[0] ** 2 for x in xs) / len(xs)) ** 0.5
    sd_gy = (sum(x[4] ** 2 for x in xs) / len(xs)) ** 0.5
    # white noise std = N * sqrt(rate): 0.06 m/s/sqrt(h) -> 0.01 m/s^2, 2.71 deg/sqrt(h) -> 0.45 deg/s at 100 Hz
    assert sd_ax == pytest.approx(0.06 / 60 * 10, rel=0.1)
    assert sd_gy == pytest.approx(math.radians(2.71 / 60 * 10), rel=0.1)


def test_faults_rates() -> None:
    f = Faults(flip_prob=0.01, seed=1)
    data = bytes(44)
    n = 5000
    damaged = sum(1 for _ in range(n) if f.apply(data) != data)
    assert f.counts["flipped"] == pytest.approx(0.01 * 44 * n, rel=0.1)
    assert damaged == f.counts["damaged_frames"]
    d = Faults(drop_prob=0.05, seed=2)
    total = sum(len(d.apply(data)) for _ in range(1000))
    assert total == 44 * 1000 - d.counts["dropped"]


@pytest.mark.parametrize("module", ["emulators.motionnode", "emulators.nmea"])
def test_emulator_command_lines(module: str) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0 and "pty" in out.stdout
