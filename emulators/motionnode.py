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
garbage, stalls (samples not sent: lost), unplug/replug.  Value faults act on the
samples before encoding (:meth:`Emulator.value_fault`: NaN, inf, saturated, stuck
values), :meth:`Emulator.reset` restarts the device (its sample counter and
Configurable ``timestamp`` from 0) and :meth:`Emulator.clock_error` makes its
sample clock run fast or slow.

Python API (used by ``navd demo`` and the tests)::

    emu = Emulator("drive", rate_hz=100, protocol="sdk", faults=Faults(flip_prob=0.01))
    path = emu.start()          # "/tmp/.../motionnode" (pty) or "socket://127.0.0.1:32078"
    emu.unplug(); emu.replug(); emu.stall(0.5)
    emu.value_fault("nan", 5.0); emu.reset(0.3); emu.clock_error(1.01)
    emu.samples_sent; emu.stop()

The frame encoding is :mod:`emulators.motionnode_wire`, the byte faults
:mod:`emulators.byte_faults`; run ``python -m emulators.motionnode --help`` for
the command line (:mod:`emulators.motionnode_cli`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import re
import select
import socket
import struct
import sys
import tempfile
import termios
import threading
import time
import tty
from collections import deque
from pathlib import Path
from typing import Any

from emulators.byte_faults import Faults
from emulators.imu_sources import Sample9, SampleSource, make_source
from emulators.motionnode_wire import WireFormat, encode_sample, handshake, legacy_serial_number, take_frames
from firmware_interface import legacy, sdk
from firmware_interface.commands import ConsoleReply, encode_console_reply

__all__ = ["PROTOCOLS", "VALUE_FAULTS", "Emulator", "Faults", "faulty_sample"]

PROTOCOLS = ("sdk", "legacy-serial")
VALUE_FAULTS = ("nan", "inf", "saturate", "stuck")
SATURATE_MPS2 = 1000.0  # far beyond any range: the wire clips it at the accelerometer's saturation


def faulty_sample(v: Sample9, kind: str, n: int, frozen: Sample9 | None) -> Sample9:
    """Sample ``n`` of a value fault (SI, accel xyz, gyro xyz, mag xyz).

    ``nan`` / ``inf``: every 4th sample has one gyro or magnetometer channel NaN / +-inf, the
    channel rotating (float32 carries both; the accelerometer is clipped on the wire);
    ``saturate``: a pothole every second, accel z at +full scale for 2 samples then -full scale
    for 2 (the wire clips at the range's saturation); ``stuck``: the sample at the fault's start,
    repeated (a frozen sensor)."""
    out = list(v)
    if kind in ("nan", "inf"):
        if n % 4 == 0:
            ch = 3 + (n // 4) % 6
            out[ch] = float("nan") if kind == "nan" else (float("inf") if (n // 4) % 2 else -float("inf"))
    elif kind == "saturate":
        phase = n % 100
        if phase < 4:
            out[2] = SATURATE_MPS2 if phase < 2 else -SATURATE_MPS2
    elif kind == "stuck":
        return frozen if frozen is not None else v
    else:
        raise ValueError(f"value fault must be one of {VALUE_FAULTS}")
    return (out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7], out[8])


class Emulator:
    """A software MotionNode on a pty or TCP; see the module doc.  Thread-safe; runs its own threads."""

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
        self._value_fault: tuple[str, float] | None = None  # (kind, until monotonic s)
        self._vf_n = 0
        self._frozen: Sample9 | None = None
        self._k_base = 0  # the device's own counter is k - _k_base (a reset restarts it)
        self._clock_ratio = 1.0  # device clock rate / true (1.01: 1 % fast)
        self.resets = 0
        self.value_faulted = 0
        self._pending_garbage = 0
        self._rx = bytearray()
        self._reset_pending = False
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

    def unplug(self, wait_read_s: float = 0.0) -> None:
        """Pull the cable: close the pty (readers get an error), remove the link; TCP: drop clients.

        Bytes the reader has not taken yet are lost with the pty, as with a real cable.  With
        ``wait_read_s`` > 0 the pull waits (up to that long, sending nothing) until the reader has
        taken every byte sent: a test can then hold the driver to "every sample sent was delivered"
        on a busy machine, where the reader may lag by more than a sample period.
        """
        with self._lock:
            self.unplugs += 1
            if self.transport == "pty":
                self._wait_read(wait_read_s)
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

    def value_fault(self, kind: str, seconds: float) -> None:
        """Damage the values (not the bytes) of the samples of the next ``seconds``: :func:`faulty_sample`."""
        if kind not in VALUE_FAULTS:
            raise ValueError(f"value fault must be one of {VALUE_FAULTS}")
        with self._lock:
            self._value_fault, self._vf_n, self._frozen = (kind, time.monotonic() + seconds), 0, None

    def reset(self, seconds: float) -> None:
        """Device restart: silent for ``seconds`` (the samples of that time are lost), then the SDK
        handshake again and the sample counter (the Configurable ``timestamp``) from 0."""
        with self._lock:
            self.resets += 1
            self._stall_until = time.monotonic() + seconds
            self._reset_pending = True

    def clock_error(self, ratio: float) -> None:
        """From now on the device's sample clock runs at ``ratio`` x its nominal rate (1.01: 1 % fast):
        ``rate_hz * ratio`` samples per true second, each still stamped one nominal period apart."""
        with self._lock:
            now = time.monotonic()
            k_now = self._k0 + int((now - self._t0) * self.rate_hz * self._clock_ratio) + 1
            self._clock_ratio = ratio
            self._t0, self._k0 = now, k_now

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
            "resets": self.resets,
            "value_faulted": self.value_faulted,
            "rate_hz": self.rate_hz,
            "url": self.url,
            **self.faults.counts,
        }

    # ------------------------------------------------------------ encoding
    def encode_sample(self, k: int) -> tuple[bytes, Sample9]:
        """Frame bytes for sample k and the SI values a perfect decoder recovers from them."""
        w = WireFormat(self.protocol, self.fmt, self.node_key, self.gselect, self.legacy_version,
                       self.legacy_inferred_channels, self.channels)
        v = self.source.sample(k, self.rate_hz)
        vf = self._value_fault
        if vf is not None:
            if time.monotonic() < vf[1]:
                if self._frozen is None:
                    self._frozen = v
                v = faulty_sample(v, vf[0], self._vf_n, self._frozen)
                self._vf_n += 1
                self.value_faulted += 1
            else:
                self._value_fault = None
        return encode_sample(w, v, k - self._k_base, self.rate_hz)

    def handshake(self) -> bytes:
        """What the SDK stream starts with: identity, then the device list (SDK23 mock server)."""
        return handshake(self.fmt, self.node_key)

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

    def _wait_read(self, timeout_s: float) -> None:
        """Until the pty's input queue (what the reader has not read) is empty, or ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self._slave is not None and time.monotonic() < deadline:
            try:
                waiting = struct.unpack("i", fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0"))[0]
            except OSError:
                return
            if waiting == 0:
                return
            time.sleep(0.002)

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
            period = 1.0 / (self.rate_hz * self._clock_ratio)  # the console may change it (node.set_time_step)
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
                if self._reset_pending and now >= self._stall_until:
                    # the device is back from its restart: a new session, its counter from 0
                    self._reset_pending = False
                    self._k_base = k
                    if self._plugged and self.protocol == "sdk":
                        self._out(self.handshake())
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
                for payload in take_frames(self._rx):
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
        return legacy_serial_number(self.legacy_version)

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
        period_old = 1.0 / (self.rate_hz * self._clock_ratio)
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
            for payload in take_frames(buf):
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
                    while not (got := take_frames(buf)):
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


def _listen(host: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    s.listen(4)
    return s


if __name__ == "__main__":
    from emulators.motionnode_cli import main

    sys.exit(main())
