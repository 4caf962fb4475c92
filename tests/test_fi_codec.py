"""Unit tests of firmware_interface: units, clock unwrapping, sequence gaps, commands, emulator encoding."""

from __future__ import annotations

import math

import pytest

from emulators.imu_sources import StaticSource
from emulators.motionnode import Emulator, Faults
from firmware_interface import commands, sdk, units
from firmware_interface.clock import ClockUnwrapper, SequenceTracker


def test_sensor_units_to_si_and_back() -> None:
    vals = (0.0, 0.0, 1.0, 20.0, 4.0, -48.0, 90.0, -180.0, 0.5)
    a, g, m = units.sensor_to_si(vals)
    assert a == pytest.approx((0, 0, 9.80665))
    assert g == pytest.approx((math.pi / 2, -math.pi, math.radians(0.5)))
    assert m == (20.0, 4.0, -48.0)
    assert units.si_to_sensor(a, g, m) == pytest.approx(vals)


def test_raw_nominal_scale() -> None:
    counts = units.sensor_to_raw((0.0, 1.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert counts[0] in (2047, 2048) and counts[2] == 0
    back = units.raw_to_sensor(counts)
    assert back[1] == pytest.approx(1.0, abs=4.0 / 4095)
    assert units.legacy_temperature_c(4095) == pytest.approx(280.0)


def test_clock_unwrap_wrap_and_reset() -> None:
    c = ClockUnwrapper(modulus=65536, tick_s=0.001)
    ts = [c.update(v) for v in (65000, 65500, 100, 600)]
    assert ts == pytest.approx([65.0, 65.5, 65.636, 66.136])
    assert c.wraps == 1
    c.update(500)  # a small step back: a reset, time stays monotonic
    assert c.resets == 1 and c.update(700) >= ts[-1]


def test_sequence_tracker() -> None:
    s = SequenceTracker(modulus=256)
    assert s.update(250) is None
    r = s.update(253)
    assert r is not None and r.missing == 2
    assert s.update(254) is None
    r = s.update(2)  # wraps: 255, 0, 1 missing
    assert r is not None and r.missing == 3
    r = s.update(2)
    assert r is not None and r.missing == 0 and s.duplicates == 1


def test_console_commands() -> None:
    lua = commands.configure_lua(200, 8)
    assert "node.set_time_step(0.005)" in lua and "node.set_gselect(8)" in lua
    frame = commands.console_chunk(lua)
    assert int.from_bytes(frame[:4], "big") == len(lua)
    reply = commands.decode_console_reply(commands.encode_console_reply(commands.ConsoleReply(0, "ok"))[4:])
    assert reply.ok and reply.text == "ok"
    assert commands.nearest_sdk_rate(250) == 200


def test_xml_helpers() -> None:
    req = sdk.configurable_request_xml(["a", "m", "g", "timestamp"]).text
    assert sdk.parse_configurable_request(req) == ["a", "m", "g", "timestamp"]
    assert sdk.channel_offsets(["Gq", "a", "timestamp"]) == {"Gq": (0, 4), "a": (4, 3), "timestamp": (7, 1)}
    with pytest.raises(sdk.CodecError):
        sdk.encode_frame(b"")
    with pytest.raises(sdk.CodecError):
        sdk.decode_payload("sensor", b"\x01" * 39)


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
