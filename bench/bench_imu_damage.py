"""Damage model figures for the MotionNode decoder: arrival and slip-through at flipped-byte rates.

    .venv/bin/python bench/bench_imu_damage.py [--samples N] [--source static|drive]

Encodes the emulator's source at 100 Hz, damages the bytes (Faults), decodes with the driver's
MotionNodeDecoder and compares every delivered sample with the value the emulator encoded.
"Corrupt" = some channel off by more than n sigma of the static device's white noise per sample.
"""

from __future__ import annotations

import argparse
import math

from drivers.motionnode_decoder import MotionNodeDecoder
from emulators.byte_faults import Faults
from emulators.motionnode import Emulator

SIGMA = [0.01, 0.0095, 0.01, *(math.radians(n / 60 * 10) for n in (1.94, 2.71, 2.16)), 0.2, 0.2, 0.2]


def run(source: str, flip: float, n: int) -> str:
    emu = Emulator(source, 100.0, faults=Faults(flip_prob=flip, seed=5))
    dec = MotionNodeDecoder("sdk", 100.0)
    truth = {}
    out = []
    for k in range(n):
        frame, si = emu.encode_sample(k)
        truth[k] = si
        out += dec.feed(emu.faults.apply(frame), k / 100.0 + 0.002 + 0.001 * ((k * 7919) % 13) / 13)
    out += dec.flush(n / 100.0 + 1)

    def bad(m: float) -> int:
        return sum(1 for s in out if any(abs(a - b) > m * sg for a, b, sg in zip(
            [*s.accel_mps2, *s.gyro_radps, *(s.mag_ut or [0, 0, 0])], truth[s.seq], SIGMA, strict=True)))

    c = dec.counters()
    return (f"{source:6s} flip {flip:5.3f}: arrived {len(out) / n:7.2%}  corrupt >3sd {bad(3) / n:6.3%} >5sd {bad(5) / n:6.3%} "
            f">10sd {bad(10) / n:6.3%}  header repairs {c['header_repairs']}, frames dropped {c['bad_frames']}, "
            f"channel repairs {c['channel_repairs']}, rejects {c['plausibility_rejects'] + c['suspect_drops']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--source", action="append", choices=("static", "drive"))
    a = ap.parse_args()
    for src in a.source or ["static", "drive"]:
        for flip in (0.0, 0.001, 0.01, 0.03):
            print(run(src, flip, a.samples), flush=True)


if __name__ == "__main__":
    main()
