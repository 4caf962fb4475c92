"""navd.daemon.scheduler: absolute deadlines (no drift), overruns counted and skipped."""

from __future__ import annotations

import asyncio
import time

from navd.daemon.scheduler import PeriodicLoop


def test_rate_does_not_drift_with_work_time() -> None:
    ticks: list[float] = []

    def work(deadline: float) -> None:
        ticks.append(deadline)
        time.sleep(0.004)  # 40 % of the period: sleep(period) would run at ~71 Hz

    async def main() -> PeriodicLoop:
        lp = PeriodicLoop("t", 0.01, work)
        lp.start()
        await asyncio.sleep(1.0)
        await lp.stop()
        return lp

    lp = asyncio.run(main())
    assert 95 <= lp.ticks <= 102, lp.ticks
    # deadlines are on the grid start + k * period
    d = [b - a for a, b in zip(ticks, ticks[1:], strict=False)]
    assert max(abs(x - 0.01) for x in d) < 1e-9
    assert lp.overruns == 0


def test_overrun_is_counted_and_missed_ticks_skipped() -> None:
    calls: list[float] = []

    def work(deadline: float) -> None:
        calls.append(deadline)
        if len(calls) == 3:
            time.sleep(0.105)  # blocks the loop for ~10 periods

    async def main() -> PeriodicLoop:
        lp = PeriodicLoop("t", 0.01, work)
        lp.start()
        await asyncio.sleep(0.5)
        await lp.stop()
        return lp

    lp = asyncio.run(main())
    assert lp.overruns >= 1
    assert lp.skipped >= 9
    assert lp.ticks + lp.skipped >= 45  # the grid kept its place
    # no burst: after the stall the next deadlines are >= the stall end
    gaps = [b - a for a, b in zip(calls, calls[1:], strict=False)]
    assert max(gaps) >= 0.09


def test_failing_tick_is_counted_and_loop_continues() -> None:
    n = {"c": 0}

    def work(_d: float) -> None:
        n["c"] += 1
        if n["c"] == 2:
            raise RuntimeError("boom")

    async def main() -> PeriodicLoop:
        lp = PeriodicLoop("t", 0.01, work)
        lp.start()
        await asyncio.sleep(0.1)
        healthy = lp.healthy(asyncio.get_running_loop().time())
        await lp.stop()
        assert healthy
        return lp

    lp = asyncio.run(main())
    assert lp.errors == 1 and lp.ticks >= 5
