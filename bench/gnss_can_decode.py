"""Decode speed of the NMEA and CAN stream decoders (prints figures; not a test).

    .venv/bin/python bench/gnss_can_decode.py
"""

from __future__ import annotations

import time
from pathlib import Path

from drivers.can_odometry import CanOdometryDecoder, WheelSpec, WheelSpeedDecoder, load_dbc
from drivers.nmea_decoder import NmeaDecoder
from emulators.nmea import epochs_from_fixes, fixes_from_recording
from navd.importers.can_log import comma_frames

ROOT = Path(__file__).resolve().parent.parent
COMMA = ROOT / "tests/data/comma2k19"


def bench_nmea() -> None:
    data = b"".join(ln for ep in epochs_from_fixes(fixes_from_recording(None)) for ln in ep.lines)
    dec = NmeaDecoder()
    t0 = time.perf_counter()
    n = 0
    for rep in range(3):
        for i in range(0, len(data), 512):
            n += len(dec.feed(data[i : i + 512], rep * 1000.0 + i / 1e4))
    dt = time.perf_counter() - t0
    c = dec.counters()
    print(f"nmea: {c['sentences']} sentences, {n} fixes in {dt:.3f} s -> "
          f"{c['sentences'] / dt:,.0f} sentences/s, {dt / c['sentences'] * 1e6:.1f} us/sentence, "
          f"{dt / max(1, n) * 1e6:.0f} us/epoch (RMC+GGA+VTG+GST)")


def bench_can() -> None:
    raw = COMMA / "b0c9d2329ad1606b_2018-08-02--08-34-47/40/processed_log/CAN/raw_can"
    frames = list(comma_frames(raw))
    dec = CanOdometryDecoder(WheelSpeedDecoder(load_dbc(COMMA / "dbc/toyota_rav4_2017_pt_generated.dbc"),
                                               WheelSpec(channel=0)), time_base="can")
    t0 = time.perf_counter()
    n = 0
    for i in range(0, len(frames), 256):
        n += len(dec.feed_frames(frames[i : i + 256], 0.0))
    dt = time.perf_counter() - t0
    print(f"can: {len(frames)} frames ({n} wheel frames) in {dt:.3f} s -> {len(frames) / dt:,.0f} frames/s, "
          f"{dt / n * 1e6:.1f} us per wheel sample incl. skipping the other ids")


if __name__ == "__main__":
    bench_nmea()
    bench_can()
