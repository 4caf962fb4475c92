"""The daemon with real parts: NMEA emulator on a pty + the real NMEA driver, real MCAP, real Zenoh,
`navd run` as a subprocess under a real sd_notify datagram socket."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from drivers import nmea
from drivers.base import host_time_s
from emulators import nmea as nmea_emulator
from navd.config import from_dict
from navd.daemon.sdnotify import Notifier
from navd.daemon.service import ADVANCE_TOPIC, Daemon
from navd.model.samples import ImuSample
from navd.recording.reader import open_recording
from navd.study.replay import replay


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class NotifyListener:
    """A real sd_notify datagram socket read by a thread (like systemd's)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.msgs: list[str] = []
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.1)
        self._stop = False
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                self.msgs.append(self.sock.recv(4096).decode())
            except OSError:
                continue

    def wait_for(self, prefix: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(m.startswith(prefix) for m in list(self.msgs)):
                return True
            time.sleep(0.02)
        return False

    def close(self) -> list[str]:
        time.sleep(0.2)
        self._stop = True
        self._th.join(2)
        self.sock.close()
        return self.msgs


class SteadyImu:
    """A stand-in IMU (no raw bytes): 100 Hz samples on the host clock."""

    name = "imu"

    def __init__(self) -> None:
        self.n = 0

    async def run(self, emit) -> None:  # type: ignore[no-untyped-def]
        t0 = time.monotonic()
        while True:
            self.n += 1
            emit(ImuSample(t=host_time_s(), accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0, 0.0, 0.0], seq=self.n))
            await asyncio.sleep(max(0.0, t0 + self.n * 0.01 - time.monotonic()))

    def counters(self) -> dict[str, int]:
        return {"samples": self.n}

    def state(self) -> str:
        return "ok"


