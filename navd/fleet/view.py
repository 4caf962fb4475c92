"""The fleet view of ``navd watch``: one row per car, the latest events below, or a line-per-update log.

Pure model and rendering (wall clock ``now`` passed in, no terminal I/O): the Zenoh
callbacks feed it under a lock, the command renders it every refresh.  A row shows
the car's presence, mode, speed [km/h], position std [m], GNSS state (the ``gnss``
device of its diagnostics), state rate [Hz] and how long ago it was last heard [s].
Cars seeded from the router's query keep the router's last-seen time, so a car that
went offline before the viewer started is still listed, as ``off``.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

SORT_KEYS = ("vehicle", "mode", "speed", "std", "gnss", "seen")
EVENT_LINES = 6


@dataclass
class Row:
    vehicle: str
    state: Any = None  # NavState
    diag: Any = None  # Diagnostics
    alive: bool | None = None
    last_seen_unix_s: float | None = None
    times: deque[float] = field(default_factory=lambda: deque(maxlen=200))


def gnss_state(diag: Any) -> str:
    if diag is None:
        return "-"
    gnss = (diag.devices or {}).get("gnss")
    if not isinstance(gnss, dict):
        return "-"
    return "lost" if gnss.get("lost") else str(gnss.get("state", "?"))


class FleetView:
    def __init__(self, *, keep_events: int = 50) -> None:
        self.lock = threading.Lock()
        self.rows: dict[str, Row] = {}
        self.events: deque[tuple[float, str, Any]] = deque(maxlen=keep_events)
        self._updated: set[str] = set()
        self._new_events: list[tuple[float, str, Any]] = []
        self._presence: list[tuple[str, bool]] = []

    def _row(self, v: str) -> Row:
        row = self.rows.get(v)
        if row is None:
            row = self.rows[v] = Row(v)
        return row

    def on_state(self, v: str, st: Any, now: float) -> None:
        with self.lock:
            row = self._row(v)
            row.state = st
            row.last_seen_unix_s = now
            row.times.append(now)
            self._updated.add(v)

    def on_diag(self, v: str, d: Any, now: float) -> None:
        with self.lock:
            row = self._row(v)
            row.diag = d
            row.last_seen_unix_s = now

    def on_event(self, v: str, e: Any, now: float) -> None:
        with self.lock:
            self.events.append((now, v, e))
            self._new_events.append((now, v, e))

    def on_alive(self, v: str, alive: bool) -> None:
        with self.lock:
            row = self._row(v)
            if row.alive != alive:
                self._presence.append((v, alive))
            row.alive = alive

    def seed(self, v: str, st: Any, meta: dict[str, Any] | None) -> None:
        """A reply of the router's (or a car's) state queryable; ``meta`` is the router's attachment."""
        with self.lock:
            row = self._row(v)
            if row.state is None:
                row.state = st
            if meta is not None:
                row.last_seen_unix_s = meta.get("last_seen_unix_s")
                if row.alive is None:
                    row.alive = bool(meta.get("online"))

    def rate_hz(self, row: Row, now: float) -> float:
        ts = [t for t in row.times if t > now - 2.0]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else 0.0

    def record(self, row: Row, now: float) -> dict[str, Any]:
        st = row.state
        seen = None if row.last_seen_unix_s is None else max(0.0, now - row.last_seen_unix_s)
        online = row.alive if row.alive is not None else (seen is not None and seen < 5.0)
        return {
            "vehicle": row.vehicle, "online": online,
            "mode": st.mode if st is not None else None,
            "speed_kmh": round(st.speed_mps * 3.6, 1) if st is not None else None,
            "pos_std_m": round(st.std.position_m, 2) if st is not None else None,
            "lat_deg": st.lat_deg if st is not None else None, "lon_deg": st.lon_deg if st is not None else None,
            "gnss": gnss_state(row.diag), "rate_hz": round(self.rate_hz(row, now), 1),
            "last_seen_s": None if seen is None else round(seen, 1),
        }

    def records(self, now: float, sort: str = "vehicle") -> list[dict[str, Any]]:
        with self.lock:
            recs = [self.record(r, now) for r in self.rows.values()]
        inf = float("inf")
        key = {
            "vehicle": lambda r: (r["vehicle"],),
            "mode": lambda r: (r["mode"] or "~", r["vehicle"]),
            "speed": lambda r: (-(r["speed_kmh"] or 0.0), r["vehicle"]),
            "std": lambda r: (-(r["pos_std_m"] if r["pos_std_m"] is not None else inf), r["vehicle"]),
            "gnss": lambda r: (r["gnss"], r["vehicle"]),
            "seen": lambda r: (-(r["last_seen_s"] if r["last_seen_s"] is not None else inf), r["vehicle"]),
        }[sort]
        return sorted(recs, key=key)

    def render(self, now: float, sort: str = "vehicle", header: str = "") -> list[str]:
        """The screen: a header, one line per car, then the latest events (newest last)."""
        recs = self.records(now, sort)
        on = sum(1 for r in recs if r["online"])
        lines = [f"{header}{len(recs)} cars, {on} online, sorted by {sort}".strip(),
                 f"{'VEHICLE':<14} {'':<3} {'MODE':<10} {'km/h':>6} {'std m':>6} {'GNSS':<8} {'Hz':>4} {'seen s':>7}"]
        for r in recs:
            lines.append(format_row(r))
        with self.lock:
            recent = list(self.events)[-EVENT_LINES:]
        if recent:
            lines.append("")
            lines.append("latest events")
            for _t, v, e in recent:
                lines.append(f"  {v:<14} {e.kind}: {e.detail}")
        return lines

    def take_updates(self, now: float) -> list[dict[str, Any]]:
        """Log mode: what changed since the last call, each event and presence change once."""
        with self.lock:
            updated, self._updated = sorted(self._updated), set()
            events, self._new_events = self._new_events, []
            presence, self._presence = self._presence, []
            rows = [self.record(self.rows[v], now) for v in updated]
        out: list[dict[str, Any]] = [{"type": "presence", "vehicle": v, "online": a} for v, a in presence]
        out += [{"type": "state", **r} for r in rows]
        out += [{"type": "event", "vehicle": v, "kind": e.kind, "detail": e.detail, "t": e.t} for _, v, e in events]
        return out


def format_row(r: dict[str, Any]) -> str:
    def num(x: Any, fmt: str) -> str:
        return format(x, fmt) if x is not None else "-"

    return (f"{r['vehicle']:<14} {'up' if r['online'] else 'off':<3} {r['mode'] or '-':<10} "
            f"{num(r['speed_kmh'], '6.1f'):>6} {num(r['pos_std_m'], '6.2f'):>6} {r['gnss']:<8} "
            f"{num(r['rate_hz'], '4.0f'):>4} {num(r['last_seen_s'], '7.1f'):>7}")


def format_update(u: dict[str, Any]) -> str:
    """One log line (text form of :meth:`FleetView.take_updates`)."""
    if u["type"] == "state":
        return format_row(u)
    if u["type"] == "event":
        return f"{u['vehicle']:<14} event {u['kind']}: {u['detail']}"
    return f"{u['vehicle']:<14} {'joined' if u['online'] else 'left'}"
