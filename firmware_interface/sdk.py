"""Motion SDK stream codec (Motion Service TCP ports; navd's emulator also speaks it over a pty).

Every message is a 4-byte big-endian length N (1..65535) then N payload bytes.
A payload starting with ``<?xml`` is an XML message; otherwise it is binary
samples: little-endian elements ``uint32 key`` + values, for one of the
service formats (the format is known from the port / configuration, it is not
in the bytes).  Sources: SDK17 ``Client.cpp``/``Format.hpp``, SDK23
``mock_sdk_server.py`` (see PROTOCOL.md).  Pure functions, no I/O.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Final

MAX_MESSAGE_LENGTH: Final = 65535  # SDK17 Client MaximumMessageLength
XML_MAGIC: Final = b"<?xml"
LENGTH = struct.Struct(">I")

PORTS: Final = {"preview": 32079, "sensor": 32078, "raw": 32077, "configurable": 32076, "console": 32075}
FORMATS: Final = ("sensor", "raw", "preview", "configurable")

# Fixed element layouts (key + values), SDK17 Format.hpp.
SENSOR_ELEMENT = struct.Struct("<I9f")  # ax ay az (g) mx my mz (uT) gx gy gz (deg/s)
RAW_ELEMENT = struct.Struct("<I9h")  # same order, 12-bit counts in int16
PREVIEW_ELEMENT = struct.Struct("<I14f")  # Gq(wxyz) Lq(wxyz) r(xyz, rad) la(xyz, g)
CONFIGURABLE_HEAD = struct.Struct("<II")  # key, count; then count x float32
ELEMENT_SIZE: Final = {"sensor": SENSOR_ELEMENT.size, "raw": RAW_ELEMENT.size, "preview": PREVIEW_ELEMENT.size}
MAX_CONFIGURABLE_CHANNELS: Final = 1024


class CodecError(ValueError):
    """A payload that does not decode in the expected format (the stream decoder counts these)."""


@dataclass(frozen=True, slots=True)
class XmlMessage:
    """Identity, device list, channel request, or (navd emulator) console reply."""

    text: str


@dataclass(frozen=True, slots=True)
class SensorElement:
    key: int
    values: tuple[float, ...]  # 9: ax ay az [g], mx my mz [uT], gx gy gz [deg/s]


@dataclass(frozen=True, slots=True)
class SensorMessage:
    elements: tuple[SensorElement, ...]


@dataclass(frozen=True, slots=True)
class RawElement:
    key: int
    counts: tuple[int, ...]  # 9 x 12-bit counts [0, 4095], order as Sensor


@dataclass(frozen=True, slots=True)
class RawMessage:
    elements: tuple[RawElement, ...]


@dataclass(frozen=True, slots=True)
class PreviewElement:
    key: int
    values: tuple[float, ...]  # 14: Gq w x y z, Lq w x y z, r x y z [rad], la x y z [g]


@dataclass(frozen=True, slots=True)
class PreviewMessage:
    elements: tuple[PreviewElement, ...]


@dataclass(frozen=True, slots=True)
class ConfigurableElement:
    key: int
    values: tuple[float, ...]  # channels in the order of the XML request


@dataclass(frozen=True, slots=True)
class ConfigurableMessage:
    elements: tuple[ConfigurableElement, ...]


Message = XmlMessage | SensorMessage | RawMessage | PreviewMessage | ConfigurableMessage


# ---------------------------------------------------------------- framing
def encode_frame(payload: bytes) -> bytes:
    """Length-prefix one payload (1..65535 bytes)."""
    if not 0 < len(payload) <= MAX_MESSAGE_LENGTH:
        raise CodecError(f"payload length {len(payload)} outside 1..{MAX_MESSAGE_LENGTH}")
    return LENGTH.pack(len(payload)) + payload


def encode_payload(msg: Message) -> bytes:
    if isinstance(msg, XmlMessage):
        data = msg.text.encode("utf-8", errors="surrogateescape")
        if not data.startswith(XML_MAGIC):
            raise CodecError("XML message must start with <?xml")
        return data
    if isinstance(msg, SensorMessage):
        return b"".join(SENSOR_ELEMENT.pack(e.key, *e.values) for e in msg.elements)
    if isinstance(msg, RawMessage):
        return b"".join(RAW_ELEMENT.pack(e.key, *e.counts) for e in msg.elements)
    if isinstance(msg, PreviewMessage):
        return b"".join(PREVIEW_ELEMENT.pack(e.key, *e.values) for e in msg.elements)
    if isinstance(msg, ConfigurableMessage):
        return b"".join(
            CONFIGURABLE_HEAD.pack(e.key, len(e.values)) + struct.pack(f"<{len(e.values)}f", *e.values)
            for e in msg.elements
        )
    raise CodecError(f"not a Motion SDK message: {type(msg).__name__}")


def encode_message(msg: Message) -> bytes:
    """One message -> its framed bytes."""
    return encode_frame(encode_payload(msg))


def decode_payload(fmt: str, payload: bytes | memoryview) -> Message:
    """Decode one payload of the given service format; raises :class:`CodecError` if it does not fit.

    Binary payloads must be consumed exactly (SDK17 ``IdToValueArray``).
    """
    data = bytes(payload)
    if data.startswith(XML_MAGIC):
        # surrogateescape: bytes that are not UTF-8 survive a decode/encode round trip unchanged
        return XmlMessage(data.decode("utf-8", errors="surrogateescape"))
    if not data:
        raise CodecError("empty payload")
    if fmt == "configurable":
        return ConfigurableMessage(_decode_configurable(data))
    size = ELEMENT_SIZE.get(fmt)
    if size is None:
        raise CodecError(f"unknown format {fmt!r}")
    if len(data) % size:
        raise CodecError(f"{fmt} payload of {len(data)} bytes is not a multiple of {size}")
    if fmt == "sensor":
        return SensorMessage(tuple(SensorElement(t[0], t[1:]) for t in SENSOR_ELEMENT.iter_unpack(data)))
    if fmt == "raw":
        return RawMessage(tuple(RawElement(t[0], t[1:]) for t in RAW_ELEMENT.iter_unpack(data)))
    return PreviewMessage(tuple(PreviewElement(t[0], t[1:]) for t in PREVIEW_ELEMENT.iter_unpack(data)))


def _decode_configurable(data: bytes) -> tuple[ConfigurableElement, ...]:
    out = []
    pos = 0
    while pos < len(data):
        if pos + 8 > len(data):
            raise CodecError("configurable element header truncated")
        key, count = CONFIGURABLE_HEAD.unpack_from(data, pos)
        pos += 8
        if count > MAX_CONFIGURABLE_CHANNELS or pos + 4 * count > len(data):
            raise CodecError(f"configurable element count {count} does not fit the payload")
        out.append(ConfigurableElement(key, struct.unpack_from(f"<{count}f", data, pos)))
        pos += 4 * count
    return tuple(out)


# ---------------------------------------------------------------- XML helpers
def identity_xml(service: str) -> XmlMessage:
    """The first message a Motion Service port sends (SDK23 mock server)."""
    return XmlMessage(f'<?xml version="1.0"?><service name="{service}"/>')


def device_list_xml(nodes: dict[int, str]) -> XmlMessage:
    """Device list: the root ``default`` (key 0) with one child per device key."""
    children = "".join(f'<node id="{name}" key="{key}"/>' for key, name in sorted(nodes.items()))
    return XmlMessage(f'<?xml version="1.0"?><node id="default" key="0">{children}</node>')


def configurable_request_xml(channels: list[str] | tuple[str, ...], inactive: bool = True) -> XmlMessage:
    """Channel request a client sends to the Configurable port (EX26 example_stream.py)."""
    attr = ' inactive="1"' if inactive else ""
    return XmlMessage(f'<?xml version="1.0"?><configurable{attr}>' + "".join(f"<{c}/>" for c in channels) + "</configurable>")


_NODE = re.compile(r'<node\b[^>]*?\bid="([^"]*)"[^>]*?\bkey="(\d{1,10})"')
_CHANNEL = re.compile(r"<([A-Za-z_]\w{0,31})\s*/>")


def parse_device_list(text: str) -> dict[int, str] | None:
    """Keys -> names from a device-list message (None if the XML is not one). Regex, no entity expansion."""
    if "<node" not in text:
        return None
    found = {int(k): name for name, k in _NODE.findall(text)}
    return found or None


def parse_configurable_request(text: str) -> list[str] | None:
    """Channel names of a Configurable request (None if the XML is not one)."""
    if "<configurable" not in text:
        return None
    body = text.split("<configurable", 1)[1]
    return _CHANNEL.findall(body)


def parse_service_name(text: str) -> str | None:
    m = re.search(r'<service\b[^>]*\bname="([^"]*)"', text)
    return m.group(1) if m else None


# Configurable channel widths (SDK23 README); unknown names are assumed 1 float wide.
CHANNEL_WIDTH: Final = {
    "Gq": 4, "Lq": 4, "Bq": 4, "r": 3, "la": 3, "lv": 3, "lt": 3, "c": 4,
    "a": 3, "m": 3, "g": 3, "A": 3, "M": 3, "G": 3, "p": 1, "dt": 1, "timestamp": 1, "systime": 1,
}


def channel_offsets(channels: list[str] | tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """Channel name -> (start, width) within a Configurable element's values."""
    out = {}
    pos = 0
    for c in channels:
        w = CHANNEL_WIDTH.get(c, 1)
        out[c] = (pos, w)
        pos += w
    return out
