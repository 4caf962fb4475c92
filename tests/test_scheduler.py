"""navd.daemon.scheduler: absolute deadlines (no drift), overruns counted and skipped.

The loops run on virtual time (an injected clock and sleep): the counts are exact and do not
depend on how busy the machine is.  One test runs on the real loop clock and waits for ticks.
"""

from __future__ import annotations

import asyncio

from navd.daemon.scheduler import PeriodicLoop


class VirtualTime:
    """A clock that only moves when the loop sleeps or a tick "works" (``advance``)."""

    def __init__(self) -> None:
        self.t = 0.0
        self.until = float("inf")
        self.reached = asyncio.Event()

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s

    async def sleep(self, dt_s: float) -> None:
        self.t += dt_s
        if self.t >= self.until - 1e-9:  # the end of the run: this sleep never returns (stop cancels it)
            self.reached.set()
            await asyncio.get_running_loop().create_future()
        await asyncio.sleep(0)

    async def run(self, lp: PeriodicLoop, duration_s: float) -> PeriodicLoop:
        """Run ``lp`` for ``duration_s`` of virtual time."""
        self.until = self.t + duration_s
        lp.start()
        await asyncio.wait_for(self.reached.wait(), 30.0)
        await lp.stop()
        return lp


def test_rate_does_not_drift_with_work_time() -> None:
    ticks: list[float] = []

    async def main() -> PeriodicLoop:
        vt = VirtualTime()

        def work(deadline: float) -> None:
            ticks.append(deadline)
            vt.advance(0.004)  # 40 % of the period: sleep(period) would run at ~71 Hz

        return await vt.run(PeriodicLoop("t", 0.01, work, clock=vt, sleep=vt.sleep), 1.0)

    lp = asyncio.run(main())
    assert lp.ticks == 100, lp.ticks  # deadlines 0.00 .. 0.99 s; the sleep to 1.00 s ends the run
    # deadlines are on the grid start + k * period
    assert all(abs(d - k * 0.01) < 1e-9 for k, d in enumerate(ticks)), ticks[:5]
    assert lp.overruns == 0 and lp.skipped == 0 and lp.max_late_s < 1e-9


def test_overrun_is_counted_and_missed_ticks_skipped() -> None:
    calls: list[float] = []

    async def main() -> PeriodicLoop:
        vt = VirtualTime()

        def work(deadline: float) -> None:
            calls.append(deadline)
            if len(calls) == 3:
                vt.advance(0.105)  # blocks the loop for ~10 periods

        return await vt.run(PeriodicLoop("t", 0.01, work, clock=vt, sleep=vt.sleep), 0.5)

    lp = asyncio.run(main())
    assert lp.overruns == 1
    assert lp.skipped == 9  # 0.095 s late at the 4th deadline: 9 whole periods missed
    assert lp.ticks + lp.skipped == 50  # the grid kept its place: 0.5 s of 10 ms deadlines
    # no burst: after the stall the next deadline is back on the grid, past the stall's end
    assert [round(c, 9) for c in calls[2:5]] == [0.02, 0.03, 0.13], calls[:6]
    gaps = [b - a for a, b in zip(calls, calls[1:], strict=False)]
    assert max(gaps) >= 0.09


def test_failing_tick_is_counted_and_loop_continues() -> None:
    n = {"c": 0}

    def work(_d: float) -> None:
        n["c"] += 1
        if n["c"] == 2:
            raise RuntimeError("boom")

    async def main() -> tuple[PeriodicLoop, bool, bool]:
        vt = VirtualTime()
        lp = await vt.run(PeriodicLoop("t", 0.01, work, clock=vt, sleep=vt.sleep), 0.1)
        healthy = lp.healthy(vt())
        # the watchdog's view: a loop that has not ticked for 4 periods (at least 1 s) is unhealthy
        stale = lp.healthy(vt() + 1.5)
        return lp, healthy, stale

    lp, healthy, stale = asyncio.run(main())
    assert lp.errors == 1 and lp.ticks == 10
    assert healthy and not stale


def test_real_clock_ticks_on_the_grid() -> None:
    """On the loop's real clock: wait for 20 ticks (generous timeout), the deadlines are the grid."""
    deadlines: list[float] = []

    async def main() -> PeriodicLoop:
        done = asyncio.Event()

        def work(deadline: float) -> None:
            deadlines.append(deadline)
            if len(deadlines) == 20:
                done.set()

        lp = PeriodicLoop("t", 0.005, work)
        lp.start()
        await asyncio.wait_for(done.wait(), 30.0)
        await lp.stop()
        return lp

    lp = asyncio.run(main())
    k = [round((d - deadlines[0]) / 0.005, 6) for d in deadlines]
    assert all(x == int(x) for x in k) and k == sorted(set(k))  # on the grid, increasing, no repeats
    assert lp.ticks == len(deadlines)
    # every grid point up to the last tick either ticked or was counted as skipped (the loop may skip more
    # points after it while it is being stopped on a busy machine; the exact count is the virtual-time test's)
    assert lp.ticks + lp.skipped >= int(k[-1]) + 1
