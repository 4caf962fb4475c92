"""Waiting for driver events in tests: a condition polled with a generous timeout, never a bare sleep."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

TIMEOUT_S = 20.0  # generous: a busy 2-core machine must pass; a healthy run waits milliseconds


async def until(cond: Callable[[], bool], what: str, timeout_s: float = TIMEOUT_S) -> None:
    """Return as soon as ``cond()`` holds; fail naming ``what`` after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        await asyncio.sleep(0.01)
