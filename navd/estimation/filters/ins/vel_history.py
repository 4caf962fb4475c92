"""INS velocity history: the GNSS velocity lag is compensated with the INS velocity it lags behind."""

from __future__ import annotations

from collections import deque

import numpy as np

VEL_HISTORY_N = 130  # INS velocity samples kept (>= 10 ms apart): the lag is looked up in the last 1.3 s


class VelocityHistory:
    """(t, vn, ve, vd) every >= 10 ms over ~1.3 s (NED, m/s), looked up with linear interpolation."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, float, float, float]] = deque(maxlen=VEL_HISTORY_N)

    def __bool__(self) -> bool:
        return bool(self.samples)

    def clear(self) -> None:
        self.samples.clear()

    def add(self, t: float, v: tuple[float, float, float] | list[float]) -> None:
        """Record the velocity at t unless the last sample is younger than 10 ms."""
        vh = self.samples
        if not vh or t - vh[-1][0] >= 0.01 - 1e-9:
            vh.append((t, v[0], v[1], v[2]))

    def at(self, t: float, current: tuple[float, float, float] | list[float]) -> tuple[float, float, float]:
        """Velocity (NED) at time t (clamped to the history; ``current`` when it is empty)."""
        vh = self.samples
        if not vh:
            return current[0], current[1], current[2]
        if t >= vh[-1][0]:
            return vh[-1][1], vh[-1][2], vh[-1][3]
        prev = nxt = vh[0]
        if t <= prev[0]:
            return prev[1], prev[2], prev[3]
        for cur in reversed(vh):  # the lag is short: search from the newest
            if cur[0] <= t:
                prev = cur
                break
            nxt = cur
        r = (t - prev[0]) / max(nxt[0] - prev[0], 1e-9)
        return (prev[1] + r * (nxt[1] - prev[1]), prev[2] + r * (nxt[2] - prev[2]), prev[3] + r * (nxt[3] - prev[3]))

    def change(self, t: float, delay_s: float, current: tuple[float, float, float] | list[float]) -> np.ndarray:
        """Velocity change v(t) - v(t - delay) (NED, m/s)."""
        a = self.at(t, current)
        b = self.at(t - delay_s, current)
        return np.array((a[0] - b[0], a[1] - b[1], a[2] - b[2]))

    def accel_at(self, t: float, current: tuple[float, float, float] | list[float]) -> np.ndarray:
        """Acceleration (NED, m/s^2) at t: central difference over 0.2 s (zeros without enough history)."""
        v1 = self.at(t + 0.1, current)
        v0 = self.at(t - 0.1, current)
        if not self.samples or self.samples[0][0] > t - 0.1:
            return np.zeros(3)  # not enough history yet: no information on the lag
        return np.array(((v1[0] - v0[0]) / 0.2, (v1[1] - v0[1]) / 0.2, (v1[2] - v0[2]) / 0.2))
