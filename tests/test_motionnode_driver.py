"""Integration: the MotionNode emulator on a real pty (and TCP) read by the async driver."""

from __future__ import annotations

import asyncio
import contextlib
import math
import statistics
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Any

import pytest
import serial
from driver_waits import until

from drivers.base import Backoff, RawChunk
from drivers.motionnode import MotionNodeDriver, driver_from_config
from drivers.motionnode_decoder import MotionNodeDecoder
from emulators.byte_faults import Faults
from emulators.motionnode import Emulator
from navd.config import Config
from navd.model.samples import ImuSample

RATE = 100.0
# white-noise std per sample of the generated static device at 100 Hz (thesis Tables 3.1/3.2)
SIGMA = [0.06 / 60 * 10, 0.057 / 60 * 10, 0.06 / 60 * 10,
         *(math.radians(n / 60 * 10) for n in (1.94, 2.71, 2.16)), 0.2, 0.2, 0.2]


Script = Callable[[Emulator, list[ImuSample]], Awaitable[None]]


def run_driver(emu: Emulator, driver: MotionNodeDriver, script: Script) -> tuple[list[ImuSample], list[RawChunk]]:
    """Run the driver while ``script`` waits for what it needs (events, never bare sleeps)."""
    samples: list[ImuSample] = []
    chunks: list[RawChunk] = []

    def emit(x: Any) -> None:
        (chunks if isinstance(x, RawChunk) else samples).append(x)

    async def main() -> None:
        task = asyncio.create_task(driver.run(emit))
        try:
            await script(emu, samples)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    asyncio.run(main())
    return samples, chunks


def vec(s: ImuSample) -> list[float]:
    return [*s.accel_mps2, *s.gyro_radps, *(s.mag_ut or [0.0, 0.0, 0.0])]


def seq_offset(samples: list[ImuSample], history: dict[int, tuple[float, ...]]) -> int:
    """Emulator sample number minus driver seq, from the samples that arrived bit-exact."""
    by_val = {tuple(v): k for k, v in history.items()}
    votes = Counter(by_val[tuple(vec(s))] - s.seq for s in samples if tuple(vec(s)) in by_val)
    assert votes, "no sample matched the emulator's values"
    return votes.most_common(1)[0][0]


def corrupt_count(samples: list[ImuSample], history: dict[int, tuple[float, ...]], off: int, n_sigma: float) -> int:
    bad = 0
    for s in samples:
        truth = history.get(s.seq + off)
        if truth is None:
            bad += 1  # a sample the emulator never sent at that place
            continue
        if any(abs(a - b) > n_sigma * sg for a, b, sg in zip(vec(s), truth, SIGMA, strict=True)):
            bad += 1
    return bad


@pytest.fixture
def static_emu() -> Any:
    emus: list[Emulator] = []

    def make(**kw: Any) -> Emulator:
        kw.setdefault("keep_history", 20000)
        e = Emulator("static", RATE, **kw)
        e.start()
        emus.append(e)
        return e

    yield make
    for e in emus:
        e.stop()


