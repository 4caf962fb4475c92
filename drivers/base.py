"""The contract every device driver keeps, and the one reconnect loop that keeps it.

A driver has two layers:

* a pure *stream decoder* (no I/O, :class:`StreamDecoder`): ``feed(data, t_host_s)``
  turns the device's bytes (with their host arrival time on the navd timeline, s)
  into timestamped samples; ``flush(t_host_s)`` gives up what it still holds when
  the stream ends.  Replay feeds the recorded ``/raw/...`` chunks with their
  recorded arrival times through the same decoder, so it reproduces the live
  samples exactly;
* the async *driver* (:class:`DeviceDriver`): this base class opens the device,
  reads chunks, hands every chunk to ``emit`` as a :class:`RawChunk` (for the
  recording) and every decoded sample to ``emit``; when the device goes away it
  flushes the decoder, records that flush and reopens with capped exponential
  backoff; it never raises on device errors and exposes counters and a
  :class:`ConnectionState`.  A concrete driver supplies only the device
  specifics: the ``open`` / ``read`` / ``close`` hooks.

Flush marker.  A flush yields samples that have no bytes of their own in
``/raw/...``.  So the flush is recorded as an *empty* :class:`RawChunk` on the
driver's raw topic at the flush time, emitted before the flushed samples;
``navd replay`` flushes its decoder at that point (navd/study/replay.py), which
keeps the replayed decoder's state identical to the live one.

Time.  The navd timeline live is ``time.monotonic()`` in seconds (see
:func:`host_time_s`); a driver takes its clock as a parameter (tests inject
one).  Every time handed to a decoder is first rounded to the integer
nanoseconds the recording stores, so live and replay feed the very same floats.

Loop affinity: ``run`` and the hooks' ``read`` run on the event loop; ``open``
and ``close`` are blocking and run in a worker thread (``close`` also inline on
cancellation, where it must not wait).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Generic, Protocol, TypeVar

from navd.model.samples import GnssFix, ImuSample, WheelSpeed, t_to_ns

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RawChunk:
    """Bytes as read from a device, for the recording (``/raw/imu``, ``/raw/nmea``, ``/raw/can``).

    Empty ``data`` is the flush marker (see the module doc)."""

    topic: str
    t_ns: int
    data: bytes


Sample = ImuSample | GnssFix | WheelSpeed
Output = Sample | RawChunk
Emit = Callable[[Output], None]
Clock = Callable[[], float]


def host_time_s() -> float:
    """Seconds on the live navd timeline (host monotonic clock).

    Taken from integer nanoseconds so that ``t_to_ns(t) / 1e9 == t`` exactly (for uptimes
    below ~46 days): replay feeds decoders ``RawChunk.t_ns / 1e9`` and gets bit-identical samples.
    """
    return time.monotonic_ns() / 1e9


class ConnectionState(StrEnum):
    """A driver's connection state; the values are the strings diagnostics carry."""

    CONNECTING = "connecting"  # never connected yet: opening (with backoff between attempts)
    OK = "ok"  # connected, data arriving
    SILENT = "silent"  # connected, but nothing for ``silent_timeout_s`` (derived from OK)
    DISCONNECTED = "disconnected"  # was connected, the device went away: reopening with backoff
    ERROR = "error"  # the last session ended on a device error (e.g. CAN bus-off): reopening


class StreamDecoder(Protocol):
    """Bytes + host arrival time -> samples; pure, the same live and in replay."""

    def feed(self, data: bytes, t_host_s: float) -> Sequence[Sample]: ...

    def flush(self, t_host_s: float) -> Sequence[Sample]: ...

    def counters(self) -> dict[str, int | float]: ...


class Driver(Protocol):
    """What the daemon sees of a driver."""

    name: str

    async def run(self, emit: Emit) -> None:
        """Read until cancelled; reconnect by itself; never raise on device errors."""
        ...

    def counters(self) -> dict[str, int | float]: ...

    def state(self) -> str:
        """One of the :class:`ConnectionState` values."""
        ...


@dataclass(frozen=True)
class Backoff:
    """Capped exponential backoff between open attempts [s]."""

    initial_s: float = 0.1
    max_s: float = 5.0
    factor: float = 2.0

    def after(self, delay_s: float) -> float:
        return min(self.max_s, delay_s * self.factor)


