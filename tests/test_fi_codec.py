"""Unit tests of firmware_interface: units, clock unwrapping, sequence gaps, commands, XML helpers."""

from __future__ import annotations

import math

import pytest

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
