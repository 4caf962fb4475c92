"""Fixed-rate loops on absolute deadlines.

``while True: work(); await asyncio.sleep(period)`` drifts by the work time
and the sleep overshoot every period.  A :class:`PeriodicLoop` computes its
k-th deadline as ``start + k * period`` on the loop's monotonic clock
(``loop.time()``), so the mean rate is exact.  A tick that starts more than
``overrun_tolerance`` periods late is an *overrun*: it is counted, the missed
deadlines are skipped (never run in a burst) and the next deadline stays on
the original grid.

Loop affinity: everything runs on the event loop thread.  The clock and the
sleep are injectable (default: ``loop.time`` and ``asyncio.sleep``) so tests
can run the loop on virtual time, without wall-clock sleeps.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Awaitable, Callable
from typing import Any

log = logging.getLogger(__name__)

TickFn = Callable[[float], Awaitable[None] | None]
Clock = Callable[[], float]
Sleep = Callable[[float], Awaitable[None]]


class PeriodicLoop:
    """Call ``fn(deadline_s)`` every ``period_s`` on absolute deadlines."""

    def __init__(self, name: str, period_s: float, fn: TickFn, *, overrun_tolerance: float = 1.0,
                 clock: Clock | None = None, sleep: Sleep = asyncio.sleep) -> None:
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.name = name
        self.period_s = period_s
        self.fn = fn
        self.overrun_tolerance = overrun_tolerance
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self.errors = 0
        self.max_late_s = 0.0
        self.last_tick_s: float | None = None  # clock time of the last completed tick [s]
        self.clock = clock  # None: the running loop's monotonic clock
        self.sleep = sleep
        self._task: asyncio.Task[None] | None = None

    def start(self) -> asyncio.Task[None]:
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"loop:{self.name}")
        return self._task

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    async def _run(self) -> None:
        now = self.clock or asyncio.get_running_loop().time
        start = now()
        k = 0
        while True:
            deadline = start + k * self.period_s
            delay = deadline - now()
            if delay > 0:
                await self.sleep(delay)
            late = now() - deadline
            self.max_late_s = max(self.max_late_s, late)
            if late > self.overrun_tolerance * self.period_s:
                missed = int(math.floor(late / self.period_s))
                self.overruns += 1
                self.skipped += missed
                log.debug("%s: overrun, %.1f ms late, skipping %d ticks", self.name, late * 1e3, missed)
                k += missed
            try:
                res = self.fn(deadline)
                if res is not None:
                    await res
            except asyncio.CancelledError:
                raise
            except Exception:  # a bug in one tick must not stop the loop; counted and logged
                self.errors += 1
                log.exception("%s: tick failed", self.name)
            self.ticks += 1
            self.last_tick_s = now()
            k += 1

    def healthy(self, now_s: float, max_age_periods: float = 4.0, min_age_s: float = 1.0) -> bool:
        """True when the loop ticked recently (for the systemd watchdog)."""
        if self.last_tick_s is None:
            return False
        return now_s - self.last_tick_s <= max(min_age_s, max_age_periods * self.period_s)

    def stats(self) -> dict[str, Any]:
        return {
            "period_s": self.period_s,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "errors": self.errors,
            "max_late_ms": round(self.max_late_s * 1e3, 3),
        }
