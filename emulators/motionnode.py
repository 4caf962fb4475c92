"""A software MotionNode: streams real or generated IMU samples in the device's wire formats.

Transports:

* ``pty`` - a pseudo-terminal; the slave is reachable at a stable symlink
  (``link``) that survives :meth:`Emulator.unplug` / :meth:`Emulator.replug`
  (replug creates a new pty and re-points the link, like udev's
  ``/dev/motionnode``).  Speaks the Motion SDK stream (``protocol="sdk"``) or the
  legacy direct-serial protocol (``protocol="legacy-serial"``).
* ``tcp`` - the Motion Service: the SDK stream on the format's port (vendor
  numbers by default: 32078 sensor, 32077 raw, 32079 preview, 32076
  configurable) and the Lua console on 32075; port 0 picks free ports.

Streaming uses absolute deadlines (``t0 + k / rate``), so the rate does not
drift with scheduling; a deadline missed by more than 0.5 s is skipped (the
device keeps sampling, nobody hears it).  Faults are applied to the outgoing
bytes: flipped bytes (replaced by a different byte), dropped bytes, bursts of
garbage, stalls (samples not sent: lost), unplug/replug.

Python API (used by ``navd demo`` and the tests)::

    emu = Emulator("drive", rate_hz=100, protocol="sdk", faults=Faults(flip_prob=0.01))
    path = emu.start()          # "/tmp/.../motionnode" (pty) or "socket://127.0.0.1:32078"
    emu.unplug(); emu.replug(); emu.stall(0.5)
    emu.samples_sent; emu.stop()

Run ``python -m emulators.motionnode --help`` for the command line.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import random
import re
import select
import socket
import struct
import sys
import tempfile
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emulators.imu_sources import Sample9, SampleSource, make_source
from firmware_interface import legacy, sdk
from firmware_interface.commands import ConsoleReply, encode_console_reply
from firmware_interface.units import raw_to_sensor, sensor_to_raw, sensor_to_si, si_to_sensor

PROTOCOLS = ("sdk", "legacy-serial")
_F9 = struct.Struct("<9f")
_F14 = struct.Struct("<14f")


@dataclass
class Faults:
    """Damage applied to the outgoing byte stream (probabilities per byte / per frame)."""

    flip_prob: float = 0.0  # per byte: replaced by a different random byte
    drop_prob: float = 0.0  # per byte: left out
    garbage_prob: float = 0.0  # per frame: a burst of random bytes before it
    garbage_max: int = 64  # burst length 1..garbage_max
    seed: int = 0
    counts: dict[str, int] = field(default_factory=lambda: {"flipped": 0, "dropped": 0, "garbage_bytes": 0, "damaged_frames": 0})

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    @property
    def active(self) -> bool:
        return bool(self.flip_prob or self.drop_prob or self.garbage_prob)

    def apply(self, frame: bytes) -> bytes:
        if not self.active:
            return frame
        rng = self._rng
        out = bytearray()
        if self.garbage_prob and rng.random() < self.garbage_prob:
            n = rng.randint(1, self.garbage_max)
            out += rng.randbytes(n)
            self.counts["garbage_bytes"] += n
        damaged = False
        if self.flip_prob or self.drop_prob:
            body = bytearray(frame)
            # geometric skipping: one random draw per damaged byte, not per byte
            for prob, kind in ((self.flip_prob, "flipped"), (self.drop_prob, "dropped")):
                if not prob:
                    continue
                i = _next_hit(rng, prob, -1)
                hits = []
                while i < len(body):
                    hits.append(i)
                    i = _next_hit(rng, prob, i)
                if not hits:
                    continue
                damaged = True
                self.counts[kind] += len(hits)
                if kind == "flipped":
                    for i in hits:
                        body[i] ^= rng.randint(1, 255)
                else:
                    for i in reversed(hits):
                        del body[i]
            out += body
        else:
            out += frame
        if damaged:
            self.counts["damaged_frames"] += 1
        return bytes(out)


def _next_hit(rng: random.Random, p: float, i: int) -> int:
    if p >= 1.0:
        return i + 1
    u = rng.random()
    return i + 1 + int(math.log(1.0 - u) / math.log(1.0 - p))


class Emulator:
    def __init__(
        self,
        source: SampleSource | str = "static",
        rate_hz: float = 100.0,
        protocol: str = "sdk",
        faults: Faults | None = None,
        *,
        fmt: str = "sensor",
        transport: str = "pty",
        link: str | os.PathLike[str] | None = None,
        host: str = "127.0.0.1",
        port: int | None = None,
        console_port: int | None = None,
        node_key: int = 1,
        gselect: int = 8,
        legacy_version: int = 10,
        legacy_inferred_channels: bool = False,
        autostart: bool | None = None,
        keep_history: int = 0,
        seed: int = 1,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}")
        if transport not in ("pty", "tcp"):
            raise ValueError("transport must be pty or tcp")
        if transport == "tcp" and protocol != "sdk":
            raise ValueError("the TCP transport speaks the Motion SDK stream only (protocol sdk)")
        if fmt not in sdk.FORMATS:
            raise ValueError(f"format must be one of {sdk.FORMATS}")
        if not 1.0 <= rate_hz <= 2000.0:
            raise ValueError("rate_hz must be within 1..2000")
        self.source: SampleSource = make_source(source, seed) if isinstance(source, str) else source
        self.rate_hz = float(rate_hz)
        self.protocol = protocol
        self.faults = faults or Faults()
        self.fmt = fmt
        self.transport = transport
        self.host = host
        self.port = sdk.PORTS[fmt] if port is None else port
        self.console_port = console_port
        self.node_key = node_key
        self.gselect = gselect
        self.legacy_version = legacy_version
        self.legacy_inferred_channels = legacy_inferred_channels
        self.streaming = (protocol == "sdk") if autostart is None else autostart
        self.channels: list[str] = ["a", "m", "g", "timestamp"]
        self.link = Path(link) if link else Path(tempfile.mkdtemp(prefix="motionnode-emu-")) / "motionnode"
        self.samples_sent = 0
        self.samples_lost = 0  # not sent: stalls, unplugged, output buffer full
        self.unplugs = 0
        self.history: deque[tuple[int, Sample9]] | None = deque(maxlen=keep_history) if keep_history else None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._master: int | None = None
        self._slave: int | None = None
        self._plugged = False
        self._stall_until = 0.0
        self._pending_garbage = 0
        self._rx = bytearray()
        self._t0 = 0.0
        self._k0 = 0
        self._lsock: socket.socket | None = None
        self._csock: socket.socket | None = None
        self._clients: list[socket.socket] = []
        self.started_at: float | None = None

    # ------------------------------------------------------------ public API
    def start(self) -> str:
        """Start streaming in background threads; return the path (pty link) or the socket:// URL."""
        self._t0 = time.monotonic()
        self.started_at = self._t0
        if self.transport == "pty":
            self._open_pty()
            self._spawn(self._pty_loop)
            return str(self.link)
        self._lsock = _listen(self.host, self.port)
        self.port = self._lsock.getsockname()[1]
        if self.console_port is not None:
            self._csock = _listen(self.host, self.console_port)
            self.console_port = self._csock.getsockname()[1]
        self._spawn(self._accept_loop)
        return f"socket://{self.host}:{self.port}"

    @property
    def url(self) -> str:
        return str(self.link) if self.transport == "pty" else f"socket://{self.host}:{self.port}"

    def unplug(self) -> None:
        """Pull the cable: close the pty (readers get an error), remove the link; TCP: drop clients."""
        with self._lock:
            self.unplugs += 1
            if self.transport == "pty":
                self._close_pty()
            else:
                for c in self._clients:
                    with contextlib.suppress(OSError):
                        c.shutdown(socket.SHUT_RDWR)
                        c.close()
                self._clients.clear()

    def replug(self) -> None:
        """Plug back in: a new pty behind the same link (the device restarts its session)."""
        with self._lock:
            if self.transport == "pty" and not self._plugged:
                self._open_pty()

    def stall(self, seconds: float) -> None:
        """Stop sending for a while; the samples of that time are lost (the device keeps sampling)."""
        with self._lock:
            self._stall_until = time.monotonic() + seconds

    def inject_garbage(self, nbytes: int) -> None:
        with self._lock:
            self._pending_garbage += nbytes

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        with self._lock:
            self._close_pty()
            for s in (self._lsock, self._csock, *self._clients):
                if s is not None:
                    with contextlib.suppress(OSError):
                        s.close()
            self._clients.clear()

    def __enter__(self) -> Emulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> dict[str, Any]:
        return {
            "samples_sent": self.samples_sent,
            "samples_lost": self.samples_lost,
            "unplugs": self.unplugs,
            "rate_hz": self.rate_hz,
            "url": self.url,
            **self.faults.counts,
        }

    # ------------------------------------------------------------ encoding
    def _values(self, k: int) -> Sample9:
        return self.source.sample(k, self.rate_hz)

    def encode_sample(self, k: int) -> tuple[bytes, Sample9]:
        """Frame bytes for sample k and the SI values a perfect decoder recovers from them."""
        v = self._values(k)
        sensor = list(si_to_sensor(v[0:3], v[3:6], v[6:9]))
        lim = 1.5 * self.gselect  # the accelerometer saturates a little above its range
        for i in range(3):
            sensor[i] = max(-lim, min(lim, sensor[i]))
        if self.protocol == "legacy-serial":
            counts = list(sensor_to_raw(sensor))
            if not self.legacy_inferred_channels:
                counts[3:9] = [0] * 6  # ORCA documents the accelerometer only ("MotionNode Accel")
            length = legacy.packet_length_for_version(self.legacy_version)
            pkt = legacy.LegacyPacket(tuple(counts), 1700)
            s = raw_to_sensor(counts)
            a, g, m = sensor_to_si(s)
            return legacy.encode_packet(pkt, length), (*a, *g, *m)  # type: ignore[return-value]
        key = self.node_key
        if self.fmt == "sensor":
            sensor = list(_F9.unpack(_F9.pack(*sensor)))
            frame = sdk.encode_frame(sdk.SENSOR_ELEMENT.pack(key, *sensor))
        elif self.fmt == "raw":
            rc = sensor_to_raw(sensor)
            sensor = list(raw_to_sensor(rc))
            frame = sdk.encode_frame(sdk.RAW_ELEMENT.pack(key, *rc))
        elif self.fmt == "preview":
            q = (1.0, 0.0, 0.0, 0.0)
            la = (sensor[0], sensor[1], sensor[2] - 1.0)
            vals = (*q, *q, 0.0, 0.0, 0.0, *la)
            frame = sdk.encode_frame(sdk.PREVIEW_ELEMENT.pack(key, *vals))
        else:
            vals_c: list[float] = []
            t = k / self.rate_hz
            for c in self.channels:
                if c == "a":
                    vals_c += sensor[0:3]
                elif c == "m":
                    vals_c += sensor[3:6]
                elif c == "g":
                    vals_c += sensor[6:9]
                elif c == "timestamp":
                    vals_c.append(t)
                elif c == "dt":
                    vals_c.append(1.0 / self.rate_hz)
                else:
                    vals_c += [0.0] * sdk.CHANNEL_WIDTH.get(c, 1)
            vals_c = list(struct.unpack(f"<{len(vals_c)}f", struct.pack(f"<{len(vals_c)}f", *vals_c)))
            frame = sdk.encode_message(sdk.ConfigurableMessage((sdk.ConfigurableElement(key, tuple(vals_c)),)))
            sensor = [vals_c[i] for i in range(9)] if self.channels[:3] == ["a", "m", "g"] else sensor
        a, g, m = sensor_to_si(sensor)
        return frame, (*a, *g, *m)  # type: ignore[return-value]

    def handshake(self) -> bytes:
        """What the SDK stream starts with: identity, then the device list (SDK23 mock server)."""
        return sdk.encode_message(sdk.identity_xml(self.fmt)) + sdk.encode_message(
            sdk.device_list_xml({self.node_key: "Node"}))

    # ------------------------------------------------------------ pty
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no CR/LF mangling before the reader configures it
        tty.setraw(master)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.link.with_name(self.link.name + ".new")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        os.replace(tmp, self.link)
        self._plugged = True
        self._rx.clear()
        if self.protocol == "sdk":
            self._out(self.handshake())

    def _close_pty(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self._plugged = False

    def _out(self, data: bytes) -> bool:
        """Write to the pty; a full buffer (nobody reading) loses the data, like a real UART."""
        fd = self._master
        if fd is None:
            return False
        try:
            n = os.write(fd, data)
        except (BlockingIOError, OSError):
            return False
        if n < len(data):
            # partial write: the rest would arrive late and out of frame; keep it simple and finish it
            try:
                os.set_blocking(fd, True)
                os.write(fd, data[n:])
            except OSError:
                return False
            finally:
                with contextlib.suppress(OSError):
                    os.set_blocking(fd, False)
        return True

    def _pty_loop(self) -> None:
        k = 0
        while not self._stop.is_set():
            period = 1.0 / self.rate_hz  # the console may change it (node.set_time_step)
            deadline = self._t0 + (k - self._k0) * period
            now = time.monotonic()
            wait = deadline - now
            if wait > 0:
                fd = self._master
                if fd is not None:
                    with contextlib.suppress(OSError, ValueError):
                        r, _, _ = select.select([fd], [], [], wait)
                        if r:
                            self._rx_pty()
                else:
                    time.sleep(min(wait, 0.05))
                continue
            if -wait > 0.5:  # far behind (machine stalled): skip, the device kept sampling
                skip = int(-wait / period)
                self.samples_lost += skip
                k += skip
                continue
            with self._lock:
                sent = False
                if self._plugged and self.streaming and now >= self._stall_until:
                    frame, si = self.encode_sample(k)
                    if self._pending_garbage:
                        frame = random.Random(k).randbytes(self._pending_garbage) + frame
                        self._pending_garbage = 0
                    sent = self._out(self.faults.apply(frame))
                    if sent:
                        self.samples_sent += 1
                        if self.history is not None:
                            self.history.append((k, si))
                if not sent and self.streaming:
                    self.samples_lost += 1
            k += 1

    def _rx_pty(self) -> None:
        fd = self._master
        if fd is None:
            return
        try:
            data = os.read(fd, 4096)
        except (BlockingIOError, OSError):
            return
        self._rx += data
        with self._lock:
            if self.protocol == "legacy-serial":
                self._legacy_commands()
            else:
                for payload in _frames(self._rx):
                    reply = self._sdk_request(payload)
                    if reply is not None:
                        self._out(sdk.encode_message(reply))

    def _legacy_commands(self) -> None:
        """ORCA's commands: '0' connect (14 bytes back), 'rrr' memory (256 bytes), '...(' start, ')' stop."""
        buf = self._rx
        while buf:
            if buf.startswith(b"rrr"):
                del buf[:3]
                self._out(legacy.memory_for(self.serial_number))
            elif buf[0:1] == b"r":
                if len(buf) < 3:
                    return
                del buf[:1]
            elif buf[0:1] == b"0":
                del buf[:1]
                self._out(b"MotionNode 1.0"[: legacy.CONNECT_REPLY_LENGTH].ljust(legacy.CONNECT_REPLY_LENGTH, b" "))
            elif buf[0:1] == b"(":
                del buf[:1]
                self.streaming = True
            elif buf[0:1] == b")":
                del buf[:1]
                self.streaming = False
            else:
                del buf[:1]

    @property
    def serial_number(self) -> str:
        """Encodes the firmware version the way ORCA reads it (index 3 digit, index 7 >= 1 -> v10)."""
        v = self.legacy_version
        return "mn09000" + "1" if v >= 10 else f"mn0{v}0000"

    def _sdk_request(self, payload: bytes) -> sdk.XmlMessage | None:
        """A framed message from the client: Configurable channel request (XML) or a Lua chunk."""
        if payload.startswith(sdk.XML_MAGIC):
            chans = sdk.parse_configurable_request(payload.decode("utf-8", "replace"))
            if chans:
                self.channels = chans
            return sdk.device_list_xml({self.node_key: "Node"})
        reply = self.console(payload.decode("utf-8", "replace"))
        # over the pty the reply travels in the data stream, as an XML message (navd emulator extension)
        text = reply.text.replace("&", "&amp;").replace("<", "&lt;")
        return sdk.XmlMessage(f'<?xml version="1.0"?><console result="{reply.code}">{text}</console>')

    def console(self, lua: str) -> ConsoleReply:
        """The few Lua calls of the Motion Service console the SDK examples use (EX26)."""
        out = []
        for call, arg in re.findall(r"node\.(\w+)\(([^)]*)\)", lua):
            if call == "set_time_step":
                try:
                    step = float(arg)
                except ValueError:
                    return ConsoleReply(1, f"bad time step {arg!r}")
                if not 1e-3 <= step <= 1.0:
                    return ConsoleReply(1, f"time step {step} out of range")
                self._set_rate(1.0 / step)
            elif call == "set_gselect":
                try:
                    self.gselect = int(float(arg))
                except ValueError:
                    return ConsoleReply(1, f"bad gselect {arg!r}")
            elif call == "start":
                self.streaming = True
            elif call == "close":
                self.streaming = False
            elif call == "configuration":
                out.append(f"{self.node_key} Node emulated {self.gselect} {1.0 / self.rate_hz}")
            elif call in ("scan", "erase"):
                pass
            elif call == "is_reading":
                out.append("true" if self.streaming else "false")
            else:
                return ConsoleReply(1, f"unknown call node.{call}")
        return ConsoleReply(0, "\n".join(out))

    def _set_rate(self, rate_hz: float) -> None:
        # restart the deadline grid at the current sample so the new rate takes effect at once
        now = time.monotonic()
        period_old = 1.0 / self.rate_hz
        k_now = self._k0 + int((now - self._t0) / period_old) + 1
        self.rate_hz = rate_hz
        self._t0, self._k0 = now, k_now

    # ------------------------------------------------------------ tcp
    def _accept_loop(self) -> None:
        socks = [s for s in (self._lsock, self._csock) if s is not None]
        while not self._stop.is_set():
            try:
                r, _, _ = select.select(socks, [], [], 0.1)
            except (OSError, ValueError):
                return
            for s in r:
                try:
                    conn, _ = s.accept()
                except OSError:
                    continue
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._clients.append(conn)
                target = self._tcp_client if s is self._lsock else self._console_client
                self._spawn(target, conn)

    def _console_client(self, conn: socket.socket) -> None:
        buf = bytearray()
        conn.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            buf += data
            for payload in _frames(buf):
                with self._lock:
                    reply = self.console(payload.decode("utf-8", "replace"))
                with contextlib.suppress(OSError):
                    conn.sendall(encode_console_reply(reply))

    def _tcp_client(self, conn: socket.socket) -> None:
        conn.settimeout(1.0)
        try:
            conn.sendall(sdk.encode_message(sdk.identity_xml(self.fmt)))
            if self.fmt == "configurable":
                # the client names its channels first (SDK23 mock server); wait briefly for it
                conn.settimeout(1.0)
                buf = bytearray()
                with contextlib.suppress(TimeoutError):
                    while not (got := _frames(buf)):
                        data = conn.recv(4096)
                        if not data:
                            return
                        buf += data
                    for p in got:
                        self._sdk_request(p)
            conn.sendall(sdk.encode_message(sdk.device_list_xml({self.node_key: "Node"})))
        except OSError:
            return
        rate = self.rate_hz
        t0 = time.monotonic()
        k = k0 = 0
        while not self._stop.is_set():
            if rate != self.rate_hz:  # set through the console: restart the deadline grid here
                rate, t0, k0 = self.rate_hz, time.monotonic(), k
            deadline = t0 + (k - k0) / rate
            wait = deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
                continue
            with self._lock:
                frame, si = self.encode_sample(k)
                ok = self.streaming and time.monotonic() >= self._stall_until
            if ok:
                try:
                    conn.sendall(self.faults.apply(frame))
                except OSError:
                    return
                self.samples_sent += 1
                if self.history is not None:
                    self.history.append((k, si))
            k += 1

    def _spawn(self, target: Any, *args: Any) -> None:
        t = threading.Thread(target=target, args=args, daemon=True, name=f"motionnode-emu-{target.__name__}")
        t.start()
        self._threads.append(t)


def _frames(buf: bytearray) -> list[bytes]:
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


def _listen(host: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    s.listen(4)
    return s


# ---------------------------------------------------------------- command line
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m emulators.motionnode",
        description="Software MotionNode IMU: streams samples over a pty (stable symlink) or TCP "
        "(Motion Service ports) in the Motion SDK stream or the legacy direct-serial format, with fault injection.",
        epilog="Example: python -m emulators.motionnode --source drive --rate 100 --link /tmp/motionnode "
        "--flip 0.01   then read it with   navd / pyserial at /tmp/motionnode.",
    )
    p.add_argument("--source", default="static", help="drive (bundled real drive /imu), static (generated, thesis noise), "
                   "csv:PATH (drive CSV or neutral imu.csv), mcap:PATH  [static]")
    p.add_argument("--rate", type=float, default=100.0, help="sample rate in Hz, 50..1000 typical [100]")
    p.add_argument("--protocol", choices=PROTOCOLS, default="sdk", help="wire format [sdk]")
    p.add_argument("--format", dest="fmt", choices=sdk.FORMATS, default="sensor", help="SDK service format [sensor]")
    p.add_argument("--transport", choices=("pty", "tcp"), default="pty", help="pty or tcp (Motion Service) [pty]")
    p.add_argument("--link", help="stable path of the pty (symlink) [a temp dir]/motionnode")
    p.add_argument("--host", default="127.0.0.1", help="TCP bind address [127.0.0.1]")
    p.add_argument("--port", type=int, help="TCP port of the format (default: vendor port, e.g. 32078 sensor; 0 = any)")
    p.add_argument("--console-port", type=int, default=None, help="TCP Lua console port (vendor: 32075; default off)")
    p.add_argument("--gselect", type=int, default=8, choices=(2, 8), help="accelerometer range +/- g [8]")
    p.add_argument("--legacy-version", type=int, default=10, help="legacy firmware version: <6 15-byte, 6-9 16-byte, "
                   ">=10 21-byte packets [10]")
    p.add_argument("--legacy-inferred-channels", action="store_true",
                   help="legacy-serial: also fill magnetometer and gyro counts in the INFERRED layout "
                   "(without it only the documented accelerometer counts are sent)")
    p.add_argument("--autostart", action="store_true", help="legacy-serial: stream without waiting for the start command")
    p.add_argument("--flip", type=float, default=0.0, help="probability per byte of a flipped (replaced) byte")
    p.add_argument("--drop", type=float, default=0.0, help="probability per byte of a dropped byte")
    p.add_argument("--garbage", type=float, default=0.0, help="probability per frame of a garbage burst before it")
    p.add_argument("--garbage-max", type=int, default=64, help="longest garbage burst in bytes [64]")
    p.add_argument("--stall-every", type=float, default=0.0, help="stall every S seconds (0: never)")
    p.add_argument("--stall-s", type=float, default=0.5, help="stall length in seconds [0.5]")
    p.add_argument("--unplug-every", type=float, default=0.0, help="unplug every S seconds (0: never)")
    p.add_argument("--unplug-s", type=float, default=1.0, help="how long it stays unplugged [1.0]")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: run until Ctrl-C)")
    p.add_argument("--seed", type=int, default=1, help="seed for the generated source and the faults [1]")
    return p


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        emu = Emulator(
            a.source, a.rate, a.protocol,
            Faults(a.flip, a.drop, a.garbage, a.garbage_max, seed=a.seed),
            fmt=a.fmt, transport=a.transport, link=a.link, host=a.host, port=a.port, console_port=a.console_port,
            gselect=a.gselect, legacy_version=a.legacy_version, legacy_inferred_channels=a.legacy_inferred_channels,
            autostart=True if a.autostart else None, seed=a.seed,
        )
        url = emu.start()
    except (ValueError, OSError) as e:
        print(f"emulator: {e}", file=sys.stderr)
        return 2
    print(f"MotionNode emulator ({a.protocol}/{a.fmt}, {a.rate:g} Hz, source {emu.source.name}) at {url}", flush=True)
    if emu.console_port:
        print(f"console (Lua) at socket://{a.host}:{emu.console_port}", flush=True)
    t_start = time.monotonic()
    next_stall = t_start + a.stall_every if a.stall_every else float("inf")
    next_unplug = t_start + a.unplug_every if a.unplug_every else float("inf")
    replug_at = float("inf")
    try:
        while not a.duration or time.monotonic() - t_start < a.duration:
            now = time.monotonic()
            if now >= next_stall:
                emu.stall(a.stall_s)
                next_stall += a.stall_every
            if now >= next_unplug:
                emu.unplug()
                print("unplugged", flush=True)
                replug_at = now + a.unplug_s
                next_unplug += a.unplug_every
            if now >= replug_at:
                emu.replug()
                print("replugged", flush=True)
                replug_at = float("inf")
            time.sleep(0.02)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    print(" ".join(f"{k}={v}" for k, v in emu.stats().items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
