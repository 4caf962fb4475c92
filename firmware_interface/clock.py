"""Device clock unwrapping and sequence-gap detection (pure, no I/O)."""

from __future__ import annotations

from dataclasses import dataclass


class ClockUnwrapper:
    """Unwrap a device counter that wraps at ``modulus`` ticks into a monotonic tick count.

    A step back of more than half the modulus is a wrap; a smaller step back
    is a *reset* (device restarted, or Configurable ``timestamp`` restarting at
    a new connection): counted, and the unwrapped count continues from the
    last value so the result stays monotonic.
    """

    def __init__(self, modulus: int | float, tick_s: float = 1.0) -> None:
        if modulus <= 0:
            raise ValueError("modulus must be positive")
        self.modulus = modulus
        self.tick_s = tick_s
        self._last: int | float | None = None
        self._base: int | float = 0
        self.wraps = 0
        self.resets = 0

    def update(self, raw: int | float) -> float:
        """Raw counter -> unwrapped device time in seconds."""
        last = self._last
        if last is not None:
            step = raw - last
            if step < -self.modulus / 2:
                self._base += self.modulus
                self.wraps += 1
            elif step < 0:
                self._base += last - raw  # reset: continue from the last value
                self.resets += 1
        self._last = raw
        return (raw + self._base) * self.tick_s


@dataclass
class GapReport:
    expected: int  # the value that should have come
    got: int
    missing: int  # samples lost (> 0), or 0 for a duplicate/backwards step


class SequenceTracker:
    """Detect gaps in a sample counter (device sequence or byte-derived index)."""

    def __init__(self, modulus: int | None = None) -> None:
        self.modulus = modulus
        self._next: int | None = None
        self.gaps = 0
        self.missing = 0
        self.duplicates = 0

    def update(self, seq: int) -> GapReport | None:
        exp = self._next
        m = self.modulus
        self._next = (seq + 1) % m if m else seq + 1
        if exp is None or seq == exp:
            return None
        diff = (seq - exp) % m if m else seq - exp
        if m and diff > m // 2:
            diff -= m
        if diff > 0:
            self.gaps += 1
            self.missing += diff
            return GapReport(exp, seq, diff)
        self.duplicates += 1
        return GapReport(exp, seq, 0)
