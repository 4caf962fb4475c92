"""A pyserial port read from the asyncio loop, and the driver base for serial devices.

:class:`SerialPort` stamps each chunk with the host time the moment the loop
sees it readable (``loop.add_reader`` on the port's descriptor), so arrival
jitter is only the kernel's and the loop's; ports without a descriptor
(``loop://``) are polled.  Any pyserial URL works: a device path,
``socket://`` (a TCP bridge, the Motion Service), ``rfc2217://``, ``loop://``.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import deque
from typing import Any

from drivers.base import Chunk, Clock, DeviceDriver, StreamDecoder

POLL_INTERVAL_S = 0.005  # ports without a descriptor: read this often
READ_BLOCK = 4096  # bytes per read: with timeout=0 pyserial returns what is there (in_waiting of a socket is 0/1)


def open_serial(url: str, baud: int, exclusive: bool = True) -> Any:
    """Open a pyserial URL non-blocking (``timeout=0``); ``exclusive`` locks real device ports."""
    import serial  # pyserial

    ser = serial.serial_for_url(url, baudrate=baud, timeout=0, do_not_open=True)
    with contextlib.suppress(AttributeError, ValueError):
        ser.exclusive = exclusive  # only real device ports support the flock
    ser.open()
    return ser


class SerialPort:
    """An open pyserial port; :meth:`read` returns ``(arrival time [s], bytes)`` chunks (loop only)."""

    def __init__(self, ser: Any, clock: Clock) -> None:
        self.ser = ser
        self.clock = clock
        self._chunks: deque[Chunk] = deque()
        self._error: Exception | None = None
        self._ready: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._fd: int | None = None

    def _attach(self) -> asyncio.Event:
        self._ready = asyncio.Event()
        self._loop = asyncio.get_running_loop()
        try:
            self._fd = int(self.ser.fileno())
        except Exception:  # noqa: BLE001 - loop:// and friends have no descriptor: poll
            self._fd = None
        if self._fd is not None:
            self._loop.add_reader(self._fd, self._on_readable)
        return self._ready

    def _on_readable(self) -> None:
        assert self._ready is not None
        try:
            data = self.ser.read(READ_BLOCK)
        except Exception as e:  # noqa: BLE001 - SerialException / OSError: unplugged
            self._error = e
            self._detach()
            self._ready.set()
            return
        if data:  # (a spurious wake-up reads nothing; a real EOF raises in pyserial)
            self._chunks.append((self.clock(), bytes(data)))
            self._ready.set()

    async def read(self, timeout_s: float) -> Chunk | None:
        ready = self._ready or self._attach()
        if self._fd is None and self._error is None:
            return await self._poll(timeout_s)
        if not self._chunks and self._error is None:
            ready.clear()
            # asyncio.timeout, not wait_for: 3.11's wait_for swallows a cancel that meets a set event
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(timeout_s):
                    await ready.wait()
        if self._chunks:
            return self._chunks.popleft()  # the bytes read before an error go out first
        if self._error is not None:
            raise self._error
        return None

    async def _poll(self, timeout_s: float) -> Chunk | None:
        end = time.monotonic() + timeout_s
        while True:
            data = self.ser.read(READ_BLOCK)
            if data:
                return self.clock(), bytes(data)
            if time.monotonic() >= end:
                return None
            await asyncio.sleep(POLL_INTERVAL_S)

    def _detach(self) -> None:
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
        self._fd = None

    def close(self) -> None:
        self._detach()
        with contextlib.suppress(Exception):
            self.ser.close()


class SerialDriver(DeviceDriver[SerialPort]):
    """A device on a pyserial URL; subclasses add :meth:`configure` (blocking, right after the open)."""

    def __init__(self, decoder: StreamDecoder, url: str, baud: int, *, exclusive: bool = True,
                 **kw: Any) -> None:
        super().__init__(decoder, where=url, **kw)
        self.url = url
        self.baud = baud
        self.exclusive = exclusive

    def configure(self, ser: Any) -> None:
        """Device setup after the open (default: none); raising fails the open."""

    def open(self) -> SerialPort:
        ser = open_serial(self.url, self.baud, self.exclusive)
        try:
            self.configure(ser)
        except BaseException:
            with contextlib.suppress(Exception):
                ser.close()
            raise
        return SerialPort(ser, self.clock)

    async def read(self, conn: SerialPort, timeout_s: float) -> Chunk | None:
        return await conn.read(timeout_s)

    def close(self, conn: SerialPort) -> None:
        conn.close()
