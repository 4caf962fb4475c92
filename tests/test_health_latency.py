"""navd.daemon.health.Latency.summary: the order statistics of a full sort (p50, p99, max)."""

from __future__ import annotations

import random

from navd.daemon.health import Latency


def test_latency_summary_is_the_sorted_window() -> None:
    rnd = random.Random(3)
    for n in (1, 2, 99, 100, 101, 20000, 25000):
        lat = Latency()
        for _ in range(n):
            lat.add(rnd.expovariate(5000.0))
        v = sorted(lat.values)  # the window (the last 20000)
        assert lat.summary() == {"n": len(v), "p50_us": v[len(v) // 2] * 1e6,
                                 "p99_us": v[min(len(v) - 1, int(len(v) * 0.99))] * 1e6, "max_us": v[-1] * 1e6}
    assert Latency().summary() == {}
