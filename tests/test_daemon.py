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
from collections.abc import Callable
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


async def until(cond: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
    """Wait on the loop for ``cond`` (a generous timeout: the machine may be busy)."""
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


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
    pub = d.hub.published

    async def scenario(stop: asyncio.Event) -> None:
        # each step waits for what the next one needs, however slow the machine is
        try:
            await until(lambda: pub.get("/nav/state", 0) >= 100, "100 states in the first file")
            d.request_reopen()  # SIGHUP: a second file
            await until(lambda: len(d.recording_files) == 1, "the first file closed")
            fixes = pub.get("/gnss/fix", 0)
            emu.unplug()  # the driver flushes its decoder: a flush marker is recorded
            await until(lambda: d.drivers[1].state() != "ok", "the GNSS unplug seen")
            emu.replug()
            await until(lambda: pub.get("/gnss/fix", 0) >= fixes + 3, "fixes after the replug")
            await until(lambda: sum(m == "WATCHDOG=1" for m in list(listener.msgs)) >= 10, "10 watchdog pings")
            await until(lambda: pub.get("/nav/location", 0) >= 10, "navigation with a position")
        finally:
            stop.set()

    async def main() -> None:
        stop = asyncio.Event()
        task = asyncio.get_running_loop().create_task(scenario(stop))
        await d.run(stop, handle_signals=False)
        await task

    asyncio.run(main())
    emu.stop()
    msgs = listener.close()
    assert any(m.startswith("READY=1") for m in msgs)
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


def wait_until(cond: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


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
        assert listener.wait_for("READY=1", 60)
        assert len(_wait_file(rec, 1, 30)) == 1
        sent = emu.epochs_sent
        assert wait_until(lambda: emu.epochs_sent >= sent + 2, 30)  # fixes into the first file
        p.send_signal(signal.SIGHUP)
        assert len([f for f in _wait_file(rec, 2, 30) if f.name.endswith(".mcap")]) >= 1
        sent = emu.epochs_sent
        assert wait_until(lambda: emu.epochs_sent >= sent + 4, 30)  # and into the second
        assert listener.wait_for("WATCHDOG=1", 30)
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
    assert msgs[-1] == "STOPPING=1"
    files = sorted(rec.glob("*"))
    assert len(files) == 2 and all(f.suffix == ".mcap" for f in files), files
    fixes = sum(open_recording(f).count("/gnss/fix") for f in files)
    assert fixes >= 3


class BurstyImu(SteadyImu):
    """Delivers 100 Hz samples in bursts of 60 every 0.6 s (a USB adapter that buffers)."""

    bursts = 0

    async def run(self, emit) -> None:  # type: ignore[no-untyped-def]
        while True:
            await asyncio.sleep(0.6)
            t = host_time_s()
            for k in range(60):
                self.n += 1
                emit(ImuSample(t=t - 0.6 + k * 0.01, accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0, 0.0, 0.0],
                               seq=self.n))
            self.bursts += 1


def test_engine_queue_overflow_is_counted_recorded_and_replayed(tmp_path: Path) -> None:
    cfg = from_dict({"publisher": {"enabled": False}, "recording": {"dir": str(tmp_path)},
                     "events": {"enabled": False}})
    imu = BurstyImu()
    d = Daemon(cfg, [imu])
    d.engine_sub.maxsize = 25  # smaller than a burst: the engine queue must drop

    async def main() -> None:
        stop = asyncio.Event()

        async def three_bursts() -> None:
            try:
                await until(lambda: imu.bursts >= 3 and len(d.engine_sub) == 0, "3 bursts taken by the engine")
            finally:
                stop.set()

        task = asyncio.get_running_loop().create_task(three_bursts())
        await d.run(stop, handle_signals=False)
        await task

    asyncio.run(main())
    assert d.engine_sub.dropped >= 3 * 35  # each burst of 60 overflows a queue of 25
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


class Outputs(list):  # type: ignore[type-arg]
    def __call__(self, o: object) -> None:
        self.append(o)


def test_engine_loop_reports_lost_and_restored_devices_on_an_injected_clock() -> None:
    from navd.daemon.engine_loop import LOST_AFTER_S, EngineLoop
    from navd.daemon.hub import Hub
    from navd.estimation.engine.loader import make_engine

    now = [1000.0]
    out = Outputs()
    hub = Hub()
    el = EngineLoop(hub, make_engine(from_dict({})), out, clock=lambda: now[0])
    el.arrived("/gnss/fix", now[0])
    el.tick(0.0)
    now[0] += LOST_AFTER_S["/gnss/fix"]  # exactly the limit: not yet lost
    el.tick(0.0)
    assert not [o for o in out if getattr(o, "kind", "") == "gnss.lost"]
    now[0] += 0.01
    el.tick(0.0)
    el.tick(0.0)  # reported once
    lost = [o for o in out if getattr(o, "kind", "") == "gnss.lost"]
    assert len(lost) == 1 and lost[0].t == now[0] and lost[0].data["last_s"] == 1000.0
    now[0] += 2.0
    el.arrived("/gnss/fix", now[0])
    (back,) = [o for o in out if getattr(o, "kind", "") == "gnss.restored"]
    assert back.data["gap_s"] == round(now[0] - 1000.0, 3)
    # every tick recorded its advance time: the replay's input
    advances = [m for m in el.sub.drain()]  # the engine's own queue holds inputs only
    assert advances == [] and hub.published[ADVANCE_TOPIC] == 4