def test_clean_stream_count_and_timestamp_jitter(static_emu: Any) -> None:
    emu = static_emu()
    drv = MotionNodeDriver(emu.url, "sdk", RATE)

    async def script(e: Emulator, got: list[ImuSample]) -> None:  # 3 s of samples after the first 20
        await until(lambda: len(got) > 20 and got[-1].t > got[20].t + 3.05, "3 s of samples")

    samples, chunks = run_driver(emu, drv, script)
    ts = [s.t for s in samples]
    assert ts == sorted(ts)
    # count within 1 of rate x time over a 3 s window of the host timeline
    t0 = ts[20]
    n = sum(1 for t in ts if t0 <= t < t0 + 3.0)
    assert abs(n - RATE * 3.0) <= 1, n
    # no sample lost on a clean line
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    c = drv.counters()
    assert c["bad_frames"] == 0 and c["resyncs"] == 0 and c["gaps"] == 0
    # timestamp jitter vs arrival jitter (after the first 2 s the fit has converged)
    late = [s for s in samples if s.t > ts[0] + 1.0]
    dts = [b.t - a.t for a, b in zip(late, late[1:], strict=False)]
    arrivals = [ch.t_ns / 1e9 for ch in chunks if ch.t_ns / 1e9 > ts[0] + 1.0]
    das = [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)]
    sd_t, sd_a = statistics.pstdev(dts), statistics.pstdev(das)
    print(f"\nclean 100 Hz: {n} samples in 3 s; timestamp interval std {sd_t * 1e3:.4f} ms, "
          f"arrival interval std {sd_a * 1e3:.3f} ms, mean interval {statistics.mean(dts) * 1e3:.4f} ms")
    assert sd_t < 1e-4
    assert sd_a > sd_t
    assert statistics.mean(dts) == pytest.approx(0.01, abs=2e-5)
    # replay: the recorded raw chunks through a fresh decoder give the very same samples
    dec = MotionNodeDecoder("sdk", RATE)
    replay: list[ImuSample] = []
    completed_at: float | None = None  # arrival of the chunk that completed the first frame
    for ch in chunks:
        replay += dec.feed(ch.data, ch.t_ns / 1e9)
        if completed_at is None and dec.counters()["frames"] >= 1:
            completed_at = ch.t_ns / 1e9
    replay += dec.flush(chunks[-1].t_ns / 1e9)
    assert replay[: len(samples)] == samples[: len(replay)]
    assert abs(len(replay) - len(samples)) <= 3  # the live run was cancelled with a few samples held
    # host timestamps sit just before the arrival of the bytes that completed them (on the navd
    # timeline, not shifted by the hold); on a busy machine a frame may span two reads
    assert completed_at is not None
    assert -0.02 < samples[0].t - completed_at < 0.0 + 1e-3


def test_flipped_bytes_arrival_and_plausibility(static_emu: Any) -> None:
    emu = static_emu(faults=Faults(flip_prob=0.01, seed=11))
    drv = MotionNodeDriver(emu.url, "sdk", RATE)

    async def script(e: Emulator, got: list[ImuSample]) -> None:
        await until(lambda: len(got) >= 330, "330 samples")

    samples, _ = run_driver(emu, drv, script)
    history = dict(emu.history or [])
    off = seq_offset(samples, history)
    sent = [k for k in history if k >= samples[0].seq + off and k <= samples[-1].seq + off]
    got = {s.seq + off for s in samples}
    arrived = len(got & set(sent)) / len(sent)
    c = drv.counters()
    bad5 = corrupt_count(samples, history, off, 5.0)
    bad3 = corrupt_count(samples, history, off, 3.0)
    exact = sum(1 for s in samples if tuple(vec(s)) == history.get(s.seq + off))
    print(f"\n1 % flipped bytes, live: {len(sent)} sent, {arrived:.2%} arrived, {emu.faults.counts['damaged_frames']} frames "
          f"damaged, {c['header_repairs']} headers repaired, {c['bad_frames']} frames dropped, {c['channel_repairs']} "
          f"channels repaired, {c['plausibility_rejects'] + c['suspect_drops']} samples rejected; corrupt > 5 sigma: {bad5}, "
          f"> 3 sigma: {bad3}, bit-exact {exact}")
    assert arrived >= 0.97
    assert emu.faults.counts["damaged_frames"] > 50
    assert c["header_repairs"] + c["bad_frames"] > 0  # framing damage seen and counted
    assert c["channel_repairs"] > 0  # payload damage caught by the plausibility checks
    assert bad5 <= 0.01 * len(samples)


def test_undetectable_damage_slip_through_rate() -> None:
    """The same fault model over 20,000 samples (deterministic bytes, no pty) to resolve 0.1 %."""
    emu = Emulator("static", RATE, faults=Faults(flip_prob=0.01, seed=5))
    dec = MotionNodeDecoder("sdk", RATE)
    truth: dict[int, tuple[float, ...]] = {}
    out: list[ImuSample] = []
    n = 20000
    for k in range(n):
        frame, si = emu.encode_sample(k)
        truth[k] = si
        out += dec.feed(emu.faults.apply(frame), k / RATE + 0.002 + 0.001 * ((k * 7919) % 13) / 13)
    out += dec.flush(n / RATE + 1.0)
    assert [s.seq for s in out] == sorted({s.seq for s in out})  # in order, no duplicates
    bad5 = corrupt_count(out, truth, 0, 5.0)
    c = dec.counters()
    print(f"\n1 % flipped bytes, 20,000 samples: {len(out) / n:.2%} arrived, corrupt > 5 sigma {bad5} "
          f"({bad5 / n:.3%}), > 3 sigma {corrupt_count(out, truth, 0, 3.0)}, repairs {c['channel_repairs']}")
    assert len(out) / n >= 0.97
    assert bad5 / n < 0.001


