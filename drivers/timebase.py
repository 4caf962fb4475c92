"""Device clock -> host timeline: a robust line fit of arrival times (shared by the drivers).

Arrival times are the true sample times plus a latency that is never
negative and jitters (USB polling, scheduling).  So the *lower envelope* of
``arrival - line`` is the stable quantity, not the mean:

* the line ``t_host = offset + rate * x`` (``x`` = device time in seconds: a
  sample count / nominal rate, or a device clock) drops at once to any arrival
  that comes earlier than it predicts (a new minimum latency);
* every ``block_s`` the lowest arrival of the block is kept; a least-squares
  line through the last ``window_s`` of block minima gives the clock rate
  ratio (drift, clipped to +/- ``max_drift``), and its lower support the
  offset.  The timestamps follow that line, so arrival jitter does not reach them.

Generic: the NMEA worker can map receiver time of fix to the host timeline
the same way (then ``residual`` is the receiver's output latency).
"""

from __future__ import annotations

from collections import deque


class LinearTimebase:
    def __init__(self, block_s: float = 1.0, window_s: float = 30.0, max_drift: float = 2e-3) -> None:
        self.block_s = block_s
        self.window_s = window_s
        self.max_drift = max_drift
        self.rate = 1.0  # host seconds per device second
        self.offset: float | None = None
        self._minima: deque[tuple[float, float]] = deque()
        self._block_start: float | None = None
        self._block_min: tuple[float, float] | None = None  # (x, t) with the lowest residual
        self._block_min_r = 0.0
        self.refits = 0

    def reset(self) -> None:
        self.__init__(self.block_s, self.window_s, self.max_drift)  # type: ignore[misc]

    def predict(self, x: float) -> float:
        """Host time of device time x (NaN-free: call after the first update)."""
        return (self.offset or 0.0) + self.rate * x

    def residual(self, x: float, t_arrival: float) -> float:
        """Arrival minus predicted time (the latency above the envelope); 0 before the first update."""
        if self.offset is None:
            return 0.0
        return t_arrival - self.predict(x)

    def rebase(self) -> None:
        """Forget the offset and its history but keep the fitted rate (after a gap: the new offset is
        only known to a fraction of a sample period, old minima would bend the rate fit)."""
        self.offset = None
        self._minima.clear()
        self._block_min = None
        self._block_start = None

    def shift(self, dx: float) -> None:
        """Re-anchor: device time was renumbered by dx (e.g. samples lost in a gap)."""
        if self.offset is not None:
            self.offset -= self.rate * dx
            self._minima = deque((x + dx, t) for x, t in self._minima)
            if self._block_min is not None:
                self._block_min = (self._block_min[0] + dx, self._block_min[1])

    def update(self, x: float, t_arrival: float) -> float:
        """Add one (device time, arrival) pair; return the host time of x."""
        if self.offset is None:
            self.offset = t_arrival - x
            self._block_start = x
        r = t_arrival - self.predict(x)
        if r < 0.0:
            self.offset += r
            r = 0.0
        if self._block_min is None or r < self._block_min_r:
            self._block_min = (x, t_arrival)
            self._block_min_r = r
        assert self._block_start is not None
        if x - self._block_start >= self.block_s:
            self._close_block()
            self._block_start = x
        return self.predict(x)

    def _close_block(self) -> None:
        if self._block_min is None:
            return
        self._minima.append(self._block_min)
        self._block_min = None
        while self._minima and self._minima[-1][0] - self._minima[0][0] > self.window_s:
            self._minima.popleft()
        pts = self._minima
        if len(pts) < 4:
            return
        n = len(pts)
        mx = sum(p[0] for p in pts) / n
        mt = sum(p[1] for p in pts) / n
        sxx = sum((p[0] - mx) ** 2 for p in pts)
        if sxx <= 0.0:
            return
        slope = sum((p[0] - mx) * (p[1] - mt) for p in pts) / sxx
        slope = min(1.0 + self.max_drift, max(1.0 - self.max_drift, slope))
        # lower support of the minima with that slope, but not below the running envelope's promise
        off = min(p[1] - slope * p[0] for p in pts)
        self.rate = slope
        self.offset = off
        self.refits += 1
