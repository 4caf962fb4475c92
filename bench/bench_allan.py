"""Benchmark: overlapping Allan deviation of a 1,000,000-sample, 6-channel log vs allantools.

Prints the time of navd's vectorised implementation (cumulative sums, all channels at once)
and of allantools.oadev (one channel at a time) on the same data and the same taus, and the
largest relative difference.  Goal: under 2 s, and faster than allantools.

    .venv/bin/python bench/bench_allan.py [--n 1000000] [--taus octave|dense] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from navd.analysis.allan import allan


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--taus", default="octave", choices=("octave", "dense"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rate = 100.0
    rng = np.random.default_rng(0)
    x = rng.normal(size=(args.n, 6)) * 0.01 + np.cumsum(rng.normal(size=(args.n, 6)), axis=0) * 1e-5
    x += np.array([0.4, -0.4, -0.3, 0.0, 0.0, -9.96])  # ADIS-like means

    best = np.inf
    res = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = allan(x, rate, taus=args.taus)
        best = min(best, time.perf_counter() - t0)
    assert res is not None
    print(f"navd allan (incl. EDF + confidence): {best:.3f} s  ({args.n} x 6, {res.taus_s.size} taus {args.taus})")

    try:
        import allantools
    except ImportError:
        print("allantools not installed: pip install allantools")
        return
    best_at = np.inf
    worst = 0.0
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        ads = [allantools.oadev(x[:, c], rate=rate, data_type="freq", taus=res.taus_s)[1] for c in range(6)]
        best_at = min(best_at, time.perf_counter() - t0)
    for c in range(6):
        worst = max(worst, float(np.max(np.abs(ads[c] / res.adev[:, c] - 1))))
    print(f"allantools.oadev x 6 channels:        {best_at:.3f} s  (max relative difference {worst:.1e})")
    print(f"speed-up: {best_at / best:.1f}x; goal < 2 s: {'met' if best < 2 else 'NOT met'}")


if __name__ == "__main__":
    main()
