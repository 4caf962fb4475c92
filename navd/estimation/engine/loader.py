"""Pick the engine the daemon and replay drive (one place, so both always agree).

The real engine is :class:`navd.estimation.engine.engine.Engine` (estimation issue).  While that
module does not exist yet, :class:`DeadReckoningPlaceholder` stands in; it
says so in every state's ``filter`` field (``deadreckoning-placeholder``) so a
recording made with it can never be mistaken for a filter's output.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Protocol

from navd.config import Config
from navd.model.samples import Event, GnssFix, ImuSample, NavState, NavStd, WheelSpeed

log = logging.getLogger(__name__)

PLACEHOLDER_NAME = "deadreckoning-placeholder"
_EARTH_R_M = 6_378_137.0


class EngineLike(Protocol):
    def push(self, sample: Any) -> None: ...

    def advance_to(self, t_s: float) -> list[Any]: ...

    def finish(self) -> list[Any]: ...

    def diagnostics(self) -> dict[str, Any]: ...


def make_engine(config: Config, filter_name: str | None = None) -> EngineLike:
    try:
        from navd.estimation.engine.engine import Engine
    except ModuleNotFoundError as e:
        if e.name != "navd.estimation.engine.engine":
            raise
        log.warning("navd.estimation.engine.engine is not available: using the %s", PLACEHOLDER_NAME)
        return DeadReckoningPlaceholder(config)
    eng: EngineLike = Engine(config, filter_name)
    return eng


class DeadReckoningPlaceholder:
    """Constant-velocity extrapolation of the last GNSS fix, on the engine's delayed horizon.

    Same contract as the Engine: deterministic; ``advance_to(t)`` consumes the
    inputs with sample time <= t - horizon in time order and emits one state per
    filter period of sensor (IMU) time.
    """

    def __init__(self, config: Config) -> None:
        self.period_s = 1.0 / config.engine.rate_hz
        self.horizon_s = config.engine.horizon_s
        self._pending: list[tuple[float, int, Any]] = []
        self._n = 0
        self._fix: GnssFix | None = None
        self._next_out: float | None = None
        self._distance_m = 0.0
        self._last_pos: tuple[float, float] | None = None
        self._outage = False
        self.pushed = 0
        self.states = 0

    def push(self, sample: Any) -> None:
        if not isinstance(sample, (ImuSample, GnssFix, WheelSpeed)):
            return
        self._n += 1
        self.pushed += 1
        self._pending.append((sample.t, self._n, sample))

    def _state(self, t: float) -> NavState:
        fix = self._fix
        mode = "warming"
        lat = lon = alt = None
        ve = vn = 0.0
        std = NavStd(position_m=1e3, velocity_mps=10.0, heading_deg=180.0)
        heading = None
        if fix is not None and fix.lat_deg is not None and fix.lon_deg is not None:
            age = t - fix.t
            if fix.vel_ne_mps is not None:
                vn, ve = fix.vel_ne_mps
            lat = fix.lat_deg + math.degrees(vn * age / _EARTH_R_M)
            lon = fix.lon_deg + math.degrees(ve * age / (_EARTH_R_M * max(math.cos(math.radians(fix.lat_deg)), 1e-6)))
            alt = fix.alt_m
            mode = "outage" if age > 2.0 else "navigating"
            h0 = fix.h_std_m if fix.h_std_m is not None else 5.0
            std = NavStd(position_m=h0 + 2.0 * max(age, 0.0), velocity_mps=0.5 + 0.2 * max(age, 0.0), heading_deg=10.0)
            if math.hypot(ve, vn) > 0.5:
                heading = math.degrees(math.atan2(ve, vn)) % 360.0
        if lat is not None and lon is not None:
            if self._last_pos is not None:
                dn = math.radians(lat - self._last_pos[0]) * _EARTH_R_M
                de = math.radians(lon - self._last_pos[1]) * _EARTH_R_M * math.cos(math.radians(lat))
                self._distance_m += math.hypot(dn, de)
            self._last_pos = (lat, lon)
        self.states += 1
        return NavState(
            t=t, mode=mode, filter=PLACEHOLDER_NAME, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_enu_mps=[ve, vn, 0.0], speed_mps=math.hypot(ve, vn), heading_deg=heading,
            roll_deg=None, pitch_deg=None, distance_m=self._distance_m, std=std,
        )

    def _process(self, t_limit: float) -> list[Any]:
        self._pending.sort(key=lambda x: (x[0], x[1]))
        out: list[Any] = []
        i = 0
        for i, (t, _n, s) in enumerate(self._pending):  # noqa: B007 - i used after the loop
            if t > t_limit:
                break
            if isinstance(s, GnssFix):
                if s.has_fix:
                    if self._outage:
                        out.append(Event(t=t, kind="gnss.regained", detail="GNSS fix again"))
                        self._outage = False
                    self._fix = s
            elif isinstance(s, ImuSample):
                if self._next_out is None:
                    self._next_out = math.floor(t / self.period_s) * self.period_s + self.period_s
                while t >= self._next_out:
                    st = self._state(self._next_out)
                    if st.mode == "outage" and not self._outage:
                        self._outage = True
                        out.append(Event(t=st.t, kind="gnss.lost", detail="no GNSS fix for 2 s"))
                    out.append(st)
                    self._next_out += self.period_s
        else:
            i = len(self._pending)
        del self._pending[:i]
        return out

    def advance_to(self, t_s: float) -> list[Any]:
        return self._process(t_s - self.horizon_s)

    def finish(self) -> list[Any]:
        return self._process(math.inf)

    def diagnostics(self) -> dict[str, Any]:
        return {"filter": PLACEHOLDER_NAME, "pushed": self.pushed, "states": self.states, "pending": len(self._pending)}