def test_unplug_replug_survived_with_gap_reported(static_emu: Any) -> None:
    emu = static_emu()
    drv = MotionNodeDriver(emu.url, "sdk", RATE, backoff=Backoff(0.05, 0.2))
    marks: dict[str, float] = {}

    async def script(e: Emulator, got: list[ImuSample]) -> None:
        await until(lambda: len(got) >= 100, "100 samples")
        marks["sent_before"] = e.samples_sent
        e.unplug(wait_read_s=2.0)  # the bytes already sent reach the driver first, on a busy machine too
        t_unplug = time.monotonic()
        await until(lambda: drv.state() == "disconnected", "the disconnect")
        await asyncio.sleep(0.6)  # the outage (a lower bound: asserted from the measured length below)
        e.replug()
        marks["outage_s"] = time.monotonic() - t_unplug
        n = len(got)
        await until(lambda: drv.counters()["reconnects"] == 1 and len(got) > n + 100, "100 samples after the replug")

    samples, _ = run_driver(emu, drv, script)
    c = drv.counters()
    assert c["reconnects"] == 1 and len(drv.gap_log) == 1
    lost_at, back_at = drv.gap_log[0]
    outage = marks["outage_s"]
    assert outage - 0.2 < back_at - lost_at < outage + 1.0  # reopened within a backoff step of the replug
    # every sample sent before the unplug was delivered (the held ones flushed at the disconnect)
    history = dict(emu.history or [])
    off = seq_offset(samples, history)
    before = [s for s in samples if s.seq + off < marks["sent_before"]]
    assert len(before) >= marks["sent_before"] - samples[0].seq - off - 1
    # the gap shows in seq and in time, and both agree with the outage
    jumps = [(a, b) for a, b in zip(samples, samples[1:], strict=False) if b.seq - a.seq > 1]
    a, b = max(jumps, key=lambda ab: ab[1].seq - ab[0].seq)  # the outage
    assert b.t - a.t == pytest.approx((b.seq - a.seq) / RATE, abs=0.03)
    assert outage - 0.2 < b.t - a.t < outage + 1.0
    # any other jump is a stall of the emulator itself (a busy machine: it skips what it could not send
    # in time, counted in samples_lost), never a sample that was sent and not delivered
    for x, y in jumps:
        if (x, y) != (a, b):
            assert not [k for k in range(x.seq + 1 + off, y.seq + off) if k in history], (x.seq, y.seq)
            assert y.t - x.t == pytest.approx((y.seq - x.seq) / RATE, abs=0.03)
    assert c["missing_samples"] == sum(y.seq - x.seq - 1 for x, y in jumps)
    assert [s.t for s in samples] == sorted(s.t for s in samples)


def test_exclusive_open(static_emu: Any) -> None:
    emu = static_emu()
    first = serial.serial_for_url(emu.url, exclusive=True)
    try:
        with pytest.raises(serial.SerialException):
            serial.serial_for_url(emu.url, exclusive=True)
    finally:
        first.close()


def test_tcp_motion_service_with_console() -> None:
    emu = Emulator("static", RATE, transport="tcp", port=0, console_port=0)
    url = emu.start()
    try:
        drv = MotionNodeDriver(url, "sdk", 200.0, console_url=f"socket://127.0.0.1:{emu.console_port}", accel_range_g=2)

        async def script(e: Emulator, got: list[ImuSample]) -> None:
            await until(lambda: len(got) > 150, "150 samples")

        samples, chunks = run_driver(emu, drv, script)
    finally:
        emu.stop()
    assert emu.rate_hz == 200.0 and emu.gselect == 2  # configured through the Lua console
    assert len(samples) > 150
    # (the identity / device list may be gone: pyserial's socket open() discards what already arrived)
    # at most the one message cut at connect time: pyserial's socket open() drops bytes already received,
    # so the stream can start inside a message; everything after it must be clean
    assert drv.counters()["bad_frames"] <= 1
    assert statistics.mean(s.accel_mps2[2] for s in samples) == pytest.approx(9.81, abs=0.05)


