"""Fixed-rate loops on absolute deadlines.

``while True: work(); await asyncio.sleep(period)`` drifts by the work time
and the sleep overshoot every period.  A :class:`PeriodicLoop` computes its
k-th deadline as ``start + k * period`` on the loop's monotonic clock
(``loop.time()``), so the mean rate is exact.  A tick that starts more than
``overrun_tolerance`` periods late is an *overrun*: it is counted, the missed
deadlines are skipped (never run in a burst) and the next deadline stays on
the original grid.

Loop affinity: everything runs on the event loop thread.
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


class PeriodicLoop:
    """Call ``fn(deadline_s)`` every ``period_s`` on absolute deadlines."""

    def __init__(self, name: str, period_s: float, fn: TickFn, *, overrun_tolerance: float = 1.0) -> None:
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
        self.last_tick_s: float | None = None  # loop time of the last completed tick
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
        loop = asyncio.get_running_loop()
        start = loop.time()
        k = 0
        while True:
            deadline = start + k * self.period_s
            delay = deadline - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            late = loop.time() - deadline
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
            self.last_tick_s = loop.time()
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
