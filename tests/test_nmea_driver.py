"""NMEA emulator on a real pty -> NmeaDriver, with an unplug/replug in the middle."""

from __future__ import annotations

import asyncio
import contextlib
import subprocess
import sys
import time
from pathlib import Path

from driver_waits import until

from drivers.base import Backoff, RawChunk
from drivers.nmea import NmeaDecoder, NmeaDriver
from emulators.nmea import Emulator, Faults, fixes_from_recording
from navd.model.samples import GnssFix


def test_emulator_pty_driver_unplug_replug(tmp_path: Path) -> None:
    fixes = fixes_from_recording(None)[100:160]
    link = tmp_path / "gnss"
    emu = Emulator(fixes, link=link, speed=20.0, loop=True, faults=Faults(bad_checksum=0.05, seed=1))
    got: list[GnssFix] = []
    raw: list[RawChunk] = []
    states: list[str] = []

    def emit(x: object) -> None:
        if isinstance(x, GnssFix):
            got.append(x)
        elif isinstance(x, RawChunk):
            raw.append(x)

    drv = NmeaDriver(str(link), 115200, silent_timeout_s=0.5, backoff=Backoff(0.05, 0.2))

    async def scenario() -> None:
        emu.start()
        task = asyncio.create_task(drv.run(emit))
        await until(lambda: len(got) > 5, "fixes")
        states.append(drv.state())
        n_before = len(got)
        emu.unplug()
        await until(lambda: drv.state() != "ok", "the disconnect")
        states.append(drv.state())
        emu.replug()
        await until(lambda: drv.c["connects"] >= 2 and len(got) > n_before + 5, "fixes after the replug")
        states.append(drv.state())
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        assert n_before > 5 and len(got) > n_before + 5

    try:
        asyncio.run(scenario())
    finally:
        emu.stop()
    c = drv.counters()
    assert states[0] == "ok" and states[1] in ("connecting", "disconnected") and states[2] == "ok"
    assert c["connects"] >= 2 and c["disconnects"] >= 1
    assert c["bad_checksums"] > 0  # injected faults were seen and dropped
    by_t = {round(f.t_utc or 0, 3): f for f in fixes}
    for f in got:  # every fix that came through is one of the source fixes
        if f.has_fix:
            src = by_t[round(f.t_utc or 0, 3)]
            assert abs((f.lat_deg or 0) - (src.lat_deg or 0)) < 1e-7
            if f.alt_m is not None:  # null when the GGA was among the dropped bad-checksum lines
                assert abs(f.alt_m - (src.alt_m or 0)) < 0.001
        assert f.t_host is not None and f.latency_s is not None and f.latency_s >= 0
    # replay: the raw chunks through a fresh decoder, flushing at each flush marker (an empty chunk),
    # give the very same fixes
    dec = NmeaDecoder()
    replayed = [f for r in raw for f in (dec.feed(r.data, r.t_ns / 1e9) if r.data else dec.flush(r.t_ns / 1e9))]
    assert sum(1 for r in raw if not r.data) == 2  # the unplug and the cancel
    assert replayed == got


def test_emulator_cli_help() -> None:
    out = subprocess.run([sys.executable, "-m", "emulators.nmea", "--help"], capture_output=True, text=True,
                         timeout=60, cwd=Path(__file__).parent.parent)
    assert out.returncode == 0 and "--bad-checksum" in out.stdout and "pty" in out.stdout


def test_emulator_plays_gpsd_log_with_silence(tmp_path: Path) -> None:
    log = Path(__file__).parent / "data" / "gpsd" / "bu353s4.log"
    emu = Emulator(log, link=tmp_path / "g", speed=50.0, loop=False)
    assert len(emu.epochs) == 25
    got: list[GnssFix] = []
    drv = NmeaDriver(str(tmp_path / "g"), 4800, silent_timeout_s=0.15)

    async def scenario() -> str:
        emu.start()
        task = asyncio.create_task(drv.run(lambda x: got.append(x) if isinstance(x, GnssFix) else None))
        await until(lambda: len(got) >= 3, "three fixes")
        emu.silence(5.0)
        await until(lambda: drv.state() != "ok", "the silence")
        st = drv.state()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return st

    try:
        assert asyncio.run(scenario()) == "silent"
    finally:
        emu.stop()
    assert len(got) >= 3


def test_optional_receiver_configuration_is_sent(tmp_path: Path) -> None:
    """init_commands go to the receiver with their checksum after the port opens."""
    import os
    import select

    emu = Emulator(fixes_from_recording(None)[:5], link=tmp_path / "g", speed=1.0, loop=False)
    drv = NmeaDriver(str(tmp_path / "g"), 9600, init_commands=["$PMTK220,200"])
    received = b""

    async def scenario() -> None:
        nonlocal received
        emu.start()
        task = asyncio.create_task(drv.run(lambda x: None))
        await until(lambda: drv.c["connects"] == 1, "the open")
        master = emu._master
        assert master is not None
        deadline = time.monotonic() + 20.0
        while b"\r\n" not in received and time.monotonic() < deadline:  # what the open wrote
            if select.select([master], [], [], 0.1)[0]:
                received += os.read(master, 1024)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    try:
        asyncio.run(scenario())
    finally:
        emu.stop()
    assert b"$PMTK220,200*2C\r\n" in received