def test_configurable_format_uses_the_device_clock(static_emu: Any) -> None:
    emu = static_emu(fmt="configurable")
    drv = MotionNodeDriver(emu.url, "sdk", RATE, fmt="configurable")

    async def script(e: Emulator, got: list[ImuSample]) -> None:
        await until(lambda: len(got) > 100, "100 samples")

    samples, _ = run_driver(emu, drv, script)
    assert emu.channels == ["a", "m", "g", "timestamp"]
    assert len(samples) > 100
    assert all(s.t_device is not None for s in samples)
    dts = [b.t - a.t for a, b in zip(samples[20:], samples[21:], strict=False)]
    assert statistics.mean(dts) == pytest.approx(0.01, abs=1e-4)


@pytest.mark.parametrize("inferred", [False, True])
def test_legacy_serial_handshake_and_packets(inferred: bool) -> None:
    emu = Emulator("static", RATE, "legacy-serial", legacy_version=10, legacy_inferred_channels=inferred)
    emu.start()
    try:
        drv = MotionNodeDriver(emu.url, "legacy-serial", RATE, legacy_inferred_channels=inferred)

        async def script(e: Emulator, got: list[ImuSample]) -> None:
            await until(lambda: len(got) > 80, "80 samples")

        samples, _ = run_driver(emu, drv, script)
    finally:
        emu.stop()
    assert emu.streaming  # started by the driver's start command
    assert len(samples) > 80
    az = statistics.mean(s.accel_mps2[2] for s in samples)
    assert az == pytest.approx(9.81, abs=0.05)  # 12-bit counts, +/-2 g nominal scale
    if inferred:
        assert all(s.mag_ut is not None for s in samples)
        assert statistics.mean(s.mag_ut[2] for s in samples if s.mag_ut) == pytest.approx(-48.0, abs=0.5)
    else:
        assert all(s.mag_ut is None and s.gyro_radps == [0.0, 0.0, 0.0] for s in samples)


def test_driver_from_config() -> None:
    drv = driver_from_config(Config())
    assert drv.url == "/dev/motionnode" and drv.protocol == "legacy-serial" and drv.rate_hz == 100.0
    assert drv.state() == "connecting"


def test_timebase_fits_clock_drift_not_jitter() -> None:
    import random

    from drivers.timebase import LinearTimebase

    rng = random.Random(4)
    tb = LinearTimebase()
    drift = 300e-6  # device clock 300 ppm slow against the host
    errs = []
    for k in range(6000):
        x = k / 100.0
        true_t = 50.0 + x * (1 + drift)
        t = tb.update(x, true_t + 0.001 + rng.expovariate(1 / 0.003))  # latency 1 ms + exponential jitter
        if k > 1500:
            errs.append(t - true_t)
    assert tb.rate - 1 == pytest.approx(drift, abs=2e-5)
    assert statistics.pstdev(errs) < 1e-4
    assert 0.0 < statistics.mean(errs) < 0.002  # the envelope sits at the minimum latency


def test_stall_and_framing_damage_offline() -> None:
    """A 0.5 s stall (samples lost, no bytes) and dropped bytes / garbage: seq and time stay consistent."""
    emu = Emulator("static", RATE, faults=Faults(drop_prob=0.002, garbage_prob=0.01, garbage_max=30, seed=9))
    dec = MotionNodeDecoder("sdk", RATE)
    out: list[ImuSample] = []
    for k in list(range(0, 500)) + list(range(550, 1500)):  # k 500..549 never sent (stall)
        frame, _ = emu.encode_sample(k)
        out += dec.feed(emu.faults.apply(frame), 10.0 + k / RATE + 0.002)
    out += dec.flush(30.0)
    c = dec.counters()
    assert c["bad_frames"] > 0 and c["resyncs"] > 0 and c["bytes_dropped"] > 0
    assert len(out) > 0.75 * 1450  # each drop costs its frame and (suspect) the one before
    seqs = [s.seq for s in out]
    assert seqs == sorted(set(seqs))
    # the sample number and the timestamp agree with the emulator's k everywhere, across the stall too
    for s in out:
        assert s.t == pytest.approx(10.0 + s.seq / RATE + 0.002, abs=0.006)
    after = [s for s in out if s.t > 10.0 + 5.6]
    assert after and after[0].seq >= 550
