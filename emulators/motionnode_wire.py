"""The MotionNode emulator's wire encoding: one sample -> the bytes of a frame (no I/O, no state).

Motion SDK stream (Sensor, Raw, Preview, Configurable formats) or the legacy
direct-serial packets, with the values a perfect decoder recovers (float32 or
12-bit rounding and accelerometer saturation applied), so tests compare the
driver's output with what was really sent.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from emulators.imu_sources import Sample9
from firmware_interface import legacy, sdk
from firmware_interface.units import raw_to_sensor, sensor_to_raw, sensor_to_si, si_to_sensor

_F9 = struct.Struct("<9f")


@dataclass
class WireFormat:
    """What the emulated device sends: protocol, service format, device key, range, channels."""

    protocol: str = "sdk"
    fmt: str = "sensor"
    node_key: int = 1
    gselect: int = 8  # accelerometer range +/- g
    legacy_version: int = 10
    legacy_inferred_channels: bool = False
    channels: list[str] = field(default_factory=lambda: ["a", "m", "g", "timestamp"])


def encode_sample(w: WireFormat, v: Sample9, k: int, rate_hz: float) -> tuple[bytes, Sample9]:
    """Frame bytes for sample k with values v (SI) and the SI values a perfect decoder recovers from them."""
    sensor = list(si_to_sensor(v[0:3], v[3:6], v[6:9]))
    lim = 1.5 * w.gselect  # the accelerometer saturates a little above its range
    for i in range(3):
        sensor[i] = max(-lim, min(lim, sensor[i]))
    if w.protocol == "legacy-serial":
        counts = list(sensor_to_raw(sensor))
        if not w.legacy_inferred_channels:
            counts[3:9] = [0] * 6  # ORCA documents the accelerometer only ("MotionNode Accel")
        length = legacy.packet_length_for_version(w.legacy_version)
        pkt = legacy.LegacyPacket(tuple(counts), 1700)
        s = raw_to_sensor(counts)
        a, g, m = sensor_to_si(s)
        return legacy.encode_packet(pkt, length), (*a, *g, *m)
    key = w.node_key
    if w.fmt == "sensor":
        sensor = list(_F9.unpack(_F9.pack(*sensor)))
        frame = sdk.encode_frame(sdk.SENSOR_ELEMENT.pack(key, *sensor))
    elif w.fmt == "raw":
        rc = sensor_to_raw(sensor)
        sensor = list(raw_to_sensor(rc))
        frame = sdk.encode_frame(sdk.RAW_ELEMENT.pack(key, *rc))
    elif w.fmt == "preview":
        q = (1.0, 0.0, 0.0, 0.0)
        la = (sensor[0], sensor[1], sensor[2] - 1.0)
        vals = (*q, *q, 0.0, 0.0, 0.0, *la)
        frame = sdk.encode_frame(sdk.PREVIEW_ELEMENT.pack(key, *vals))
    else:
        vals_c: list[float] = []
        t = k / rate_hz
        for c in w.channels:
            if c == "a":
                vals_c += sensor[0:3]
            elif c == "m":
                vals_c += sensor[3:6]
            elif c == "g":
                vals_c += sensor[6:9]
            elif c == "timestamp":
                vals_c.append(t)
            elif c == "dt":
                vals_c.append(1.0 / rate_hz)
            else:
                vals_c += [0.0] * sdk.CHANNEL_WIDTH.get(c, 1)
        vals_c = list(struct.unpack(f"<{len(vals_c)}f", struct.pack(f"<{len(vals_c)}f", *vals_c)))
        frame = sdk.encode_message(sdk.ConfigurableMessage((sdk.ConfigurableElement(key, tuple(vals_c)),)))
        sensor = [vals_c[i] for i in range(9)] if w.channels[:3] == ["a", "m", "g"] else sensor
    a, g, m = sensor_to_si(sensor)
    return frame, (*a, *g, *m)


def legacy_serial_number(version: int) -> str:
    """A serial number encoding the firmware version the way ORCA reads it (index 3 digit, index 7 >= 1 -> v10)."""
    return "mn09000" + "1" if version >= 10 else f"mn0{version}0000"


def handshake(fmt: str, node_key: int) -> bytes:
    """What the SDK stream starts with: identity, then the device list (SDK23 mock server)."""
    return sdk.encode_message(sdk.identity_xml(fmt)) + sdk.encode_message(sdk.device_list_xml({node_key: "Node"}))


def take_frames(buf: bytearray) -> list[bytes]:
    """Complete framed messages at the start of buf (consumed); a bad length clears the buffer."""
    out = []
    while len(buf) >= 4:
        n = int.from_bytes(buf[:4], "big")
        if not 0 < n <= sdk.MAX_MESSAGE_LENGTH:
            buf.clear()
            break
        if len(buf) < 4 + n:
            break
        out.append(bytes(buf[4:4 + n]))
        del buf[:4 + n]
    return out
