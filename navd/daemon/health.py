"""What the daemon reports about itself: rates, IMU latency, the Diagnostics message, the status line.

Pure bookkeeping on the loop thread: nothing here does I/O.  The clock is
injected (default ``time.monotonic``) so the rates can be tested by stepping it.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol

import numpy as np

from navd.model import topics
from navd.model.samples import Event, NavState

STALL_AFTER_S = 2.0  # IMU samples arriving but no state out for this long: the engine fuses nothing

# status() rate keys -> topic
STATUS_RATES = (("imu", topics.IMU), ("gnss", topics.GNSS_FIX), ("wheel", topics.WHEEL), ("state", topics.NAV_STATE))


class Rates:
    """Per-topic arrival rates over the last diagnostics period [Hz]."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._last: dict[str, int] = {}
        self._t = clock()
        self.hz: dict[str, float] = {}

    def update(self, counts: Mapping[str, int]) -> dict[str, float]:
        now = self.clock()
        dt = max(now - self._t, 1e-6)
        self.hz = {k: (v - self._last.get(k, 0)) / dt for k, v in counts.items()}
        self._last, self._t = dict(counts), now
        return self.hz


class Latency:
    """Arrival -> Zenoh put latency of IMU samples [s] (last N)."""

    def __init__(self, n: int = 20000) -> None:
        self.values: deque[float] = deque(maxlen=n)

    def add(self, v: float) -> None:
        self.values.append(v)

    def summary(self) -> dict[str, float]:
        """p50, p99 and max [us] of the window: the order statistics of a full sort, by a partial one
        (every diagnostics period over 20000 values: sorting them all was a visible cost)."""
        n = len(self.values)
        if not n:
            return {}
        i50, i99 = n // 2, min(n - 1, int(n * 0.99))
        v = np.partition(np.fromiter(self.values, dtype=float, count=n), (i50, i99, n - 1))
        return {"n": n, "p50_us": float(v[i50]) * 1e6, "p99_us": float(v[i99]) * 1e6, "max_us": float(v[n - 1]) * 1e6}


class FusionStall:
    """"IMU samples come in, no state comes out": the engine accepts nothing (F5: every sample dropped as
    late while the last state still said ``navigating``).  Pure; navd times [s] are passed in.

    :meth:`update` is called every engine tick; it returns the ``engine.stalled`` event when the
    condition starts (after the first state ever, so start-up is not a stall) and ``engine.resumed``
    when states come out again.  While :attr:`stalled`, the status mode is ``stalled``, the
    diagnostics say so and the daemon stops its watchdog pings (systemd restarts a wedged engine).
    """

    def __init__(self, after_s: float = STALL_AFTER_S) -> None:
        self.after_s = after_s
        self.stalled = False
        self.last_state_s: float | None = None
        self.since_s: float | None = None
        self.episodes = 0
        self._imu = False
        self._imu_since = -float("inf")

    def update(self, now: float, imu_arriving: bool, states_out: int,
               late_dropped: Callable[[], int | None] = lambda: None) -> Event | None:
        """``states_out``: states the engine produced in this tick; ``imu_arriving``: IMU not lost;
        ``late_dropped``: the engine's counter, read only when a stall starts."""
        if imu_arriving and not self._imu:
            self._imu_since = now  # the IMU (re)appeared: the engine gets its time to produce states
        self._imu = imu_arriving
        if states_out:
            self.last_state_s = now
            if self.stalled:
                self.stalled = False
                gap = now - (self.since_s or now)
                return Event(t=now, kind="engine.resumed", detail=f"states again after {gap:.1f} s without",
                             data={"stalled_s": round(gap, 3)})
            return None
        if (self.stalled or not imu_arriving or self.last_state_s is None
                or now - max(self.last_state_s, self._imu_since) <= self.after_s):
            return None
        self.stalled, self.since_s = True, self.last_state_s
        self.episodes += 1
        dropped = late_dropped()
        why = f"; {dropped} IMU samples dropped as late so far" if dropped else ""
        return Event(t=now, kind="engine.stalled",
                     detail=f"IMU samples arrive but no state for {now - self.last_state_s:.1f} s{why}",
                     data={"since_s": self.last_state_s, "late_dropped": dropped})

    def diagnostics(self, now: float) -> dict[str, Any]:
        return {"stalled": self.stalled, "episodes": self.episodes,
                "no_state_s": None if self.last_state_s is None else round(now - self.last_state_s, 3)}


class DeviceLike(Protocol):
    """The part of a driver the diagnostics read."""

    name: str

    def state(self) -> str: ...

    def counters(self) -> dict[str, int | float]: ...


def device_table(drivers: Iterable[DeviceLike], hz: Mapping[str, float], lost: Iterable[str],
                 device_of_topic: Mapping[str, str]) -> dict[str, Any]:
    """``Diagnostics.devices``: state, counters, sample rate [Hz] and lost flag per device."""
    devices: dict[str, Any] = {}
    for d in drivers:
        try:
            devices[d.name] = {"state": d.state(), "counters": d.counters()}
        except Exception as e:  # a driver bug must not stop the diagnostics
            devices[getattr(d, "name", "?")] = {"state": "error", "error": repr(e)}
    lost_topics = set(lost)
    for topic, dev in device_of_topic.items():
        if dev in devices:
            devices[dev]["rate_hz"] = round(hz.get(topic, 0.0), 2)
            devices[dev]["lost"] = topic in lost_topics
    return devices


def status(state: NavState | None, hz: Mapping[str, float], recording: str, uptime_s: float,
           stalled: bool = False) -> dict[str, Any]:
    """The short status the CLI prints and ``on_status`` callbacks get (mode ``stalled``: see FusionStall)."""
    st = state
    return {
        "mode": "stalled" if stalled else st.mode if st else "starting",
        "filter": st.filter if st else None,
        "speed_mps": st.speed_mps if st else None,
        "heading_deg": st.heading_deg if st else None,
        "position_std_m": st.std.position_m if st else None,
        "lat_deg": st.lat_deg if st else None,
        "lon_deg": st.lon_deg if st else None,
        "rates_hz": {k: round(hz.get(t, 0.0), 1) for k, t in STATUS_RATES},
        "recording": recording,
        "uptime_s": uptime_s,
    }


def status_line(s: Mapping[str, Any]) -> str:
    """systemd ``STATUS=`` text of a :func:`status` dict."""
    r = s["rates_hz"]
    return (f"mode={s['mode']} imu={r['imu']:.0f}Hz gnss={r['gnss']:.1f}Hz "
            f"state={r['state']:.0f}Hz rec={s['recording']}")
