"""MotionNode IMU driver: pure stream decoder + async serial/TCP driver.

:class:`MotionNodeDecoder` (the :class:`drivers.base.StreamDecoder`, used the
same way live and in replay) turns bytes + their host arrival time into
:class:`navd.model.samples.ImuSample`:

1. framing: :mod:`firmware_interface.sdk_stream` or :mod:`firmware_interface.legacy`;
2. sample index: frames counted, plus the frames lost in each dropped region
   (estimated from its byte count), plus samples lost in a silence (arrival
   later than the timebase predicts by more than ``gap_threshold_s``);
3. host time: :class:`drivers.timebase.LinearTimebase` fits the index (or the
   device clock of the Configurable ``timestamp`` channel) against arrival
   times, so timestamps carry no arrival jitter;
4. plausibility: neither format has a checksum, so damaged payload bytes can
   only be caught by physics: a value outside the sensor's range, not finite,
   or a spike against its neighbours (Hampel-style test: distance to the
   median of the three samples before and the two after, against a running
   scale of that distance and the neighbours' own spread; off by default on
   ``socket://``, where TCP checksums the bytes).  One bad channel is repaired with that median (counted); a
   sample with more than three bad channels, or right before a framing error
   (bytes lost inside it), is dropped (counted).  This costs two samples of
   latency (20 ms at 100 Hz) on top of the decoder's one.

Units: the SDK's g / uT / deg/s become m/s^2 / uT / rad/s in
:func:`firmware_interface.units.sensor_to_si` only.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlparse

from drivers.base import Emit, RawChunk, host_time_s
from drivers.timebase import LinearTimebase
from firmware_interface import legacy, sdk
from firmware_interface.clock import ClockUnwrapper
from firmware_interface.commands import configure_lua, console_chunk, decode_console_reply
from firmware_interface.sdk_stream import Dropped, SdkStreamDecoder
from firmware_interface.units import STANDARD_GRAVITY_MPS2, raw_to_sensor, sensor_to_si
from navd.model import topics
from navd.model.samples import ImuSample, t_to_ns

log = logging.getLogger(__name__)

PROTOCOLS = ("sdk", "legacy-serial")
RAW_TOPIC = topics.RAW_IMU


@dataclass(frozen=True)
class Plausibility:
    """Physical limits and the spike test (SI units)."""

    accel_max_mps2: float = 8 * 1.6 * STANDARD_GRAVITY_MPS2  # range +/-8 g, with margin above saturation
    gyro_max_radps: float = math.radians(2000.0)
    mag_max_ut: float = 1000.0
    spike_k: float = 5.0  # outlier when |x - median(neighbours)| > k * running scale + floor
    floor: tuple[float, float, float] = (0.005, 0.0005, 0.05)  # accel m/s^2, gyro rad/s, mag uT
    spread_k: float = 6.0  # ... or > spread_k * half the range of the neighbours, whichever is larger
    scale_alpha: float = 0.05
    warmup: int = 20
    max_bad_channels: int = 3
    repair: bool = True  # False: drop every sample with a bad channel
    spike: bool = True  # the spike test (range checks always run); off where the link is checksummed (TCP)


@dataclass
class _Cand:
    seq: int
    t: float
    v: list[float]  # accel xyz, gyro xyz, mag xyz (SI)
    t_device: float | None
    has_mag: bool


class MotionNodeDecoder:
    """Bytes -> ImuSample; never raises on device data."""

    def __init__(
        self,
        protocol: str = "sdk",
        rate_hz: float = 100.0,
        fmt: str = "sensor",
        *,
        node_key: int = 0,
        channels: list[str] | tuple[str, ...] = ("a", "m", "g", "timestamp"),
        gap_threshold_s: float = 0.25,
        plausibility: Plausibility | None = None,
        legacy_length: int | None = None,
        legacy_inferred_channels: bool = False,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}")
        self.protocol = protocol
        self.fmt = fmt if protocol == "sdk" else "legacy"
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.node_key = node_key
        self.channels = list(channels)
        self._offsets = sdk.channel_offsets(self.channels)
        self.gap_threshold_s = gap_threshold_s
        self.p = plausibility or Plausibility()
        self.legacy_inferred_channels = legacy_inferred_channels
        self._sdk = SdkStreamDecoder(fmt) if protocol == "sdk" else None
        self._legacy = legacy.LegacyStreamDecoder(legacy_length) if protocol != "sdk" else None
        self.timebase = LinearTimebase()
        self._clock = ClockUnwrapper(modulus=2.0**24 / rate_hz)  # float32 seconds lose 1-sample precision there
        self._index = 0
        self._x_offset = 0.0
        self._lat = 0.0  # mean arrival latency above the envelope [s]
        self._jit = 0.0  # mean |latency - mean| [s]
        self._gap_est: int | None = None  # frames lost in dropped bytes, not yet settled
        self._blk_min, self._blk_n = float("inf"), 0  # lowest residual over the last second
        self._pending: deque[_Cand] = deque()
        self._rx_total = 0
        self._chunks: deque[tuple[int, float]] = deque()  # (stream offset after the chunk, its arrival time)
        self._past: deque[list[float]] = deque(maxlen=3)
        self._scale = [self.p.floor[i // 3] for i in range(9)]
        self._warm = 0  # samples judged (the spike scale is learnt over the first p.warmup)
        self.xml: list[str] = []  # last XML messages (identity, device list, console replies)
        self.c: dict[str, int] = dict.fromkeys(
            ("samples", "gaps", "missing_samples", "plausibility_rejects", "channel_repairs", "suspect_drops",
             "range_violations", "other_keys"), 0)

    # ------------------------------------------------------------ StreamDecoder
    def feed(self, data: bytes, t_host_s: float) -> list[ImuSample]:
        out: list[ImuSample] = []
        self._rx_total += len(data)
        self._chunks.append((self._rx_total, t_host_s))
        try:
            if self._sdk is not None:
                items = self._sdk.feed(data)
                for it, end in zip(items, self._sdk.ends, strict=True):
                    self._item(it, self._arrival(end, t_host_s), out)
            else:
                assert self._legacy is not None
                items_l = self._legacy.feed(data)
                for itl, end in zip(items_l, self._legacy.ends, strict=True):
                    self._legacy_item(itl, self._arrival(end, t_host_s), out)
        except Exception:  # a decoder bug must not take the daemon down: count it and go on
            log.exception("MotionNode decoder error")
            self.c["decoder_errors"] = self.c.get("decoder_errors", 0) + 1
        return out

    def flush(self, t_host_s: float) -> list[ImuSample]:
        """End of stream / disconnect: emit what is held (a complete frame, the plausibility window)."""
        out: list[ImuSample] = []
        try:
            if self._sdk is not None:
                items = self._sdk.flush()
                for it, end in zip(items, self._sdk.ends, strict=True):
                    self._item(it, self._arrival(end, t_host_s), out)
            elif self._legacy is not None:
                items_l = self._legacy.flush()
                for itl, end in zip(items_l, self._legacy.ends, strict=True):
                    self._legacy_item(itl, self._arrival(end, t_host_s), out)
            self._drain(out)
        except Exception:
            log.exception("MotionNode decoder error")
            self.c["decoder_errors"] = self.c.get("decoder_errors", 0) + 1
        self._chunks.clear()
        return out

    def _arrival(self, end: int, t_default: float) -> float:
        """Arrival time of the chunk that brought the byte before stream offset ``end`` (not of the chunk
        that let the decoder release the frame: it holds each frame until the next header is in)."""
        ch = self._chunks
        while len(ch) > 1 and ch[0][0] < end:
            ch.popleft()
        return ch[0][1] if ch else t_default

    def counters(self) -> dict[str, int | float]:
        fc: dict[str, int] = self._sdk.counters() if self._sdk is not None else (
            self._legacy.counters() if self._legacy is not None else {})
        return {
            "frames": fc.get("frames", 0),
            "bad_frames": fc.get("bad_frames", 0),
            "resyncs": fc.get("resyncs", 0),
            "header_repairs": fc.get("header_repairs", 0),
            "truncated": fc.get("truncated", 0),
            "bytes_in": fc.get("bytes_in", 0),
            "bytes_dropped": fc.get("bytes_dropped", 0),
            "xml": fc.get("xml", 0),
            **self.c,
            "clock_rate_ppm": round((self.timebase.rate - 1.0) * 1e6, 1),
            "latency_ms": round(self._lat * 1e3, 3),
        }

    # ------------------------------------------------------------ items
    def _item(self, it: Any, t: float, out: list[ImuSample]) -> None:
        if isinstance(it, Dropped):
            self._dropped(it.frames_estimate, it.reason != "truncated")
        elif isinstance(it, sdk.XmlMessage):
            self.xml = (self.xml + [it.text])[-8:]
        elif isinstance(it, sdk.SensorMessage | sdk.RawMessage | sdk.ConfigurableMessage | sdk.PreviewMessage):
            el = self._pick(it.elements)
            if el is None:
                # one message per sample period carries every device: ours is missing (damaged key)
                self._index += 1
                self.c["missing_samples"] += 1
                return
            t_dev = None
            vals: tuple[float, ...] | None
            if isinstance(el, sdk.SensorElement):
                vals = el.values
            elif isinstance(el, sdk.RawElement):
                vals = raw_to_sensor(el.counts)
            elif isinstance(el, sdk.ConfigurableElement):
                vals, t_dev = self._configurable(el.values)
                if vals is None:
                    return
            else:  # Preview carries no inertial rates: nothing for the navigation filter
                return
            a, g, m = sensor_to_si(vals)
            self._sample([*a, *g, *m], t, t_dev, True, out)

    def _legacy_item(self, it: legacy.LegacyPacket | int, t: float, out: list[ImuSample]) -> None:
        if isinstance(it, int):
            length = (self._legacy.length if self._legacy else None) or 21
            self._dropped(max(1, round(it / length)), True)
            return
        vals = list(raw_to_sensor(it.counts))
        if not self.legacy_inferred_channels:
            vals[3:9] = [0.0] * 6  # documented: accelerometer only
        a, g, m = sensor_to_si(vals)
        self._sample([*a, *g, *m], t, None, self.legacy_inferred_channels, out)

    def _pick(self, elements: tuple[Any, ...]) -> Any:
        key = self.node_key
        for e in elements:
            if not key or e.key == key:
                if not key:
                    self.node_key = e.key  # follow the first device seen
                return e
        self.c["other_keys"] += 1
        return None

    def _configurable(self, values: tuple[float, ...]) -> tuple[tuple[float, ...] | None, float | None]:
        o = self._offsets
        try:
            a0, m0, g0 = o["a"][0], o["m"][0], o["g"][0]
        except KeyError:
            return None, None
        if max(a0, m0, g0) + 3 > len(values):
            return None, None
        vals = (*values[a0:a0 + 3], *values[m0:m0 + 3], *values[g0:g0 + 3])
        t_dev = None
        if "timestamp" in o and o["timestamp"][0] < len(values):
            t_dev = self._clock.update(values[o["timestamp"][0]])
        return vals, t_dev

    def _dropped(self, frames: int, suspect_last: bool) -> None:
        # how many samples the dropped bytes stood for is settled at the next sample (bytes + time)
        self._gap_est = (self._gap_est or 0) + frames
        if suspect_last and self._pending:
            # bytes went missing right after this frame: it was likely cut or shifted
            self._pending.pop()
            self.c["suspect_drops"] += 1

    def _settle_gap(self, t_arr: float, counted: bool) -> None:
        """Samples lost in a dropped stretch: the byte estimate, unless the arrival time clearly says
        otherwise (garbage is not a lost frame; a long burst may be more than one), and only while
        the arrival jitter is small against the sample period."""
        est = self._gap_est or 0
        self._gap_est = None
        k = est
        T = self.period_s
        if counted and self.timebase.offset is not None and self._jit < 0.4 * T:
            def miss(j: int) -> float:
                return abs(self.timebase.residual((self._index + j) * T + self._x_offset, t_arr) - self._lat)

            best = min(range(0, est + 2), key=miss)
            if miss(est) > 0.6 * T and miss(best) < 0.4 * T:
                k = best
        if k:
            self._index += k
            self.c["gaps"] += 1
            self.c["missing_samples"] += k

    # ------------------------------------------------------------ timing + plausibility
    def _sample(self, v: list[float], t_arr: float, t_dev: float | None, has_mag: bool, out: list[ImuSample]) -> None:
        if self._gap_est is not None:
            self._settle_gap(t_arr, t_dev is None)
        seq = self._index
        self._index += 1
        x = (t_dev if t_dev is not None else seq * self.period_s) + self._x_offset
        r = self.timebase.residual(x, t_arr)
        if r - self._lat > self.gap_threshold_s:
            # silence longer than any latency: the samples of that time were lost (stall, unplug)
            lost = max(0.0, r - self._lat)
            if t_dev is None:
                k = int(round(lost / self.period_s))
                self._index += k
                seq += k
                self.c["missing_samples"] += k
                lost = k * self.period_s
            self._x_offset += lost
            x += lost
            self.c["gaps"] += 1
            self._drain(out)
            self._past.clear()
            self.timebase.rebase()
        elif self.timebase.offset is not None:
            self._jit += 0.01 * (abs(r - self._lat) - self._jit)
            self._lat += 0.01 * (max(0.0, r) - self._lat)
            if t_dev is None:
                # a whole second arriving late by most of a period: samples were lost unseen
                # (an under-counted dropped stretch); renumber instead of bending the clock fit
                self._blk_min = min(self._blk_min, r)
                self._blk_n += 1
                if self._blk_n >= self.rate_hz:
                    k = int(round(self._blk_min / self.period_s)) if self._blk_min > 0.6 * self.period_s else 0
                    if k and self._jit < 0.4 * self.period_s:
                        self._index += k
                        seq += k
                        x += k * self.period_s
                        self.c["gaps"] += 1
                        self.c["missing_samples"] += k
                        self.timebase.rebase()
                    self._blk_min, self._blk_n = float("inf"), 0
        t = self.timebase.update(x, t_arr)
        self._pending.append(_Cand(seq, t, v, t_dev, has_mag))
        if len(self._pending) >= 3:
            self._judge(self._pending.popleft(), out)

    def _drain(self, out: list[ImuSample]) -> None:
        while self._pending:
            self._judge(self._pending.popleft(), out)

    def _judge(self, c: _Cand, out: list[ImuSample]) -> None:
        p = self.p
        nbs = [*self._past, *(q.v for q in list(self._pending)[:2])]
        v = list(c.v)
        bad = 0
        limits = (p.accel_max_mps2, p.gyro_max_radps, p.mag_max_ut)
        for i in range(9):
            x = v[i]
            lim = limits[i // 3]
            # neighbours outside the range are known bad: never let them steer the median
            col = [n[i] for n in nbs if -lim <= n[i] <= lim]
            med = _median(col) if len(col) >= 2 else None
            if not math.isfinite(x) or abs(x) > lim:
                self.c["range_violations"] += 1
                if med is None:
                    bad = 99
                    break
                v[i] = med
                bad += 1
            elif med is not None and p.spike:
                dev = abs(x - med)
                # the neighbours' own spread keeps real vibration (30-40 Hz in a car) from looking like spikes
                srt = sorted(col)
                spread = 0.5 * (srt[-2] - srt[1]) if len(srt) >= 4 else 0.0  # without the extremes
                if self._warm < p.warmup:  # learn the scale first: no spike verdicts on a cold start
                    self._scale[i] += (dev - self._scale[i]) / (self._warm + 1)
                elif dev > max(p.spike_k * self._scale[i], p.spread_k * spread) + p.floor[i // 3]:
                    v[i] = med
                    bad += 1
                else:
                    self._scale[i] += p.scale_alpha * (dev - self._scale[i])
        self._warm += 1
        if bad > p.max_bad_channels or (bad and not p.repair):
            self.c["plausibility_rejects"] += 1
            return
        if bad:
            self.c["channel_repairs"] += bad
        self._past.append(v)
        self.c["samples"] += 1
        out.append(ImuSample(
            t=c.t, accel_mps2=v[0:3], gyro_radps=v[3:6], mag_ut=v[6:9] if c.has_mag else None,
            t_device=c.t_device, seq=c.seq,
        ))


def _median(xs: list[float]) -> float:
    s = sorted(x for x in xs if math.isfinite(x))
    n = len(s)
    if not n:
        return 0.0
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


# ====================================================================== async driver
class MotionNodeDriver:
    """Reads a MotionNode through pyserial (device path, ``socket://`` Motion Service, test URLs).

    ``run(emit)`` emits a :class:`RawChunk` for every read and the decoded
    :class:`ImuSample` s; after an unplug / read error it flushes the decoder
    (no sample already read is lost) and reopens with exponential backoff.
    """

    name = "imu"

    def __init__(
        self,
        url: str,
        protocol: str = "sdk",
        rate_hz: float = 100.0,
        *,
        fmt: str = "sensor",
        baud: int = 57600,
        accel_range_g: int = 8,
        configure: bool = True,
        console_url: str | None = None,
        node_key: int = 0,
        gap_threshold_s: float = 0.25,
        silent_timeout_s: float = 1.0,
        reopen_silent_s: float = 5.0,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 5.0,
        plausibility: Plausibility | None = None,
        legacy_inferred_channels: bool = False,
        exclusive: bool = True,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}")
        self.url = url
        self.protocol = protocol
        self.rate_hz = rate_hz
        self.fmt = fmt
        self.baud = baud
        self.accel_range_g = accel_range_g
        self.configure = configure
        self.console_url = console_url if console_url is not None else _default_console(url)
        self.silent_timeout_s = silent_timeout_s
        self.reopen_silent_s = reopen_silent_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.exclusive = exclusive
        pl = plausibility or Plausibility(accel_max_mps2=accel_range_g * 1.6 * STANDARD_GRAVITY_MPS2,
                                          spike=spike_test_enabled("auto", url))
        self.channels = ["a", "m", "g", "timestamp"]
        self.decoder = MotionNodeDecoder(
            protocol, rate_hz, fmt, node_key=node_key, channels=self.channels, gap_threshold_s=gap_threshold_s,
            plausibility=pl, legacy_inferred_channels=legacy_inferred_channels)
        self._state = "connecting"
        self._last_rx = 0.0
        self._seq = 0
        self.c: dict[str, int] = dict.fromkeys(("reconnects", "connect_failures", "read_errors", "chunks"), 0)
        self.last_error = ""
        self.gap_log: deque[tuple[float, float]] = deque(maxlen=32)  # (t_lost_s, t_back_s) per disconnect

    # ------------------------------------------------------------ Driver protocol
    def counters(self) -> dict[str, int | float]:
        return {**self.decoder.counters(), **self.c}

    def state(self) -> str:
        if self._state == "ok" and host_time_s() - self._last_rx > self.silent_timeout_s:
            return "silent"
        return self._state

    async def run(self, emit: Emit) -> None:
        backoff = self.backoff_initial_s
        lost_at: float | None = None
        first = True
        while True:
            try:
                ser = await asyncio.to_thread(self._open)
            except Exception as e:  # noqa: BLE001 - any open failure means: not there yet, retry
                self.c["connect_failures"] += 1
                self.last_error = f"{type(e).__name__}: {e}"
                if self._state not in ("connecting", "disconnected"):
                    self._state = "disconnected"
                if self.c["connect_failures"] == 1 or self.c["connect_failures"] % 50 == 0:
                    log.warning("MotionNode %s: cannot open (%s); retrying", self.url, self.last_error)
                await asyncio.sleep(backoff)
                backoff = min(self.backoff_max_s, backoff * 2)
                continue
            if not first:
                self.c["reconnects"] += 1
                if lost_at is not None:
                    self.gap_log.append((lost_at, host_time_s()))
                log.info("MotionNode %s: reconnected", self.url)
            first = False
            backoff = self.backoff_initial_s
            try:
                await self._session(ser, emit)
            finally:
                with contextlib.suppress(Exception):
                    ser.close()
                for s in self.decoder.flush(host_time_s()):
                    emit(s)
            lost_at = host_time_s()
            self._state = "disconnected"

    # ------------------------------------------------------------ I/O
    def _open(self) -> Any:
        import serial  # pyserial

        ser = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, exclusive=self.exclusive, do_not_open=True)
        ser.open()
        if not self.url.startswith(("socket://", "loop://")):
            ser.reset_input_buffer()  # stale bytes from before we listened
        self._configure(ser)
        return ser

    def _configure(self, ser: Any) -> None:
        """Blocking setup (in a thread): rate, range, channels, start streaming."""
        if not self.configure:
            return
        if self.protocol == "legacy-serial":
            self._legacy_handshake(ser)
            return
        if self.fmt == "configurable":
            ser.write(sdk.encode_message(sdk.configurable_request_xml(self.channels)))
        lua = configure_lua(self.rate_hz, self.accel_range_g)
        if self.url.startswith("socket://"):
            if self.console_url:
                self._console(lua)
        else:
            ser.write(console_chunk(lua))  # the emulator's pty answers in the stream (XML console reply)

    def _console(self, lua: str) -> None:
        import socket

        u = urlparse(self.console_url or "")
        try:
            with socket.create_connection((u.hostname or "127.0.0.1", u.port or 32075), timeout=1.0) as s:
                s.sendall(console_chunk(lua))
                head = _recv_exact(s, 4)
                reply = decode_console_reply(_recv_exact(s, int.from_bytes(head, "big")))
            if not reply.ok:
                log.warning("MotionNode console refused %r: %s", lua, reply.text)
        except OSError as e:
            log.info("MotionNode console %s not reachable (%s): streaming with the service's settings", self.console_url, e)

    def _legacy_handshake(self, ser: Any) -> None:
        ser.timeout = 1.0
        try:
            ser.write(legacy.CMD_STOP)
            time.sleep(0.05)
            ser.reset_input_buffer()
            ser.write(legacy.CMD_CONNECT)
            reply = ser.read(legacy.CONNECT_REPLY_LENGTH)
            ser.write(legacy.CMD_READ_MEMORY)
            mem = ser.read(legacy.MEMORY_LENGTH)
            try:
                info = legacy.parse_memory(mem)
                version = info.firmware_version
                log.info("MotionNode legacy: serial %s, firmware %d, %d-byte packets%s (connect reply %r)",
                         info.serial, version, info.packet_length, ", accel only" if info.accel_only else "", reply)
            except legacy.LegacyError as e:
                version = 10
                log.warning("MotionNode legacy: %s; assuming firmware 10", e)
            ser.write(legacy.start_command(version))
        finally:
            ser.timeout = 0

    async def _session(self, ser: Any, emit: Emit) -> None:
        loop = asyncio.get_running_loop()
        lost: asyncio.Future[None] = loop.create_future()
        self._state = "ok"
        self._last_rx = host_time_s()
        dec = self.decoder

        def on_readable() -> None:
            try:
                data = ser.read(max(ser.in_waiting, 1))
            except Exception as e:  # noqa: BLE001 - SerialException / OSError: unplugged
                self.c["read_errors"] += 1
                self.last_error = f"{type(e).__name__}: {e}"
                if not lost.done():
                    lost.set_result(None)
                return
            if not data:
                return
            t = host_time_s()
            self._last_rx = t
            self.c["chunks"] += 1
            emit(RawChunk(RAW_TOPIC, t_to_ns(t), bytes(data)))
            for s in dec.feed(data, t):
                emit(s)

        fd: int | None
        try:
            fd = ser.fileno()
        except Exception:  # noqa: BLE001 - loop:// and friends have no descriptor: poll
            fd = None
        if fd is not None:
            loop.add_reader(fd, on_readable)
        try:
            while not lost.done():
                if fd is None:
                    on_readable()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(asyncio.shield(lost), timeout=0.2 if fd is not None else 0.005)
                if host_time_s() - self._last_rx > self.reopen_silent_s:
                    log.warning("MotionNode %s: silent for %.1f s, reopening", self.url, self.reopen_silent_s)
                    break
        finally:
            if fd is not None:
                with contextlib.suppress(Exception):
                    loop.remove_reader(fd)
        if lost.done():
            log.warning("MotionNode %s: connection lost (%s)", self.url, self.last_error)


def _recv_exact(s: Any, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        part = s.recv(n - len(buf))
        if not part:
            raise OSError("console closed")
        buf += part
    return buf


def _default_console(url: str) -> str | None:
    """socket://host:<vendor data port> -> socket://host:32075 (the Motion Service console)."""
    if not url.startswith("socket://"):
        return None
    u = urlparse(url)
    if u.port in (sdk.PORTS["sensor"], sdk.PORTS["raw"], sdk.PORTS["preview"], sdk.PORTS["configurable"]):
        return f"socket://{u.hostname}:{sdk.PORTS['console']}"
    return None


def from_config(config: Any) -> MotionNodeDriver:
    """The driver for navd's ``[imu]`` section."""
    imu = config.imu
    return MotionNodeDriver(
        imu.url, imu.protocol, imu.rate_hz,
        fmt=getattr(imu, "format", "sensor"),
        baud=imu.baud,
        accel_range_g=getattr(imu, "accel_range_g", 8),
        configure=getattr(imu, "configure", True),
        console_url=getattr(imu, "console_url", "") or None,
        node_key=getattr(imu, "node_key", 0),
        gap_threshold_s=getattr(imu, "gap_threshold_s", 0.25),
        legacy_inferred_channels=getattr(imu, "legacy_inferred_channels", False),
        plausibility=Plausibility(
            accel_max_mps2=getattr(imu, "accel_range_g", 8) * 1.6 * STANDARD_GRAVITY_MPS2,
            repair=getattr(imu, "repair_outliers", True),
            spike=spike_test_enabled(getattr(imu, "spike_test", "auto"), imu.url),
        ),
    )


def spike_test_enabled(setting: str, url: str) -> bool:
    """``auto``: on for serial lines (bytes can be damaged undetected), off for ``socket://`` (TCP checksums
    every segment, and the test would only cost: it repairs ~0.5 % of samples of real car vibration)."""
    if setting == "auto":
        return not url.startswith("socket://")
    return setting == "on"


def decoder_from_config(config: Any) -> MotionNodeDecoder:
    """The same decoder the live driver uses, for replaying ``/raw/imu``."""
    return from_config(config).decoder
