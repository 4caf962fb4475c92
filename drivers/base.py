"""The contract every device driver keeps (the daemon and replay rely on it).

A driver has two layers:

* a pure *stream decoder* (no I/O): ``feed(data: bytes, t_host_s: float) ->
  list[Sample]``, turning the device's bytes (with their host arrival time on
  the navd timeline) into timestamped samples.  Replay feeds the recorded
  ``/raw/...`` chunks with their recorded arrival times through the same
  decoder, so it reproduces the live samples exactly;
* the async *driver*: opens the device, reads bytes, hands every chunk to
  ``emit`` as a :class:`RawChunk` (for the recording) and every decoded sample
  to ``emit``; reconnects with backoff after an unplug; never raises on bad
  device data; exposes counters for diagnostics.

The navd timeline live is ``time.monotonic()`` in seconds (see :func:`host_time_s`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from navd.model.samples import GnssFix, ImuSample, WheelSpeed


@dataclass(frozen=True, slots=True)
class RawChunk:
    """Bytes as read from a device, for the recording (``/raw/imu``, ``/raw/nmea``, ``/raw/can``)."""

    topic: str
    t_ns: int
    data: bytes


Sample = ImuSample | GnssFix | WheelSpeed
Output = Sample | RawChunk
Emit = Callable[[Output], None]


def host_time_s() -> float:
    """Seconds on the live navd timeline (host monotonic clock).

    Taken from integer nanoseconds so that ``t_to_ns(t) / 1e9 == t`` exactly (for uptimes
    below ~46 days): replay feeds decoders ``RawChunk.t_ns / 1e9`` and gets bit-identical samples.
    """
    return time.monotonic_ns() / 1e9


class StreamDecoder(Protocol):
    def feed(self, data: bytes, t_host_s: float) -> list[Any]: ...

    def counters(self) -> dict[str, int | float]: ...


class Driver(Protocol):
    name: str

    async def run(self, emit: Emit) -> None:
        """Read until cancelled; reconnect by itself; never raise on device errors."""
        ...

    def counters(self) -> dict[str, int | float]: ...

    def state(self) -> str:
        """One of: connecting, ok, silent, disconnected, error."""
        ...