ConnT = TypeVar("ConnT")
Chunk = tuple[float, bytes]  # (host arrival time [s], bytes)

CONNECTION_COUNTERS = ("connects", "reconnects", "disconnects", "open_errors", "read_errors", "chunks",
                       "silent_periods", "silent_reopens", "flushes", "decoder_errors")
LOG_EVERY_OPEN_ERROR = 50  # after the first failure, log every n-th at warning level (an absent device)


class DeviceDriver(ABC, Generic[ConnT]):
    """The reconnect loop, flush markers, raw recording, state and counters of every driver.

    Subclasses set ``name`` (the device: imu, gnss, can) and ``raw_topic`` and
    implement :meth:`open`, :meth:`read` and :meth:`close`; :meth:`lost_state`
    and :meth:`idle_since` refine what a lost session and silence mean.
    """

    name: str = "device"
    raw_topic: str = ""

    def __init__(
        self,
        decoder: StreamDecoder,
        *,
        where: str,
        silent_timeout_s: float = 1.0,
        reopen_silent_s: float | None = None,
        backoff: Backoff | None = None,
        poll_s: float = 0.1,
        clock: Clock = host_time_s,
    ) -> None:
        self.decoder = decoder
        self.where = where  # for log messages: the URL or bus
        self.silent_timeout_s = silent_timeout_s
        self.reopen_silent_s = reopen_silent_s  # reopen after this long without data (None: never)
        self.backoff = backoff or Backoff()
        self.poll_s = poll_s  # longest wait inside read(): silence is checked at least this often
        self.clock = clock
        self.c: dict[str, int] = dict.fromkeys(CONNECTION_COUNTERS, 0)
        self.last_error = ""
        self.gap_log: deque[tuple[float, float]] = deque(maxlen=32)  # (t_lost_s, t_back_s) per reconnect
        self.transitions: deque[tuple[float, ConnectionState]] = deque(maxlen=64)  # (t [s], state entered)
        self._state = ConnectionState.CONNECTING
        self.transitions.append((clock(), self._state))
        self._last_rx = 0.0
        self._last_sample = 0.0
        self._silent = False

    # ------------------------------------------------------------ hooks
    @abstractmethod
    def open(self) -> ConnT:
        """Open and configure the device (blocking, in a worker thread); raise if it is not there."""

    @abstractmethod
    async def read(self, conn: ConnT, timeout_s: float) -> Chunk | None:
        """The next chunk with its arrival time, or None after ``timeout_s`` without one.

        Raise (OSError, SerialException, CanError, ...) when the connection is lost."""

    @abstractmethod
    def close(self, conn: ConnT) -> None:
        """Release the device (must not block for long; errors are ignored)."""

    def lost_state(self, error: Exception | None) -> ConnectionState:
        """The state after a session ended (``error`` None: ended by silence)."""
        return ConnectionState.DISCONNECTED

    def idle_since(self) -> float:
        """Host time of the last sign of life that silence is measured from (default: last bytes)."""
        return self._last_rx

    # ------------------------------------------------------------ Driver protocol
    def state(self) -> ConnectionState:
        if self._state is ConnectionState.OK and self.clock() - self.idle_since() > self.silent_timeout_s:
            return ConnectionState.SILENT
        return self._state

    def counters(self) -> dict[str, int | float]:
        return {**self.decoder.counters(), **self.c}

    async def run(self, emit: Emit) -> None:
        """Open, read, reopen with backoff after a loss; until cancelled (CancelledError propagates)."""
        delay = 0.0
        backoff = self.backoff.initial_s
        lost_at: float | None = None
        while True:
            if delay:
                await asyncio.sleep(delay)
            try:
                conn = await self._open()
            except Exception as e:  # noqa: BLE001 - any open failure means: not there (yet), retry
                self._open_failed(e)
                delay, backoff = backoff, self.backoff.after(backoff)
                continue
            self._connected(lost_at)
            error: Exception | None = None
            try:
                await self._session(conn, emit)
            except Exception as e:  # noqa: BLE001 - SerialException, OSError, CanError: the device went away
                error = e
                self.c["read_errors"] += 1
                self.last_error = f"{type(e).__name__}: {e}"
                log.warning("%s %s: connection lost (%s)", self.name, self.where, self.last_error)
            finally:
                with contextlib.suppress(Exception):
                    self.close(conn)
                lost_at = self.clock()
                self.c["disconnects"] += 1
                self._set_state(self.lost_state(error))
                self.flush(emit)
            delay = backoff = self.backoff.initial_s

    def flush(self, emit: Emit) -> None:
        """Emit the flush marker, then what the decoder still held (no sample already read is lost)."""
        t_ns = t_to_ns(self.clock())
        t = t_ns / 1e9
        self.c["flushes"] += 1
        emit(RawChunk(self.raw_topic, t_ns, b""))
        try:
            samples = self.decoder.flush(t)
        except Exception:  # a decoder bug must not take the daemon down
            log.exception("%s: decoder flush failed", self.name)
            self.c["decoder_errors"] += 1
            return
        for s in samples:
            emit(s)

    # ------------------------------------------------------------ the loop's parts
    async def _open(self) -> ConnT:
        fut = asyncio.get_running_loop().run_in_executor(None, self.open)
        try:
            return await asyncio.shield(fut)
        except asyncio.CancelledError:
            # cancelled while the thread opens: close what it opens, never leak the device
            fut.add_done_callback(self._close_late)
            raise

    def _close_late(self, fut: asyncio.Future[ConnT]) -> None:
        if not fut.cancelled() and fut.exception() is None:
            with contextlib.suppress(Exception):
                self.close(fut.result())

    def _open_failed(self, e: Exception) -> None:
        self.c["open_errors"] += 1
        self.last_error = f"{type(e).__name__}: {e}"
        n = self.c["open_errors"]
        level = logging.WARNING if n == 1 or n % LOG_EVERY_OPEN_ERROR == 0 else logging.DEBUG
        log.log(level, "%s %s: cannot open (%s); retrying", self.name, self.where, self.last_error)

    def _connected(self, lost_at: float | None) -> None:
        now = self.clock()
        self.c["connects"] += 1
        if lost_at is not None:
            self.c["reconnects"] += 1
            self.gap_log.append((lost_at, now))
            log.info("%s %s: reconnected after %.2f s", self.name, self.where, now - lost_at)
        else:
            log.info("%s %s: connected", self.name, self.where)
        self._last_rx = self._last_sample = now
        self._silent = False
        self._set_state(ConnectionState.OK)

    async def _session(self, conn: ConnT, emit: Emit) -> None:
        while True:
            got = await self.read(conn, self.poll_s)
            if got is not None:
                self._deliver(got, emit)
            idle = self.clock() - self.idle_since()
            if idle > self.silent_timeout_s and not self._silent:
                self._silent = True
                self.c["silent_periods"] += 1
                log.warning("%s %s: no data for %.1f s", self.name, self.where, self.silent_timeout_s)
            elif idle <= self.silent_timeout_s:
                self._silent = False
            if self.reopen_silent_s is not None and idle > self.reopen_silent_s:
                self.c["silent_reopens"] += 1
                log.warning("%s %s: silent for %.1f s, reopening", self.name, self.where, self.reopen_silent_s)
                return

    def _deliver(self, chunk: Chunk, emit: Emit) -> None:
        t_ns = t_to_ns(chunk[0])
        t = t_ns / 1e9  # what replay feeds: RawChunk.t_ns / 1e9
        data = chunk[1]
        self._last_rx = t
        self.c["chunks"] += 1
        emit(RawChunk(self.raw_topic, t_ns, data))
        try:
            samples = self.decoder.feed(data, t)
        except Exception:  # a decoder bug must not stop the daemon; count and keep reading
            log.exception("%s: decoder failed on %d bytes", self.name, len(data))
            self.c["decoder_errors"] += 1
            return
        if samples:
            self._last_sample = t
        for s in samples:
            emit(s)

    def _set_state(self, state: ConnectionState) -> None:
        if state is not self._state:
            self._state = state
            self.transitions.append((self.clock(), state))
