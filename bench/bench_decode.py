"""MotionNode decode throughput: frames per second on one core.

    .venv/bin/python bench/bench_decode.py [--frames N]

Prints the framing decoder (firmware_interface.sdk_stream, Sensor frames ->
SensorMessage) in large and small (USB-sized) chunks, the legacy decoder, and
the full driver decoder (framing + timebase + plausibility -> ImuSample).
"""

from __future__ import annotations

import argparse
import time

from drivers.motionnode_decoder import MotionNodeDecoder
from emulators.byte_faults import Faults
from emulators.motionnode import Emulator
from firmware_interface import legacy, sdk
from firmware_interface.sdk_stream import SdkStreamDecoder


def best_of(fn, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    n = ap.parse_args().frames
    frames = [sdk.encode_message(sdk.SensorMessage((sdk.SensorElement(1, tuple(float(i % 97) + j for j in range(9))),)))
              for i in range(n)]
    stream = b"".join(frames)

    def whole() -> None:
        d = SdkStreamDecoder()
        out = d.feed(stream) + d.flush()
        assert len(out) == n

    def chunked(size: int) -> None:
        d = SdkStreamDecoder()
        got = 0
        for i in range(0, len(stream), size):
            got += len(d.feed(stream[i:i + size]))
        got += len(d.flush())
        assert got == n

    t = best_of(whole)
    print(f"sdk Sensor frames, one {len(stream) / 1e6:.1f} MB buffer: {n / t:,.0f} frames/s")
    for size in (4096, 64):
        t = best_of(lambda s=size: chunked(s))  # type: ignore[misc]
        print(f"sdk Sensor frames, {size}-byte chunks:        {n / t:,.0f} frames/s")

    emu = Emulator("static", 100.0, faults=Faults(flip_prob=0.01, seed=1))
    damaged = b"".join(emu.faults.apply(emu.encode_sample(k)[0]) for k in range(n // 4))

    def flipped() -> None:
        d = SdkStreamDecoder()
        d.feed(damaged)
        d.flush()

    t = best_of(flipped)
    print(f"sdk Sensor frames with 1 % flipped bytes:   {n / 4 / t:,.0f} frames/s")

    pk = legacy.encode_packet(legacy.LegacyPacket(tuple(range(100, 109)), 1700), 21)
    lstream = pk * (n // 4)

    def leg() -> None:
        d = legacy.LegacyStreamDecoder()
        d.feed(lstream)
        d.flush()

    t = best_of(leg)
    print(f"legacy 21-byte packets:                      {n / 4 / t:,.0f} frames/s")

    m = min(n, 50_000)
    chunks = [(frames[i], i / 100.0 + 0.002) for i in range(m)]

    def full() -> None:
        d = MotionNodeDecoder("sdk", 100.0)
        got = 0
        for data, ts in chunks:
            got += len(d.feed(data, ts))
        got += len(d.flush(m / 100.0))
        assert got == m

    t = best_of(full, repeat=2)
    print(f"driver decoder (frame per read -> ImuSample): {m / t:,.0f} samples/s")


if __name__ == "__main__":
    main()
