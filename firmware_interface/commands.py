"""Commands to a MotionNode: Motion Service console (Lua) chunks and legacy serial ASCII commands.

Console (EX26 ``MotionSDK.py`` / ``example_stream.py``): the client sends a Lua
chunk as one framed message on port 32075; the reply payload's byte 0 is a
result code (0 success, 1 failure, 2 continue), the rest printed text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from firmware_interface.legacy import CMD_CONNECT, CMD_READ_MEMORY, CMD_STOP, start_command
from firmware_interface.sdk import encode_frame

CONSOLE_SUCCESS: Final = 0
CONSOLE_FAILURE: Final = 1
CONSOLE_CONTINUE: Final = 2
SDK_RATES_HZ: Final = (100, 200, 400, 500, 1000)  # current hardware, EX26
SDK_GSELECT: Final = (2, 8)  # accel ranges +/- g, EX26


@dataclass(frozen=True, slots=True)
class ConsoleReply:
    code: int
    text: str

    @property
    def ok(self) -> bool:
        return self.code == CONSOLE_SUCCESS


def console_chunk(lua: str) -> bytes:
    """A framed Lua chunk for the console port."""
    return encode_frame(lua.encode("utf-8"))


def decode_console_reply(payload: bytes) -> ConsoleReply:
    if not payload:
        return ConsoleReply(CONSOLE_FAILURE, "empty reply")
    return ConsoleReply(payload[0], payload[1:].decode("utf-8", errors="replace"))


def encode_console_reply(reply: ConsoleReply) -> bytes:
    return encode_frame(bytes([reply.code]) + reply.text.encode("utf-8"))


def configure_lua(rate_hz: float, gselect: int | None = None) -> str:
    """Lua for rate (``node.set_time_step``) and accel range (``node.set_gselect``), then start."""
    parts = ["node.close()", "node.scan()"]
    if gselect is not None:
        parts.append(f"node.set_gselect({int(gselect)})")
    parts.append(f"node.set_time_step({1.0 / rate_hz!r})")
    parts.append("node.start()")
    return " ".join(parts)


def nearest_sdk_rate(rate_hz: float) -> int:
    """The supported rate closest to a requested one."""
    return min(SDK_RATES_HZ, key=lambda r: abs(r - rate_hz))


__all__ = [
    "CMD_CONNECT",
    "CMD_READ_MEMORY",
    "CMD_STOP",
    "ConsoleReply",
    "configure_lua",
    "console_chunk",
    "decode_console_reply",
    "encode_console_reply",
    "nearest_sdk_rate",
    "start_command",
]