def test_daemon_records_every_input_in_order_and_replays_exactly(tmp_path: Path) -> None:
    emu = nmea_emulator.Emulator(source=None, link=tmp_path / "gnss", speed=5.0)
    url = emu.start()
    cfg = from_dict({"publisher": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
                     "recording": {"dir": str(tmp_path / "rec")}})
    sock_path = str(tmp_path / "notify")
    listener = NotifyListener(sock_path)
    notifier = Notifier({"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "200000"})
    imu = SteadyImu()
    d = Daemon(cfg, [imu, nmea.NmeaDriver(url, options=nmea.options_from_config(cfg.gnss))], notifier=notifier)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.call_later(1.5, d.request_reopen)  # SIGHUP: a second file
        loop.call_later(2.0, emu.unplug)
        loop.call_later(2.5, emu.replug)
        loop.call_later(4.0, stop.set)
        await d.run(stop, handle_signals=False)

    asyncio.run(main())
    emu.stop()
    msgs = listener.close()
    assert any(m.startswith("READY=1") for m in msgs)
    assert sum(m == "WATCHDOG=1" for m in msgs) >= 10  # every 0.1 s while healthy
    assert any(m.startswith("STATUS=mode=") for m in msgs) and msgs[-1] == "STOPPING=1"

    files = d.recording_files
    assert len(files) == 2 and all(Path(f).exists() and not f.endswith(".part") for f in files)
    imu_count = 0
    topics: set[str] = set()
    for f in files:
        r = open_recording(f)
        assert not r.recovered
        topics |= set(r.topics)
        seqs = [m.sequence for m in r.messages(log_time_order=False)]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # one writer, hub order
        imu_count += r.count("/imu")
        assert r.config().recording.dir == cfg.recording.dir
    for t in ("/imu", "/gnss/fix", "/raw/nmea", "/nav/state", ADVANCE_TOPIC, "/diagnostics", "/nav/location",
              "/gnss/location"):
        assert t in topics, t
    assert imu_count == d.hub.published["/imu"]  # nothing lost between hub and disk
    assert d.hub.stats()["subscribers"]["recorder"]["dropped"] == 0

    # exact replay, with the NMEA bytes re-decoded by the driver's decoder: the first file alone,
    # and the whole session (the engine state carries over into the second file)
    for fs in ([files[0]], files):
        res = replay(fs, check=True)
        assert res.kind == "live"
        assert res.check is not None and res.check["identical"], res.check
        assert res.check["compared"] > 50 and "note" not in res.check
        dec = res.decoders["/gnss/fix"]
        assert dec.decoded > 0 and dec.mismatched == 0 and dec.recorded_only == 0 and dec.decoded_only == 0
    alone = replay(files[1], check=True)
    assert alone.check is not None and "file 2 of its session" in alone.check.get("note", "")
    # the check can fail: a different configuration changes the states
    other = from_dict({**cfg.to_dict(), "engine": {**cfg.to_dict()["engine"], "rate_hz": 25.0}})
    res = replay(files[0], check=True, config=other)
    assert res.check is not None and not res.check["identical"]


def _wait_file(pattern_dir: Path, n: int, timeout: float) -> list[Path]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = sorted(pattern_dir.glob("*.mcap*"))
        if len(got) >= n:
            return got
        time.sleep(0.05)
    return sorted(pattern_dir.glob("*.mcap*"))


def test_navd_run_notify_sighup_sigterm(tmp_path: Path) -> None:
    emu = nmea_emulator.Emulator(source=None, link=tmp_path / "gnss", speed=2.0)
    url = emu.start()
    rec = tmp_path / "rec"
    conf = tmp_path / "navd.toml"
    conf.write_text(
        f'[imu]\ndriver = "none"\n[gnss]\nurl = "{url}"\n[recording]\ndir = "{rec}"\n'
        f'[publisher]\nlisten = ["tcp/127.0.0.1:{free_port()}"]\n'
    )
    sock_path = str(tmp_path / "notify")
    listener = NotifyListener(sock_path)
    env = {**os.environ, "NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "500000"}
    p = subprocess.Popen([sys.executable, "-m", "navd", "run", "--config", str(conf)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listener.wait_for("READY=1", 15)
        assert len(_wait_file(rec, 1, 5)) == 1
        time.sleep(1.0)
        p.send_signal(signal.SIGHUP)
        assert len([f for f in _wait_file(rec, 2, 5) if f.name.endswith(".mcap")]) >= 1
        time.sleep(0.5)
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=5)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
        emu.stop()
    err = p.stderr.read() if p.stderr else ""
    assert rc == 0, err
    assert took < 2.0, took
    msgs = listener.close()
    assert "WATCHDOG=1" in msgs and msgs[-1] == "STOPPING=1"
    files = sorted(rec.glob("*"))
    assert len(files) == 2 and all(f.suffix == ".mcap" for f in files), files
    fixes = sum(open_recording(f).count("/gnss/fix") for f in files)
    assert fixes >= 3


class BurstyImu(SteadyImu):
    """Delivers 100 Hz samples in bursts of 60 every 0.6 s (a USB adapter that buffers)."""

    async def run(self, emit) -> None:  # type: ignore[no-untyped-def]
        while True:
            await asyncio.sleep(0.6)
            t = host_time_s()
            for k in range(60):
                self.n += 1
                emit(ImuSample(t=t - 0.6 + k * 0.01, accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0, 0.0, 0.0],
                               seq=self.n))


def test_engine_queue_overflow_is_counted_recorded_and_replayed(tmp_path: Path) -> None:
    cfg = from_dict({"publisher": {"enabled": False}, "recording": {"dir": str(tmp_path)},
                     "events": {"enabled": False}})
    d = Daemon(cfg, [BurstyImu()])
    d.engine_sub.maxsize = 25  # smaller than a burst: the engine queue must drop

    async def main() -> None:
        stop = asyncio.Event()
        asyncio.get_running_loop().call_later(2.2, stop.set)
        await d.run(stop, handle_signals=False)

    asyncio.run(main())
    assert d.engine_sub.dropped >= 3 * 35
    kinds = [e.kind for e in d.events]
    assert "engine.input_dropped" in kinds
    (f,) = d.recording_files
    r = open_recording(f)
    dropped = [s for m in r.messages("/engine/dropped") for s in m.value["seqs"]]
    assert len(dropped) == d.engine_sub.dropped
    assert r.count("/imu") == d.hub.published["/imu"]  # the recorder still has every sample
    res = replay(f, check=True)
    assert res.dropped_inputs == len(dropped)
    assert res.pushed["/imu"] == r.count("/imu") - len(dropped)
    assert res.check is not None and res.check["identical"], res.check
